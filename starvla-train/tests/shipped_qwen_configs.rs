//! Every shipped Qwen config (`configs/qwen_*.yaml`) trains as it is on the CPU: the
//! `starvla-train` binary runs each for two steps with the tiny Qwen3-VL fixture
//! (`fixtures/qwen3_vl/model_a`) as `framework.qwenvl.base_vlm` and the default job's kind of
//! data (the simulator's expert records one button-press-topdown demonstration, reused by every
//! config after the first), then evaluates closed loop for one short episode. Only the data and
//! size keys are overridden. The configs keep StarVLA's `framework.qwenvl.use_bf16: true`;
//! burn-ndarray has no bf16, so each run must go on in f32 and say so once, never panic.
//!
//! Slow (a GR00T DiT-B head trains on the CPU): `#[ignore]`d, run by CI's slow-test step.

use std::path::{Path, PathBuf};
use std::process::Command;

const BF16_NOTE: &str = "framework.qwenvl.use_bf16 is true, but this backend has no bf16 tensors";

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn shipped_qwen_configs() -> Vec<PathBuf> {
    let mut configs: Vec<PathBuf> = std::fs::read_dir(repo().join("configs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("qwen_") && n.ends_with(".yaml")))
        .collect();
    configs.sort();
    configs
}

#[test]
#[ignore = "slow learning test: cargo test --release --workspace -- --ignored (CI's slow-test step)"]
fn every_shipped_qwen_config_trains_two_steps_on_the_cpu_in_f32() {
    let configs = shipped_qwen_configs();
    let names: Vec<String> = configs.iter().map(|p| p.file_stem().unwrap().to_string_lossy().into_owned()).collect();
    for wanted in ["qwen_oft", "qwen_fast", "qwen_gr00t", "qwen_pi"] {
        assert!(names.iter().any(|n| n == wanted), "configs/{wanted}.yaml is missing: {names:?}");
    }
    let dir = tempfile::tempdir().unwrap();
    let model = repo().join("fixtures/qwen3_vl/model_a");
    for (config, name) in configs.iter().zip(&names) {
        let out = Command::new(env!("CARGO_BIN_EXE_starvla-train"))
            .current_dir(dir.path())
            .env_remove("STARVLA_DEMOS")
            .env_remove("STARVLA_MAX_STEPS")
            .env_remove("STARVLA_EVAL_EPISODES")
            .arg("--config")
            .arg(config)
            .args(["--max-steps", "2", "--make-demos", "1", "--heldout-demos", "1"])
            .args(["--framework.qwenvl.base_vlm", model.to_str().unwrap()])
            .args(["--run_id", name, "--run_root_dir", "runs"])
            .args(["--datasets.vla_data.data_root_dir", "data", "--datasets.vla_data.data_mix", "demos"])
            .args(["--datasets.vla_data.per_device_batch_size", "2", "--datasets.vla_data.obs_image_size", "[64, 64]"])
            .args(["--trainer.sim_eval", "{task: button-press-topdown-v3, episodes: 1, max_steps: 4, size: 64}"])
            .output()
            .unwrap();
        let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        assert!(out.status.success(), "{name}: starvla-train failed\n{stdout}\n{stderr}");
        assert_eq!(stderr.matches(BF16_NOTE).count(), 1, "{name}: the f32 fallback is said once\n{stderr}");
        assert!(!stderr.contains("panicked"), "{name}\n{stderr}");

        let run = dir.path().join("runs").join(name);
        assert!(run.join("checkpoints/steps_2_model.safetensors").is_file(), "{name}: no step-2 checkpoint");
        let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("report.json")).unwrap()).unwrap();
        assert_eq!(report["steps"], 2, "{name}");
        for key in ["first_loss", "final_loss", "eval_action_mse"] {
            let v = report[key].as_f64().unwrap_or(f64::NAN);
            assert!(v.is_finite(), "{name}: {key} = {v}");
        }
        assert_eq!(report["eval_heldout"], true, "{name}");
        assert_eq!(report["closed_loop"]["episodes"], 1, "{name}: the closed loop ran");
        println!("{name}: loss {} -> {}", report["first_loss"], report["final_loss"]);
    }
}
