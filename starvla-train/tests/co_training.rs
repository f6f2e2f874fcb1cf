//! VLM co-training through the trainer: a QwenOFT policy (the tiny random Qwen3-VL of
//! fixtures/qwen3_vl/model_a) trains the built-in reach task while a LLaVA-json VLM set is mixed
//! in. Every step's objective must be `vla x action_loss + vlm x vlm_loss`, both losses are
//! logged, and both fall: the VLM loss because the backbone memorises the two answers.

use burn::backend::{Autodiff, NdArray};
use burn::tensor::backend::Backend;
use starvla_core::checkpoint::RunDir;
use starvla_core::config::{Override, TrainConfig};
use starvla_models::frameworks::build;
use starvla_train::builtin_reach::reach_example;
use starvla_train::data::{CoTrainSource, InMemorySource, conversation_source};
use starvla_train::trainer::{TrainOptions, train};

type AB = Autodiff<NdArray<f32>>;

fn config(root: &std::path::Path, vlm_scale: f64, steps: u64) -> TrainConfig {
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/qwen3_vl/model_a");
    let text = format!(
        "
framework:
  name: QwenOFT
  qwenvl: {{base_vlm: '{}', random_init: true}}
  action_model: {{action_dim: 3, action_horizon: 4}}
datasets:
  vla_data: {{data_mix: builtin_reach, per_device_batch_size: 4}}
  vlm_data: {{dataformat: llava_json, dataset_use: chat, data_root_dir: '{}', per_device_batch_size: 2}}
trainer:
  max_train_steps: {steps}
  num_warmup_steps: 2
  save_interval: 1000
  eval_interval: 1000
  logging_frequency: 1
  learning_rate: {{base: 3.0e-3}}
  lr_scheduler_type: constant_with_warmup
  gradient_clipping: 1.0
  loss_scale: {{vla: 1.0, vlm: {vlm_scale}}}
seed: 5
",
        model.display(),
        root.display()
    );
    TrainConfig::from_yaml_with_overrides(&text, "co_training.yaml", &[] as &[Override]).unwrap()
}

/// Two pictures with a short answer each, in StarVLA's LLaVA json layout.
fn write_vlm_data(root: &std::path::Path) {
    for (name, rgb) in [("red.png", [220u8, 30, 30]), ("blue.png", [30u8, 30, 220])] {
        image::RgbImage::from_pixel(32, 32, image::Rgb(rgb)).save(root.join(name)).unwrap();
    }
    std::fs::write(
        root.join("chat.json"),
        r#"[
  {"image": "red.png", "conversations": [{"from": "human", "value": "<image>\nWhat colour is this?"}, {"from": "gpt", "value": "It is red."}]},
  {"image": "blue.png", "conversations": [{"from": "human", "value": "<image>\nWhat colour is this?"}, {"from": "gpt", "value": "It is blue."}]}
]"#,
    )
    .unwrap();
}

#[test]
fn co_training_adds_the_scaled_vlm_loss_and_both_losses_fall() {
    let tmp = tempfile::tempdir().unwrap();
    write_vlm_data(tmp.path());
    let scale = 0.5;
    let steps = 40;
    let cfg = config(tmp.path(), scale, steps);
    AB::seed(&Default::default(), 5);
    let model = build::<AB>(&cfg, &Default::default()).unwrap();
    let actions = InMemorySource::new((0..16).map(|i| reach_example(i, 4)).collect(), 4, 5);
    let vlm = conversation_source(&cfg).unwrap().expect("datasets.vlm_data gives a VLM source");
    let mut data = CoTrainSource::new(actions, vlm);
    let run = RunDir::create(tmp.path().join("run")).unwrap();
    let outcome = train::<AB, _>(&cfg, model, &mut data, None, &run, &TrainOptions::default()).unwrap();
    assert_eq!(outcome.history.len() as u64, steps, "one log line per step");

    for line in &outcome.history {
        let action = line.losses["action_loss"];
        let vlm = line.losses["vlm_loss"];
        let expected = action + scale * vlm;
        assert!(
            (line.loss - expected).abs() <= 1e-5 * expected.abs().max(1.0),
            "step {}: objective {} != action {action} + {scale} x vlm {vlm}",
            line.step,
            line.loss
        );
    }
    // The same lines are on disk.
    let on_disk = std::fs::read_to_string(tmp.path().join("run/metrics.jsonl")).unwrap();
    assert_eq!(on_disk.lines().count() as u64, steps);
    assert!(on_disk.lines().all(|l| l.contains("\"vlm_loss\"") && l.contains("\"action_loss\"")));

    let mean = |key: &str, range: std::ops::Range<usize>| {
        let n = range.len() as f64;
        outcome.history[range].iter().map(|l| l.losses[key]).sum::<f64>() / n
    };
    let (vlm_first, vlm_last) = (mean("vlm_loss", 0..4), mean("vlm_loss", 36..40));
    let (act_first, act_last) = (mean("action_loss", 0..4), mean("action_loss", 36..40));
    eprintln!("co-training: vlm_loss {vlm_first:.4} -> {vlm_last:.4}, action_loss {act_first:.4} -> {act_last:.4}");
    assert!(vlm_last < vlm_first / 3.0, "the VLM loss should fall at least 3x: {vlm_first} -> {vlm_last}");
    assert!(act_last < act_first / 2.0, "the action loss should fall at least 2x: {act_first} -> {act_last}");
}

/// `framework.qwenvl.enable_gradient_checkpointing` (activations recomputed per layer, the VLM
/// loss in its own backward pass) trains as the one-backward path does: the same objective and
/// losses at the first step (same weights), the same within rounding after it, with two
/// micro-batches a step.
#[test]
fn recomputed_activations_train_as_one_backward_pass_with_co_training() {
    let tmp = tempfile::tempdir().unwrap();
    write_vlm_data(tmp.path());
    let steps = 3;
    let mut cfg = config(tmp.path(), 0.5, steps);
    cfg.trainer.gradient_accumulation_steps = 2;
    // One build, its (lazy) parameters materialised, cloned: the two runs start from the same
    // weights whatever other tests draw from the global RNG meanwhile.
    let built = build::<AB>(&cfg, &Default::default()).unwrap();
    starvla_core::tensor_io::param_shapes::<AB, _>(&built);
    let history = |recompute: bool| {
        let mut model = built.clone();
        model.qwen_vl_interface.qwen_mut().expect("QwenOFT has a Qwen-VL backbone").gradient_checkpointing = recompute;
        let actions = InMemorySource::new((0..16).map(|i| reach_example(i, 4)).collect(), 4, 5);
        let vlm = conversation_source(&cfg).unwrap().expect("datasets.vlm_data gives a VLM source");
        let run = RunDir::create(tmp.path().join(format!("run-{recompute}"))).unwrap();
        let opts = TrainOptions { max_steps: None, progress: false };
        train::<AB, _>(&cfg, model, &mut CoTrainSource::new(actions, vlm), None, &run, &opts).unwrap().history
    };
    let (whole, recomputed) = (history(false), history(true));
    assert_eq!(whole.len() as u64, steps);
    for (a, b) in whole.iter().zip(&recomputed) {
        let tol = if a.step == 1 { 1e-5 } else { 1e-3 };
        let close = |x: f64, y: f64| (x - y).abs() <= tol * x.abs().max(1.0);
        assert!(close(a.loss, b.loss), "step {}: objective {} vs recomputed {}", a.step, a.loss, b.loss);
        for key in ["action_loss", "vlm_loss"] {
            assert!(close(a.losses[key], b.losses[key]), "step {}: {key} {} vs recomputed {}", a.step, a.losses[key], b.losses[key]);
        }
    }
}
