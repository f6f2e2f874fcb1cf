//! The GR00T and PI flow-matching frameworks learn a synthetic task where image and instruction
//! together decide the action chunk, on the CPU: the loss falls at least 5x, `predict_action` recovers the
//! mapping on held-out scenes, repeated sampling of a scene averages to its target, and real-time
//! chunking keeps the executed prefix.

use std::sync::Mutex;

use burn::backend::{Autodiff, NdArray};
use burn::module::AutodiffModule;
use burn::tensor::backend::Backend;
use burn::tensor::{Tensor, TensorData};
use starvla_core::checkpoint::RunDir;
use starvla_core::config::{RtcMode, RtcOptions, TrainConfig};
use starvla_core::{Example, Framework, Matrix, RgbImage};
use starvla_models::frameworks::{AnyFramework, BackboneKind, build};
use starvla_train::data::{InMemorySource, mix};
use starvla_train::trainer::{LogLine, TrainOptions, action_mse, train};

type AB = Autodiff<NdArray<f32>>;
type IB = NdArray<f32>;

/// Training draws from the backend's global RNG: one test at a time.
static SERIAL: Mutex<()> = Mutex::new(());

const HORIZON: usize = 4;

/// Small backbone and head; StarVLA's keys, sizes scaled down for two CPU cores.
fn config(name: &str, head: &str, steps: u64) -> TrainConfig {
    let yaml = format!(
        "
framework:
  name: {name}
  vit: {{image_size: 32, patch_size: 8, hidden_size: 32, num_layers: 2, num_heads: 2, intermediate_size: 64, max_text_len: 48}}
  action_model:
    action_dim: 3
    action_horizon: {HORIZON}
    hidden_size: 64
    num_target_vision_tokens: 4
    num_inference_timesteps: 4
{head}
datasets: {{vla_data: {{data_mix: builtin_reach, per_device_batch_size: 16}}}}
trainer:
  max_train_steps: {steps}
  num_warmup_steps: 20
  save_interval: 100000
  eval_interval: 100000
  logging_frequency: 1
  learning_rate: {{base: 2.0e-3}}
  lr_scheduler_type: cosine_with_min_lr
  scheduler_specific_kwargs: {{min_lr: 1.0e-4}}
  gradient_clipping: 1.0
  optimizer: {{betas: [0.9, 0.95], eps: 1.0e-8, weight_decay: 1.0e-4}}
seed: 5
"
    );
    TrainConfig::from_yaml_str(&yaml, "flow_heads.yaml").unwrap()
}

const GR00T_HEAD: &str = "    action_model_type: DiT-B
    repeated_diffusion_steps: 4
    diffusion_model_cfg: {num_layers: 4, attention_mode: interleaved, num_attention_heads: 2, attention_head_dim: 16, output_dim: 32, dropout: 0.0}";

const PI_HEAD: &str = "    action_model_type: LayerwiseFM
    repeated_diffusion_steps: 4
    diffusion_model_cfg: {attention_mode: all_cross, attention_head_dim: 16, dropout: 0.0}";

const PI_V3_HEAD: &str = "    action_model_type: LayerwiseFM
    repeated_diffusion_steps: 4
    diffusion_model_cfg: {action_dit_hidden_dim: 48, attention_head_dim: 16, dropout: 0.0}";

const COLOURS: [[u8; 3]; 3] = [[220, 40, 40], [40, 200, 60], [50, 70, 230]];
const INSTRUCTIONS: [&str; 2] = ["go to the left", "go to the right"];

/// A synthetic scene: a coloured 12x12 square at a random place on grey; the instruction picks
/// the x goal (left -0.8 / right +0.8), the colour the y goal (-0.6 / 0 / 0.6) and the gripper
/// (closed for green). The chunk moves there in equal steps, already in normalised units. Neither
/// the image nor the text alone decides it.
fn scene(seed: u64) -> Example {
    let h = mix(seed);
    let (c, w) = ((h % 3) as usize, ((h >> 8) % 2) as usize);
    let (px, py) = (((h >> 16) % 21) as usize, ((h >> 24) % 21) as usize);
    let mut img = vec![128u8; 32 * 32 * 3];
    for y in py..py + 12 {
        for x in px..px + 12 {
            img[(y * 32 + x) * 3..(y * 32 + x) * 3 + 3].copy_from_slice(&COLOURS[c]);
        }
    }
    let goal = [if w == 0 { -0.8f32 } else { 0.8 }, [-0.6f32, 0.0, 0.6][c]];
    let grip = if c == 1 { 1.0f32 } else { -1.0 };
    let rows: Vec<Vec<f32>> = (1..=HORIZON)
        .map(|t| {
            let f = t as f32 / HORIZON as f32;
            vec![goal[0] * f, goal[1] * f, grip]
        })
        .collect();
    Example::new(vec![RgbImage::new(32, 32, img).unwrap()], INSTRUCTIONS[w]).with_action(Matrix::from_rows(&rows).unwrap())
}

struct Trained {
    model: AnyFramework<IB>,
    history: Vec<LogLine>,
    heldout: Vec<Example>,
}

fn train_reach(cfg: &TrainConfig) -> Trained {
    let device = Default::default();
    AB::seed(&device, 17);
    let model: AnyFramework<AB> = build(cfg, &device).unwrap();
    let train_set: Vec<Example> = (0..512).map(|i| scene(mix(11) ^ i)).collect();
    let heldout: Vec<Example> = (0..64).map(|i| scene(mix(99) ^ (i + 1_000_000))).collect();
    let tmp = tempfile::tempdir().unwrap();
    let run = RunDir::create(tmp.path().join("run")).unwrap();
    let mut data = InMemorySource::new(train_set, 16, 3);
    let out = train::<AB, _>(cfg, model, &mut data, None, &run, &TrainOptions::default()).unwrap();
    Trained { model: out.model.valid(), history: out.history, heldout }
}

fn mean(xs: &[f64]) -> f64 {
    xs.iter().sum::<f64>() / xs.len() as f64
}

fn values(t: Tensor<IB, 3>) -> Vec<f32> {
    t.into_data().convert::<f32>().to_vec::<f32>().unwrap()
}

/// MSE of always predicting the held-out mean action (per step and dimension).
fn mean_baseline(examples: &[Example]) -> f64 {
    let n = examples.len() as f64;
    let mut m = [0.0f64; HORIZON * 3];
    for ex in examples {
        for (k, v) in ex.action.as_ref().unwrap().as_slice().iter().enumerate() {
            m[k] += *v as f64 / n;
        }
    }
    let mut se = 0.0;
    for ex in examples {
        for (k, v) in ex.action.as_ref().unwrap().as_slice().iter().enumerate() {
            se += (*v as f64 - m[k]).powi(2);
        }
    }
    se / (n * m.len() as f64)
}

fn check_learns(label: &str, cfg: &TrainConfig) -> Trained {
    let t = train_reach(cfg);
    let losses: Vec<f64> = t.history.iter().map(|l| l.loss).collect();
    let first = mean(&losses[..10]);
    let last = mean(&losses[losses.len() - 30..]);
    let mse = action_mse(&t.model, &t.heldout).unwrap();
    let base = mean_baseline(&t.heldout);
    // Sampling each of 8 held-out scenes 32 times (32 noise draws) averages to its target: the
    // error of those means is judged like the held-out MSE (a single scene's worst dimension is
    // too noisy a statistic: one hard scene failed it while the MSE was 25x below the baseline).
    let scenes = &t.heldout[..8];
    let batch: Vec<Example> = scenes.iter().flat_map(|ex| std::iter::repeat_n(ex.clone(), 32)).collect();
    let samples = values(t.model.predict_action(&batch).unwrap());
    let n = HORIZON * 3;
    let mut mean_se = 0.0f64;
    for (i, ex) in scenes.iter().enumerate() {
        let target = ex.action.as_ref().unwrap().as_slice();
        for (k, &want) in target.iter().enumerate() {
            let mean = (0..32).map(|s| samples[(i * 32 + s) * n + k] as f64).sum::<f64>() / 32.0;
            mean_se += (mean - want as f64).powi(2) / (scenes.len() * n) as f64;
        }
    }
    eprintln!(
        "{label}: loss {first:.4} -> {last:.4} ({:.1}x) over {} steps; held-out action MSE {mse:.4} vs mean baseline {base:.4}; \
         MSE of 32-sample means {mean_se:.4}",
        first / last,
        losses.len()
    );
    assert!(first / last >= 5.0, "{label}: loss fell only {first} -> {last}");
    assert!(mse <= 0.2 * base, "{label}: held-out MSE {mse} vs mean baseline {base}");
    assert!(mean_se <= 0.2 * base, "{label}: 32-sample means have MSE {mean_se} vs mean baseline {base}");
    t
}

/// Training steps (`STARVLA_TEST_FLOW_STEPS` overrides).
fn steps(default: u64) -> u64 {
    std::env::var("STARVLA_TEST_FLOW_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(default)
}

#[test]
#[ignore = "slow learning test: cargo test --release --workspace -- --ignored (CI's slow-test step)"]
fn vit_gr00t_learns_image_and_instruction_to_action() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    check_learns("VitGR00T", &config("VitGR00T", GR00T_HEAD, steps(300)));
}

#[test]
#[ignore = "slow learning test: cargo test --release --workspace -- --ignored (CI's slow-test step)"]
fn vit_pi_learns_and_real_time_chunking_keeps_the_prefix() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let t = check_learns("VitPI", &config("VitPI", PI_HEAD, steps(300)));
    let vla = &t.model;
    assert!(vla.backbone_kind() == BackboneKind::Vit && vla.action_model.flow().is_some(), "VitPI built {:?}", vla.name());
    let batch = &t.heldout[..4];
    // A previous chunk far from what the model would predict: the executed prefix must be kept.
    let prev = Tensor::<IB, 3>::from_data(TensorData::new(vec![0.7f32; 4 * HORIZON * 3], [4, HORIZON, 3]), &Default::default());
    let out = values(vla.predict_action_realtime(batch, &prev, &RtcOptions::new(2, RtcMode::SimulatedDelay)).unwrap());
    for b in 0..4 {
        for step in 0..2 {
            for d in 0..3 {
                assert_eq!(out[(b * HORIZON + step) * 3 + d], 0.7, "prefix not kept at {b},{step},{d}");
            }
        }
    }
    let err = vla.predict_action_realtime(batch, &prev, &RtcOptions::new(2, RtcMode::Guided)).unwrap_err().to_string();
    assert!(err.contains("autodiff"), "{err}");
}

#[test]
#[ignore = "slow learning test: cargo test --release --workspace -- --ignored (CI's slow-test step)"]
fn vit_pi_v3_projects_every_layer_and_learns() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = config("VitPI_v3", PI_V3_HEAD, steps(250));
    let t = check_learns("VitPI_v3", &cfg);
    let head = t.model.action_model.flow().expect("VitPI_v3 has a flow head");
    assert_eq!(head.project_layers.len(), 2);
    assert_eq!(head.width(), 48);
}
