//! `starvla-sim eval --server ws://...` against a starvla-serve server started in this process
//! on 127.0.0.1 with a small random-init VitOFT checkpoint (4-D actions, 4-D state, one `sawyer`
//! embodiment): the CLI writes results.json, and the remote path executes bit for bit the
//! actions the in-process [`InProcess`] controller executes on the same checkpoint and seeds.

use std::path::Path;

use burn::backend::NdArray;
use starvla_core::checkpoint::RunDir;
use starvla_core::config::TrainConfig;
use starvla_core::statistics::{DatasetStatistics, EmbodimentStats, KeyStats};
use starvla_core::tensor_io::collect_params;
use starvla_models::frameworks::build;
use starvla_models::policy::Policy;
use starvla_serve::server::{RunningServer, ServerConfig};
use starvla_sim::eval::{EvalConfig, evaluate};
use starvla_sim::policy::{Controller, InProcess, Observation};
use starvla_sim::remote::RemotePolicy;

type B = NdArray<f32>;

const TASK: &str = "reach-v3";
const SIZE: usize = 32;
const EPISODES: usize = 1;
const FIRST_SEED: u64 = 1000;

const CFG: &str = "
run_id: sim-remote-test
run_root_dir: runs
framework:
  name: VitOFT
  vit: {image_size: 16, patch_size: 8, hidden_size: 16, num_layers: 1, num_heads: 2, intermediate_size: 32, max_text_len: 200, num_cameras: 1}
  action_model: {action_dim: 4, action_horizon: 8, state_dim: 4}
datasets: {vla_data: {data_mix: builtin_reach, per_device_batch_size: 8, include_state: true, obs_image_size: [16, 16], action_norm: min_max}}
trainer:
  max_train_steps: 1
  learning_rate: {base: 1.0e-3}
seed: 3
";

/// Sawyer-like ranges: deltas in [-1, 1], gripper unnormalised; the hand inside the workspace.
fn statistics() -> DatasetStatistics {
    let stats = |min: [f64; 4], max: [f64; 4], mask: Option<Vec<bool>>| KeyStats {
        mean: (0..4).map(|j| (min[j] + max[j]) / 2.0).collect(),
        std: (0..4).map(|j| (max[j] - min[j]) / 4.0).collect(),
        max: max.to_vec(),
        min: min.to_vec(),
        q01: min.to_vec(),
        q99: max.to_vec(),
        mask,
        extra: Default::default(),
    };
    let mut s = DatasetStatistics::default();
    s.tags.insert(
        "sawyer".into(),
        EmbodimentStats {
            action: stats([-0.8, -0.6, -0.4, -1.0], [0.9, 0.7, 0.5, 1.0], Some(vec![true, true, true, false])),
            state: Some(stats([-0.3, 0.4, 0.05, 0.0], [0.3, 0.9, 0.3, 1.0], None)),
            num_transitions: 100,
            num_trajectories: 2,
            extra: Default::default(),
        },
    );
    s
}

fn write_checkpoint(root: &Path) {
    let cfg = TrainConfig::from_yaml_str(CFG, "sim-remote-test.yaml").unwrap();
    <B as burn::tensor::backend::Backend>::seed(&Default::default(), 11);
    let model = build::<B>(&cfg, &Default::default()).unwrap();
    let run = RunDir::create(root).unwrap();
    run.write_config(&cfg).unwrap();
    run.write_statistics(&statistics()).unwrap();
    run.save_checkpoint(1, &collect_params(&model, None), None).unwrap();
}

/// Passes through to `inner`, keeping every chunk it returned (the executed actions are their
/// rows under chunked execution).
struct Recorder<P: Controller> {
    inner: P,
    chunks: Vec<Vec<Vec<f32>>>,
}

impl<P: Controller> Controller for Recorder<P> {
    fn describe(&self) -> serde_json::Value {
        self.inner.describe()
    }
    fn reset(&mut self) {
        self.inner.reset()
    }
    fn predict(&mut self, obs: &Observation) -> starvla_sim::Result<Vec<Vec<f32>>> {
        let c = self.inner.predict(obs)?;
        self.chunks.push(c.clone());
        Ok(c)
    }
}

fn config(out: &Path, ckpt: Option<&Path>) -> EvalConfig {
    EvalConfig {
        task: TASK.into(),
        episodes: EPISODES,
        first_seed: FIRST_SEED,
        size: SIZE,
        videos: 0,
        ensemble: false,
        execute: None,
        out: out.to_path_buf(),
        checkpoint: ckpt.map(Path::to_path_buf),
        max_steps: None,
    }
}

fn results(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap()
}

#[test]
fn server_eval_equals_in_process_eval() {
    let dir = tempfile::tempdir().unwrap();
    let ckpt = dir.path().join("run");
    write_checkpoint(&ckpt);

    let policy = Policy::<B>::load(&ckpt, None, &Default::default()).unwrap();
    let server = RunningServer::spawn(policy, ServerConfig::default(), "127.0.0.1:0".parse().unwrap(), 1).unwrap();
    let url = server.url();

    // The CLI path.
    let cli_out = dir.path().join("eval-cli");
    let args = ["eval", "--task", TASK, "--server", &url, "--episodes", "1", "--seed", "1000", "--size", "32", "--out", cli_out.to_str().unwrap()];
    starvla_sim::cli::run(args.iter().map(|s| s.to_string()).collect()).unwrap();
    let cli = results(&cli_out);
    assert_eq!(cli["protocol"]["task"], TASK);
    assert_eq!(cli["protocol"]["policy"]["kind"], "server");
    assert_eq!(cli["protocol"]["policy"]["server"], url.as_str());
    assert_eq!(cli["protocol"]["seeds"], serde_json::json!([1000]));

    // In process and through the server, recording what each policy returned.
    let local_out = dir.path().join("eval-local");
    let mut local = Recorder { inner: InProcess::load(&ckpt).unwrap(), chunks: Vec::new() };
    let local_report = evaluate(&config(&local_out, Some(&ckpt)), &mut local).unwrap();
    let remote_out = dir.path().join("eval-remote");
    let mut remote = Recorder { inner: RemotePolicy::connect(&url, None).unwrap(), chunks: Vec::new() };
    let remote_report = evaluate(&config(&remote_out, None), &mut remote).unwrap();

    assert!(!local.chunks.is_empty());
    assert_eq!(local.chunks.len(), remote.chunks.len(), "policy queries");
    for (k, (a, b)) in local.chunks.iter().zip(&remote.chunks).enumerate() {
        assert_eq!(a.len(), 8, "chunk {k}: horizon");
        assert_eq!(a, b, "chunk {k}: in-process vs server actions");
    }
    let local_json = results(&local_out);
    for r in [&cli, &results(&remote_out)] {
        assert_eq!(r["episodes"], local_json["episodes"]);
        assert_eq!(r["success_rate"], local_json["success_rate"]);
        assert_eq!(r["ci95"], local_json["ci95"]);
    }
    assert_eq!(remote_report.successes, local_report.successes);
    println!(
        "{} episodes, {} policy queries each way, success {} / {}; in process {:.1} s, server {:.1} s",
        EPISODES,
        local.chunks.len(),
        local_report.successes,
        EPISODES,
        local_report.wall_s,
        remote_report.wall_s
    );
}
