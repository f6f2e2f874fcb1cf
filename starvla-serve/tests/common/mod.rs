//! Shared by the integration tests: a small random-init VitOFT checkpoint written as a StarVLA
//! run directory, and examples for it.
#![allow(dead_code)]

use std::path::Path;

use burn::backend::NdArray;
use starvla_core::checkpoint::RunDir;
use starvla_core::config::TrainConfig;
use starvla_core::example::{Example, Matrix, RgbImage};
use starvla_core::statistics::{DatasetStatistics, EmbodimentStats, KeyStats};
use starvla_core::tensor_io::collect_params;
use starvla_models::frameworks::{AnyFramework, build};

pub type B = NdArray<f32>;

pub const HORIZON: usize = 8;
pub const ACTION_DIM: usize = 7;

pub const CFG: &str = "
run_id: serve-test
run_root_dir: runs
framework:
  name: VitOFT
  vit: {image_size: 16, patch_size: 8, hidden_size: 16, num_layers: 1, num_heads: 2, intermediate_size: 32, max_text_len: 120, num_cameras: 2}
  action_model: {action_dim: 7, action_horizon: 8}
datasets: {vla_data: {data_mix: builtin_reach, per_device_batch_size: 8, action_norm: min_max}}
trainer:
  max_train_steps: 1
  learning_rate: {base: 1.0e-3}
seed: 3
";

fn key_stats(scale: f64, offset: f64) -> KeyStats {
    let d = ACTION_DIM;
    let v = |f: &dyn Fn(usize) -> f64| (0..d).map(f).collect::<Vec<f64>>();
    KeyStats {
        mean: v(&|j| offset + j as f64),
        std: v(&|_| scale),
        max: v(&|j| offset + j as f64 + scale * (1.0 + j as f64)),
        min: v(&|j| offset + j as f64 - scale),
        q01: v(&|j| offset - scale + j as f64 * 0.5),
        q99: v(&|j| offset + scale + j as f64),
        // The gripper (last) dimension is not normalised, as StarVLA marks binary dims.
        mask: Some((0..d).map(|j| j + 1 != d).collect()),
        extra: Default::default(),
    }
}

/// Statistics with two embodiments whose ranges differ, so that `unnorm_key` visibly matters.
pub fn statistics() -> DatasetStatistics {
    let mut s = DatasetStatistics::default();
    for (tag, scale, offset) in [("franka", 0.5, 0.0), ("widowx", 3.0, 10.0)] {
        s.tags.insert(
            tag.into(),
            EmbodimentStats { action: key_stats(scale, offset), state: None, num_transitions: 100, num_trajectories: 4, extra: Default::default() },
        );
    }
    s
}

/// Builds the model (seeded, under a lock: burn's RNG is global) and writes the run directory.
pub fn write_checkpoint(root: &Path) -> (TrainConfig, AnyFramework<B>) {
    static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let cfg = TrainConfig::from_yaml_str(CFG, "serve-test.yaml").unwrap();
    let model = {
        let _guard = INIT.lock().unwrap();
        <B as burn::tensor::backend::Backend>::seed(&Default::default(), 7);
        let m = build::<B>(&cfg, &Default::default()).unwrap();
        starvla_core::tensor_io::param_shapes::<B, _>(&m);
        m
    };
    let run = RunDir::create(root).unwrap();
    run.write_config(&cfg).unwrap();
    run.write_statistics(&statistics()).unwrap();
    run.save_checkpoint(5, &collect_params(&model, None), None).unwrap();
    (cfg, model)
}

/// A deterministic 224x224 image whose content depends on `seed`.
pub fn image(seed: u64) -> RgbImage {
    let (w, h) = (224, 224);
    let data = (0..w * h * 3).map(|i| ((i as u64 * 2654435761 + seed * 97) >> 7) as u8).collect();
    RgbImage::new(w, h, data).unwrap()
}

pub fn example(seed: u64) -> Example {
    Example::new(vec![image(seed), image(seed + 1000)], format!("pick up block {seed}"))
}

pub fn assert_close(a: &Matrix, b: &Matrix, tol: f32, what: &str) {
    assert_eq!(a.shape(), b.shape(), "{what}: shapes");
    for (i, (x, y)) in a.as_slice().iter().zip(b.as_slice()).enumerate() {
        assert!((x - y).abs() <= tol * (1.0 + y.abs()), "{what}: element {i}: {x} vs {y}");
    }
}
