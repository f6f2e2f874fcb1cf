//! Trainer semantics on a small VitOFT: accumulation, freezing, parameter groups, the schedule,
//! resume, and stopping on a NaN loss.

use burn::backend::{Autodiff, NdArray};
use burn::module::AutodiffModule;
use starvla_core::checkpoint::RunDir;
use starvla_core::config::{Override, TrainConfig};
use starvla_core::tensor_io::{LoadOptions, collect_params, load_module};
use starvla_core::{Example, Matrix, Result};
use starvla_models::frameworks::{AnyFramework, build};
use starvla_train::builtin_reach::reach_example;
use starvla_train::data::BatchSource;
use starvla_train::trainer::{TrainOptions, train};

type AB = Autodiff<NdArray<f32>>;

const CFG: &str = "
framework:
  name: VitOFT
  vit: {image_size: 16, patch_size: 8, hidden_size: 16, num_layers: 1, num_heads: 2, intermediate_size: 32, max_text_len: 120}
  action_model: {action_dim: 3, action_horizon: 4}
datasets: {vla_data: {data_mix: builtin_reach, per_device_batch_size: 8}}
trainer:
  max_train_steps: 6
  num_warmup_steps: 2
  save_interval: 3
  eval_interval: 100
  logging_frequency: 1
  learning_rate: {base: 1.0e-3}
  lr_scheduler_type: cosine_with_min_lr
  scheduler_specific_kwargs: {min_lr: 1.0e-4}
  gradient_clipping: 1.0
  optimizer: {betas: [0.9, 0.95], eps: 1.0e-8, weight_decay: 0.01}
seed: 3
";

fn cfg(overrides: &[(&str, &str)]) -> TrainConfig {
    let ov: Vec<Override> = overrides.iter().map(|(k, v)| Override { key: k.to_string(), value: v.to_string() }).collect();
    TrainConfig::from_yaml_with_overrides(CFG, "test.yaml", &ov).unwrap()
}

/// Batches taken in order from a fixed list, `size` at a time (wrapping).
struct Fixed {
    examples: Vec<Example>,
    size: usize,
    cursor: u64,
}

impl BatchSource for Fixed {
    fn next_batch(&mut self) -> Result<Vec<Example>> {
        let n = self.examples.len();
        let start = (self.cursor as usize * self.size) % n;
        self.cursor += 1;
        Ok((0..self.size).map(|i| self.examples[(start + i) % n].clone()).collect())
    }
    fn cursor(&self) -> u64 {
        self.cursor
    }
    fn seek(&mut self, cursor: u64) {
        self.cursor = cursor;
    }
}

fn examples(n: u64) -> Vec<Example> {
    (0..n).map(|i| reach_example(i, 4)).collect()
}

fn model(cfg: &TrainConfig) -> AnyFramework<AB> {
    // Same seed, same initial weights: runs differ only by what the trainer does. The backend's
    // RNG is global and tests run in parallel threads, so seeding, building and materialising the
    // (lazily initialised) parameters all happen under a lock.
    static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = INIT.lock().unwrap();
    <AB as burn::tensor::backend::Backend>::seed(&Default::default(), 11);
    let m = build::<AB>(cfg, &Default::default()).unwrap();
    starvla_core::tensor_io::param_shapes::<AB, _>(&m);
    m
}

fn params(m: &AnyFramework<AB>) -> std::collections::BTreeMap<String, Vec<f32>> {
    collect_params::<NdArray<f32>, _>(&m.valid(), None).into_iter().map(|(k, v)| (k, v.data.to_vec::<f32>().unwrap())).collect()
}

fn max_diff(a: &std::collections::BTreeMap<String, Vec<f32>>, b: &std::collections::BTreeMap<String, Vec<f32>>) -> f32 {
    a.iter().flat_map(|(k, va)| va.iter().zip(&b[k]).map(|(x, y)| (x - y).abs())).fold(0.0, f32::max)
}

/// [`max_diff`] without the key bias of the attention's fused `qkv.bias` (its middle third): a
/// bias added to every key shifts all of a query's scores alike, so softmax makes its gradient
/// exactly zero, and what the backward pass computes there is rounding noise that AdamW scales up
/// to a step of about the learning rate, in a direction that depends on summation order.
fn max_diff_of_trained(a: &std::collections::BTreeMap<String, Vec<f32>>, b: &std::collections::BTreeMap<String, Vec<f32>>) -> f32 {
    let mut d = 0.0f32;
    for (k, va) in a {
        let third = va.len() / 3;
        for (i, (x, y)) in va.iter().zip(&b[k]).enumerate() {
            if k.ends_with("qkv.bias") && (third..2 * third).contains(&i) {
                continue;
            }
            d = d.max((x - y).abs());
        }
    }
    d
}

fn run(cfg: &TrainConfig, source: &mut dyn BatchSource, dir: &std::path::Path, stop: Option<u64>) -> AnyFramework<AB> {
    let run = RunDir::create(dir).unwrap();
    let opts = TrainOptions { max_steps: stop, progress: false };
    train::<AB, _>(cfg, model(cfg), source, None, &run, &opts).unwrap().model
}

#[test]
fn four_micro_batches_of_two_equal_one_batch_of_eight() {
    let tmp = tempfile::tempdir().unwrap();
    let big = run(&cfg(&[("trainer.max_train_steps", "2")]), &mut Fixed { examples: examples(16), size: 8, cursor: 0 }, &tmp.path().join("a"), None);
    let acc = run(
        &cfg(&[("trainer.max_train_steps", "2"), ("trainer.gradient_accumulation_steps", "4")]),
        &mut Fixed { examples: examples(16), size: 2, cursor: 0 },
        &tmp.path().join("b"),
        None,
    );
    let d = max_diff_of_trained(&params(&big), &params(&acc));
    assert!(d < 1e-5, "accumulated and full-batch parameters differ by {d}");
    // And accumulation is not a no-op: one micro-batch of 2 gives different parameters.
    let one = run(&cfg(&[("trainer.max_train_steps", "2")]), &mut Fixed { examples: examples(16), size: 2, cursor: 0 }, &tmp.path().join("c"), None);
    assert!(max_diff(&params(&big), &params(&one)) > 1e-4);
}

#[test]
fn frozen_modules_stay_bit_identical_and_groups_get_their_learning_rate() {
    let tmp = tempfile::tempdir().unwrap();
    // One step, no weight decay and no clipping: Adam's first update is lr * sign(grad) per element.
    let c = cfg(&[
        ("trainer.max_train_steps", "1"),
        ("trainer.num_warmup_steps", "0"),
        ("trainer.lr_scheduler_type", "constant"),
        ("trainer.gradient_clipping", "null"),
        ("trainer.optimizer.weight_decay", "0.0"),
        ("trainer.learning_rate", "{base: 1.0e-3, action_model: 1.0e-2}"),
        ("trainer.freeze_modules", "qwen_vl_interface.blocks"),
    ]);
    let before = params(&model(&c));
    let after = params(&run(&c, &mut Fixed { examples: examples(8), size: 8, cursor: 0 }, tmp.path(), None));
    let mut seen = (false, false, false);
    for (k, b) in &before {
        let a = &after[k];
        let deltas: Vec<f32> = a.iter().zip(b).map(|(x, y)| (x - y).abs()).filter(|d| *d > 0.0).collect();
        if k.starts_with("qwen_vl_interface.blocks") {
            assert_eq!(a, b, "{k} is frozen but changed");
            seen.0 = true;
        } else if k.starts_with("action_model.") {
            assert!(!deltas.is_empty(), "{k} did not train");
            assert!(deltas.iter().all(|d| (d - 1e-2).abs() < 1e-4), "{k}: action_model lr is 1e-2, steps {deltas:?}");
            seen.1 = true;
        } else if !deltas.is_empty() {
            assert!(deltas.iter().all(|d| (d - 1e-3).abs() < 1e-5), "{k}: base lr is 1e-3, steps {deltas:?}");
            seen.2 = true;
        }
    }
    assert_eq!(seen, (true, true, true));
    // A module path that matches nothing is an error, not a silent no-op (StarVLA's bug).
    let bad = cfg(&[("trainer.freeze_modules", "qwen_vl_interface.nothing")]);
    let run_dir = RunDir::create(tmp.path().join("bad")).unwrap();
    let err = train::<AB, _>(&bad, model(&bad), &mut Fixed { examples: examples(8), size: 8, cursor: 0 }, None, &run_dir, &TrainOptions::default())
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("trainer.freeze_modules") && err.contains("qwen_vl_interface.nothing"), "{err}");
}

#[test]
fn stopping_and_resuming_equals_an_uninterrupted_run() {
    let tmp = tempfile::tempdir().unwrap();
    let c = cfg(&[]);
    let straight = params(&run(&c, &mut Fixed { examples: examples(24), size: 4, cursor: 0 }, &tmp.path().join("a"), None));
    // Stop after 3 steps (a checkpoint is written there), then resume in a new process-like state.
    run(&c, &mut Fixed { examples: examples(24), size: 4, cursor: 0 }, &tmp.path().join("b"), Some(3));
    let resumed_cfg = cfg(&[("trainer.is_resume", "true")]);
    let resumed = params(&run(&resumed_cfg, &mut Fixed { examples: examples(24), size: 4, cursor: 0 }, &tmp.path().join("b"), None));
    let d = max_diff(&straight, &resumed);
    assert!(d < 1e-6, "resumed run differs by {d}");
    let metrics = std::fs::read_to_string(tmp.path().join("b/metrics.jsonl")).unwrap();
    assert_eq!(metrics.lines().count(), 6, "one log line per step across both runs");
}

#[test]
fn a_nan_loss_stops_with_the_step_and_keeps_the_last_checkpoint() {
    let tmp = tempfile::tempdir().unwrap();
    // Steps 1-4 see good batches; the fifth batch carries a NaN action, so step 5's loss is NaN.
    let mut ex = examples(8);
    let good = ex.clone();
    ex[5].action = Some(Matrix::new(4, 3, vec![f32::NAN; 12]).unwrap());
    struct Poison {
        good: Vec<Example>,
        bad: Vec<Example>,
        cursor: u64,
    }
    impl BatchSource for Poison {
        fn next_batch(&mut self) -> Result<Vec<Example>> {
            self.cursor += 1;
            Ok(if self.cursor == 5 { self.bad[4..8].to_vec() } else { self.good[0..4].to_vec() })
        }
        fn cursor(&self) -> u64 {
            self.cursor
        }
        fn seek(&mut self, c: u64) {
            self.cursor = c;
        }
    }
    let c = cfg(&[]);
    let dir = RunDir::create(tmp.path()).unwrap();
    let err = train::<AB, _>(&c, model(&c), &mut Poison { good, bad: ex, cursor: 0 }, None, &dir, &TrainOptions::default()).err().unwrap().to_string();
    assert!(err.contains("NaN") && err.contains("step 5"), "{err}");
    assert_eq!(dir.latest_step().unwrap(), Some(3));
    let (_, report) = load_module(model(&c), &dir.load_model(3).unwrap(), &LoadOptions::default()).unwrap();
    report.strict("steps_3").unwrap();
}
