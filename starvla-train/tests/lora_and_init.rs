//! LoRA fine-tuning through the trainer (only adapters and unfrozen modules train, base weights
//! stay bit-identical, merged == unmerged, both checkpoint kinds resume exactly), initialising
//! from a checkpoint with `reload_modules`, and the curves PNG.

use std::collections::BTreeMap;

use burn::backend::{Autodiff, NdArray};
use burn::module::AutodiffModule;
use burn::tensor::backend::Backend;
use starvla_core::checkpoint::RunDir;
use starvla_core::config::{Override, TrainConfig};
use starvla_core::nn::{attach_lora, is_lora_param, merge_lora};
use starvla_core::tensor_io::{LoadOptions, collect_params, load_module};
use starvla_core::{Example, Framework, Result};
use starvla_models::frameworks::{AnyFramework, build};
use starvla_train::builtin_reach::reach_example;
use starvla_train::data::BatchSource;
use starvla_train::trainer::{CURVES_FILE, TrainOptions, train};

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
  learning_rate: {base: 1.0e-2}
  lr_scheduler_type: cosine_with_min_lr
  scheduler_specific_kwargs: {min_lr: 1.0e-4}
  gradient_clipping: 1.0
  optimizer: {betas: [0.9, 0.95], eps: 1.0e-8, weight_decay: 0.01}
lora: {r: 4, lora_alpha: 8, target_modules: [qkv, proj, fc1, fc2]}
seed: 3
";

fn cfg(overrides: &[(&str, &str)]) -> TrainConfig {
    let ov: Vec<Override> = overrides.iter().map(|(k, v)| Override { key: k.to_string(), value: v.to_string() }).collect();
    TrainConfig::from_yaml_with_overrides(CFG, "lora_test.yaml", &ov).unwrap()
}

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

fn source() -> Fixed {
    Fixed { examples: (0..24).map(|i| reach_example(i, 4)).collect(), size: 4, cursor: 0 }
}

static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The framework, and with `lora` its adapters, built and materialised under one seeding lock
/// (burn's RNG is global; tests run in parallel).
fn model(cfg: &TrainConfig, lora: bool) -> AnyFramework<AB> {
    let _guard = INIT.lock().unwrap();
    AB::seed(&Default::default(), 11);
    let m = build::<AB>(cfg, &Default::default()).unwrap();
    starvla_core::tensor_io::param_shapes::<AB, _>(&m);
    let m = if lora { attach_lora::<AB, _>(m, cfg.lora.as_ref().unwrap()).unwrap().0 } else { m };
    starvla_core::tensor_io::param_shapes::<AB, _>(&m);
    m
}

fn params(m: &AnyFramework<AB>) -> BTreeMap<String, Vec<f32>> {
    collect_params::<NdArray<f32>, _>(&m.valid(), None).into_iter().map(|(k, v)| (k, v.data.to_vec::<f32>().unwrap())).collect()
}

fn max_diff(a: &BTreeMap<String, Vec<f32>>, b: &BTreeMap<String, Vec<f32>>) -> f32 {
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    a.iter().flat_map(|(k, va)| va.iter().zip(&b[k]).map(|(x, y)| (x - y).abs())).fold(0.0, f32::max)
}

fn run(cfg: &TrainConfig, m: AnyFramework<AB>, dir: &std::path::Path, stop: Option<u64>) -> AnyFramework<AB> {
    let run = RunDir::create(dir).unwrap();
    train::<AB, _>(cfg, m, &mut source(), None, &run, &TrainOptions { max_steps: stop, progress: false }).unwrap().model
}

fn max_abs(a: burn::tensor::Tensor<NdArray<f32>, 3>, b: burn::tensor::Tensor<NdArray<f32>, 3>) -> f32 {
    (a - b).abs().max().into_scalar()
}

#[test]
fn lora_trains_adapters_and_the_head_only_and_merges_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let c = cfg(&[]);
    let plain = model(&c, false);
    let adapted = model(&c, true);
    let batch: Vec<Example> = (100..104).map(|i| reach_example(i, 4)).collect();
    // Before any step the adapted model is the base model.
    assert_eq!(plain.valid().predict_action(&batch).unwrap().into_data(), adapted.valid().predict_action(&batch).unwrap().into_data());
    let before = params(&adapted);
    let trained = run(&c, adapted, tmp.path(), None);
    let after = params(&trained);
    let mut seen = (0, 0, 0);
    for (k, b) in &before {
        let a = &after[k];
        if is_lora_param(k) {
            if k.contains("lora_B") {
                assert!(a.iter().any(|v| *v != 0.0), "{k} did not train");
            }
            seen.0 += 1;
        } else if k.starts_with("qwen_vl_interface.") {
            assert_eq!(a, b, "{k}: a base weight changed under LoRA");
            seen.1 += 1;
        } else {
            assert_ne!(a, b, "{k}: the head must train under LoRA");
            seen.2 += 1;
        }
    }
    assert_eq!(seen.0, 8, "4 adapted projections x (A, B)");
    assert!(seen.1 > 0 && seen.2 > 0);
    // Merged and unmerged give the same actions.
    let unmerged = trained.valid();
    let (merged, paths) = merge_lora::<NdArray<f32>, _>(unmerged.clone());
    assert_eq!(paths.len(), 4);
    let d = max_abs(unmerged.predict_action(&batch).unwrap(), merged.predict_action(&batch).unwrap());
    assert!(d < 1e-5, "merged vs unmerged: {d}");
    // The default checkpoint is the merged model: it loads strictly into a plain framework.
    let dir = RunDir::open(tmp.path()).unwrap();
    let (plain_loaded, report) = load_module(model(&c, false), &dir.load_model(6).unwrap(), &LoadOptions::default()).unwrap();
    report.strict("merged checkpoint").unwrap();
    let d = max_abs(plain_loaded.valid().predict_action(&batch).unwrap(), unmerged.predict_action(&batch).unwrap());
    assert!(d < 1e-5, "merged checkpoint vs trained model: {d}");
    assert!(tmp.path().join(CURVES_FILE).is_file(), "the curves PNG is written at every save");
}

#[test]
fn lora_runs_resume_exactly_from_merged_and_from_adapter_checkpoints() {
    for save in ["merged", "adapters"] {
        let tmp = tempfile::tempdir().unwrap();
        let c = cfg(&[("lora.save", save)]);
        let straight = params(&run(&c, model(&c, true), &tmp.path().join("a"), None));
        run(&c, model(&c, true), &tmp.path().join("b"), Some(3));
        if save == "adapters" {
            let names: Vec<String> = RunDir::open(tmp.path().join("b")).unwrap().load_model(3).unwrap().names().map(str::to_string).collect();
            assert!(names.iter().all(|n| is_lora_param(n) || n.starts_with("action_model.")), "{names:?}");
        }
        let rc = cfg(&[("lora.save", save), ("trainer.is_resume", "true")]);
        // The resumed process builds its model afresh (same base initialisation).
        let resumed = params(&run(&rc, model(&rc, false), &tmp.path().join("b"), None));
        let d = max_diff(&straight, &resumed);
        assert!(d < 1e-6, "{save}: resumed LoRA run differs by {d}");
    }
}

#[test]
fn pretrained_checkpoint_with_reload_modules_loads_only_those_modules() {
    let tmp = tempfile::tempdir().unwrap();
    let full = cfg(&[("lora", "null")]);
    let donor = run(&full, model(&full, false), &tmp.path().join("donor"), Some(3));
    let donor_p = params(&donor);
    let ckpt = tmp.path().join("donor").display().to_string();
    let c = cfg(&[
        ("lora", "null"),
        ("trainer.pretrained_checkpoint", ckpt.as_str()),
        ("trainer.reload_modules", "[qwen_vl_interface]"),
        ("trainer.max_train_steps", "0"),
    ]);
    let fresh = model(&c, false);
    let fresh_p = params(&fresh);
    let got = params(&run(&c, fresh, &tmp.path().join("new"), None));
    for (k, v) in &got {
        if k.starts_with("qwen_vl_interface.") {
            assert_eq!(v, &donor_p[k], "{k} should come from the checkpoint");
        } else {
            assert_eq!(v, &fresh_p[k], "{k} is outside reload_modules and keeps its initial value");
        }
    }
    // A checkpoint path that does not exist is an error naming the key.
    let bad = cfg(&[("lora", "null"), ("trainer.pretrained_checkpoint", "/nonexistent/run")]);
    let run_dir = RunDir::create(tmp.path().join("bad")).unwrap();
    let err = train::<AB, _>(&bad, model(&bad, false), &mut source(), None, &run_dir, &TrainOptions::default()).err().unwrap().to_string();
    assert!(err.contains("trainer.pretrained_checkpoint"), "{err}");
}

#[test]
fn co_training_on_a_backbone_without_a_language_model_head_is_a_named_error() {
    let tmp = tempfile::tempdir().unwrap();
    let img = tmp.path().join("a.png");
    image::RgbImage::from_pixel(8, 8, image::Rgb([10, 20, 30])).save(&img).unwrap();
    std::fs::write(
        tmp.path().join("chat.json"),
        r#"[{"image": "a.png", "conversations": [{"from": "human", "value": "<image>\nWhat colour?"}, {"from": "gpt", "value": "Dark blue."}]}]"#,
    )
    .unwrap();
    let root = tmp.path().display().to_string();
    let c = cfg(&[
        ("lora", "null"),
        ("datasets.vlm_data", &format!("{{dataformat: llava_json, dataset_use: chat, data_root_dir: {root}, per_device_batch_size: 1}}")),
    ]);
    let vlm = starvla_train::data::conversation_source(&c).unwrap().expect("a VLM source");
    assert_eq!(vlm.batch(0).unwrap()[0].images.len(), 1);
    let mut src = starvla_train::data::CoTrainSource::new(source(), vlm);
    let run_dir = RunDir::create(tmp.path().join("run")).unwrap();
    let err = train::<AB, _>(&c, model(&c, false), &mut src, None, &run_dir, &TrainOptions::default()).err().unwrap().to_string();
    assert!(err.contains("VitOFT") && err.contains("language-model head"), "{err}");
}
