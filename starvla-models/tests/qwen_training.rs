//! QwenOFT and QwenFast learn a small synthetic task on the CPU, from the tiny Qwen3-VL config of
//! fixtures/qwen3_vl/model_a with random weights (hidden 64, 3 layers; vision 32 wide, 3 blocks):
//! the image colour (red / blue) sets the y of the chunk, the instruction (left / right) the
//! direction of x, so neither input alone decides the action. A plain burn AdamW loop trains the
//! whole model; the loss must fall at least 5x and `predict_action` must recover every chunk.
//! QwenGR00T, QwenPI and QwenPI_v3 learn the same task with their flow-matching heads (scaled
//! down): the mean flow loss falls at least 5x and the mean of repeated `predict_action` samples
//! recovers every held-out chunk.
//! Also prints the heads' parameter counts at StarVLA's default size (Qwen3-VL-4B).

use std::path::{Path, PathBuf};

use burn::backend::{Autodiff, NdArray};
use burn::module::{AutodiffModule, Module};
use burn::optim::{AdamWConfig, GradientsParams, Optimizer};
use starvla_core::config::TrainConfig;
use starvla_core::framework::IntoScalarF64;
use starvla_core::{Backbone, Example, Framework, Matrix, RgbImage};
use starvla_models::frameworks::{AnyFramework, BuildContext, build};
use starvla_models::heads::OftHeadConfig;

type AB = Autodiff<NdArray<f32>>;

const T: usize = 4;
const D: usize = 2;

fn model_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/qwen3_vl/model_a")
}

pub(crate) fn cfg(name: &str, extra: &str) -> TrainConfig {
    let text = format!(
        "framework:\n  name: {name}\n  qwenvl: {{base_vlm: '{}', random_init: true}}\n  action_model: {{action_dim: {D}, action_horizon: {T}{extra}}}\n",
        model_dir().display()
    );
    TrainConfig::from_yaml_str(&text, "test.yaml").unwrap()
}

/// burn's RNG is global and the tests of this binary run in parallel threads: each training test
/// holds this lock from its seeded build to its last prediction, and every other test that
/// initialises parameters holds it too, so that no test draws from the RNG in between.
pub(crate) fn rng_lock() -> std::sync::MutexGuard<'static, ()> {
    static RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());
    RNG.lock().unwrap_or_else(|p| p.into_inner())
}

/// Seeded build with every (lazily initialised) parameter materialised; call under [`rng_lock`].
pub(crate) fn seeded_build(cfg: &TrainConfig, seed: u64) -> AnyFramework<AB> {
    <AB as burn::tensor::backend::Backend>::seed(&Default::default(), seed);
    let m = build::<AB>(cfg, &Default::default()).unwrap();
    starvla_core::tensor_io::param_shapes::<AB, _>(&m);
    m
}

/// The chunk of (colour, direction): x moves 0.2 per step left or right, y is +-0.5 by colour.
fn target(color: usize, dir: usize) -> Matrix {
    let sx = if dir == 0 { -1.0 } else { 1.0 };
    let y = if color == 0 { 0.5 } else { -0.5 };
    let rows: Vec<Vec<f32>> = (0..T).map(|t| vec![sx * 0.2 * (t + 1) as f32, y]).collect();
    Matrix::from_rows(&rows).unwrap()
}

fn example(color: usize, dir: usize, variant: u32) -> Example {
    // 32x32 (one visual token after the 2x2 merge), a deterministic speckle per variant.
    let base = if color == 0 { [200u8, 40, 40] } else { [40u8, 40, 200] };
    let mut data = Vec::with_capacity(32 * 32 * 3);
    for i in 0..32 * 32u32 {
        let n = (i.wrapping_mul(2654435761).wrapping_add(variant * 97) >> 27) as u8;
        data.extend(base.iter().map(|&c| c.saturating_add(n)));
    }
    let instruction = if dir == 0 { "move the gripper left" } else { "move the gripper right" };
    Example::new(vec![RgbImage::new(32, 32, data).unwrap()], instruction).with_action(target(color, dir))
}

pub(crate) fn task(variant: u32) -> Vec<Example> {
    (0..4).map(|k| example(k / 2, k % 2, variant + k as u32)).collect()
}

/// Full-batch AdamW until the loss is `factor` times below its start (or `max_steps`); returns the
/// model, the first and the last loss.
fn train(mut model: AnyFramework<AB>, examples: &[Example], lr: f64, max_steps: usize, factor: f64) -> (AnyFramework<AB>, f64, f64) {
    let mut optim = AdamWConfig::new().with_weight_decay(0.0).init::<AB, AnyFramework<AB>>();
    let (mut first, mut last) = (f64::NAN, f64::NAN);
    for step in 0..max_steps {
        let loss = model.forward(examples).unwrap().action_loss().unwrap().clone();
        last = loss.clone().into_scalar_f64();
        if step == 0 {
            first = last;
        }
        if step % 20 == 0 {
            println!("step {step}: loss {last:.5}");
        }
        if last < first / factor {
            println!("step {step}: loss {last:.5} (stop)");
            break;
        }
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(lr, model, grads);
    }
    (model, first, last)
}

fn max_error(pred: burn::tensor::Tensor<NdArray<f32>, 3>, examples: &[Example]) -> f32 {
    let p: Vec<f32> = pred.into_data().iter::<f32>().collect();
    let want: Vec<f32> = examples.iter().flat_map(|e| e.action.as_ref().unwrap().as_slice().to_vec()).collect();
    assert_eq!(p.len(), want.len());
    p.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max)
}

#[test]
#[ignore = "slow learning test: cargo test --release --workspace -- --ignored (CI's slow-test step)"]
fn qwen_oft_learns_the_image_and_instruction_task() {
    let _rng = rng_lock();
    let model = seeded_build(&cfg("QwenOFT", ""), 5);
    let examples: Vec<Example> = task(0).into_iter().chain(task(10)).collect();
    // To 40x below the start: the held-out tolerance below needs the margin.
    let (model, first, last) = train(model, &examples, 2e-3, 300, 40.0);
    println!("QwenOFT L1: {first:.4} -> {last:.4} ({:.1}x)", first / last);
    assert!(last * 5.0 <= first, "loss fell only {first} -> {last}");
    // Unseen speckle variants: the mapping, not the pixels, was learned.
    let held_out = task(100);
    let err = max_error(model.valid().predict_action(&held_out).unwrap(), &held_out);
    println!("QwenOFT held-out max abs action error {err:.4} (tolerance 0.1)");
    assert!(err < 0.1, "max abs error {err}");
}

#[test]
#[ignore = "slow learning test: cargo test --release --workspace -- --ignored (CI's slow-test step)"]
fn qwen_fast_learns_the_task_and_decodes_its_answers() {
    let _rng = rng_lock();
    let mut model = seeded_build(&cfg("QwenFast", ""), 6);
    let examples: Vec<Example> = task(0).into_iter().chain(task(10)).collect();
    // Training without a tokenizer is a named error; fitting on the data saves it in the run dir.
    let err = model.forward(&examples).unwrap_err().to_string();
    assert!(err.contains("no action tokenizer"), "{err}");
    let run = tempfile::tempdir().unwrap();
    model = model.fit_to_data(&examples, run.path()).unwrap();
    let saved = run.path().join("fast_tokenizer");
    assert!(saved.join("processor_config.json").exists() && saved.join("tokenizer.json").exists());
    if let Some(f) = model.action_model.fast() {
        for ex in &examples[..4] {
            println!("answer tokens: {:?}", f.action_ids(ex.action.as_ref().unwrap()).unwrap());
        }
    }
    // To 200x below the start: the answer's end tokens are easy, the action tokens must be sure.
    let (model, first, last) = train(model, &examples, 2e-3, 300, 200.0);
    println!("QwenFast CE: {first:.4} -> {last:.4} ({:.1}x)", first / last);
    assert!(last * 5.0 <= first, "loss fell only {first} -> {last}");
    let held_out = task(100);
    let valid = model.valid();
    let err = max_error(valid.predict_action(&held_out).unwrap(), &held_out);
    // Exactly right tokens leave only the quantisation error: 0.5 / scale * sqrt(T) = 0.1.
    println!("QwenFast held-out max abs action error {err:.4} (tolerance 0.1, the quantisation bound)");
    assert!(err <= 0.1 + 1e-4, "max abs error {err}");

    // The saved tokenizer loads through the config key and tokenises identically.
    let fast = valid.action_model.fast().expect("QwenFast has the FAST head");
    let reloaded = seeded_build(&cfg("QwenFast", &format!(", fast_tokenizer: '{}'", saved.display())), 6);
    let reloaded = reloaded.action_model.fast().expect("QwenFast has the FAST head");
    for ex in &examples {
        let a = ex.action.as_ref().unwrap();
        assert_eq!(fast.action_ids(a).unwrap(), reloaded.action_ids(a).unwrap());
    }
    // Answers that do not decode are errors naming why, never zeros.
    let err = fast.decode_answer(&[fast.end_token]).unwrap_err().to_string();
    assert!(err.contains("0 DCT coefficients"), "{err}");
    let err = fast.decode_answer(&[3, fast.end_token]).unwrap_err().to_string();
    assert!(err.contains("token 3 is not an action token"), "{err}");
}

/// QwenOFT with `include_state`: the image is the same grey for all, the state's first value
/// (+-0.5, written into the prompt as bins 64 / 192) sets y and the instruction the x direction,
/// so only a model that reads the state text can fit it.
#[test]
#[ignore = "slow learning test: cargo test --release --workspace -- --ignored (CI's slow-test step)"]
fn qwen_oft_reads_the_state_written_as_text() {
    let _rng = rng_lock();
    let text = format!(
        "framework:\n  name: QwenOFT\n  qwenvl: {{base_vlm: '{}', random_init: true}}\n  action_model: {{action_dim: {D}, action_horizon: {T}, state_dim: 2}}\n\
         datasets: {{vla_data: {{include_state: true}}}}\n",
        model_dir().display()
    );
    let cfg = TrainConfig::from_yaml_str(&text, "test.yaml").unwrap();
    let model = seeded_build(&cfg, 11);
    let scene = |s: usize, dir: usize, variant: u32| {
        let mut ex = example(0, dir, variant);
        let mut data = Vec::with_capacity(32 * 32 * 3);
        for i in 0..32 * 32u32 {
            let n = (i.wrapping_mul(2654435761).wrapping_add(variant * 97) >> 27) as u8;
            data.extend([120u8 + n; 3]);
        }
        ex.images = vec![RgbImage::new(32, 32, data).unwrap()];
        let st = if s == 0 { 0.5f32 } else { -0.5 };
        ex.action = Some(target(s, dir));
        ex.with_state(Matrix::from_rows(&[vec![st, 0.1]]).unwrap())
    };
    let set = |v: u32| (0..4).map(|k| scene(k / 2, k % 2, v + k as u32)).collect::<Vec<_>>();
    let examples: Vec<Example> = set(0).into_iter().chain(set(10)).collect();
    let err = model.forward(&[example(0, 0, 0)]).unwrap_err().to_string();
    assert!(err.contains("no `state`"), "{err}");
    let (model, first, last) = train(model, &examples, 2e-3, 300, 40.0);
    println!("QwenOFT + state text L1: {first:.4} -> {last:.4} ({:.1}x)", first / last);
    assert!(last * 5.0 <= first, "loss fell only {first} -> {last}");
    let held_out = set(100);
    let err = max_error(model.valid().predict_action(&held_out).unwrap(), &held_out);
    println!("QwenOFT + state text held-out max abs action error {err:.4} (tolerance 0.1)");
    assert!(err < 0.1, "max abs error {err}");
}

/// A flow framework's config: StarVLA's keys, the DiT scaled down to the 64-wide backbone.
pub(crate) fn flow_cfg(name: &str, head: &str) -> TrainConfig {
    let text = format!(
        "framework:\n  name: {name}\n  qwenvl: {{base_vlm: '{}', random_init: true}}\n  action_model:\n    \
         action_dim: {D}\n    action_horizon: {T}\n    hidden_size: 64\n    num_target_vision_tokens: 4\n    \
         num_inference_timesteps: 4\n    repeated_diffusion_steps: 4\n{head}\ntrainer: {{repeated_diffusion_steps: 4}}\n",
        model_dir().display()
    );
    TrainConfig::from_yaml_str(&text, "test.yaml").unwrap()
}

fn mean(xs: &[f64]) -> f64 {
    xs.iter().sum::<f64>() / xs.len() as f64
}

/// Full-batch AdamW on the (noisy) flow-matching loss: runs until the mean of the last 10 losses
/// is `factor` times below the mean of the first 10 (or `max_steps`); returns the model and both
/// means.
fn train_flow(mut model: AnyFramework<AB>, examples: &[Example], lr: f64, max_steps: usize, factor: f64) -> (AnyFramework<AB>, f64, f64, usize) {
    let mut optim = AdamWConfig::new().with_weight_decay(0.0).init::<AB, AnyFramework<AB>>();
    let mut losses = Vec::new();
    for step in 0..max_steps {
        let loss = model.forward(examples).unwrap().action_loss().unwrap().clone();
        losses.push(loss.clone().into_scalar_f64());
        if step % 20 == 0 {
            println!("step {step}: loss {:.5}", losses[step]);
        }
        if losses.len() >= 20 && mean(&losses[losses.len() - 10..]) * factor < mean(&losses[..10]) {
            break;
        }
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(lr, model, grads);
    }
    let n = losses.len();
    (model, mean(&losses[..10]), mean(&losses[n.saturating_sub(10)..]), n)
}

/// Trains a flow framework on the task and checks the loss and the sample means on held-out
/// variants: each of the 4 held-out scenes sampled `SAMPLES` times (fresh noise each), the
/// per-entry mean within `TOL` of the target chunk (targets span [-0.8, 0.8]).
fn check_flow_learns(label: &str, cfg: &TrainConfig, seed: u64, lr: f64, max_steps: usize) {
    // 32 draws; 0.2 over all 32 entries of 4 chunks, as the Vit flow tests. Measured: QwenGR00T
    // 0.108, QwenPI 0.117, QwenPI_v3 0.146 (with 64 draws 0.093 / 0.108 / 0.155: v3's residual
    // is bias of the short training, not sampling noise).
    const SAMPLES: usize = 32;
    const TOL: f32 = 0.2;
    let started = std::time::Instant::now();
    let _rng = rng_lock();
    let model = seeded_build(cfg, seed);
    assert_eq!(model.name(), label);
    let examples: Vec<Example> = task(0).into_iter().chain(task(10)).collect();
    // To 20x below the start (means of 10); training on to 40x did not bring the sample means closer
    // (QwenGR00T: 0.093 at 20x, 0.101 at 40x with 16 samples).
    let (model, first, last, steps) = train_flow(model, &examples, lr, max_steps, 20.0);
    println!("{label} flow MSE (mean of 10): {first:.4} -> {last:.4} ({:.1}x) in {steps} steps", first / last);
    assert!(last * 5.0 <= first, "{label}: loss fell only {first} -> {last}");
    let held_out = task(100);
    let batch: Vec<Example> = held_out.iter().flat_map(|e| std::iter::repeat_n(e.clone(), SAMPLES)).collect();
    let valid = model.valid();
    let p: Vec<f32> = valid.predict_action(&batch).unwrap().into_data().iter::<f32>().collect();
    let n = T * D;
    let (mut mean_err, mut sample_err) = (0.0f32, 0.0f32);
    for (k, ex) in held_out.iter().enumerate() {
        let want = ex.action.as_ref().unwrap().as_slice();
        for j in 0..n {
            let draws: Vec<f32> = (0..SAMPLES).map(|s| p[(k * SAMPLES + s) * n + j]).collect();
            let m = draws.iter().sum::<f32>() / SAMPLES as f32;
            mean_err = mean_err.max((m - want[j]).abs());
            sample_err = draws.iter().fold(sample_err, |e, d| e.max((d - want[j]).abs()));
        }
    }
    println!(
        "{label} held-out: max abs error of the {SAMPLES}-sample mean {mean_err:.4} (tolerance {TOL}); \
         of any single sample {sample_err:.4}; {:.0} s",
        started.elapsed().as_secs_f64()
    );
    assert!(mean_err <= TOL, "{label}: sample mean {mean_err} from the target");
}

#[test]
#[ignore = "slow learning test: cargo test --release --workspace -- --ignored (CI's slow-test step)"]
fn qwen_gr00t_learns_the_image_and_instruction_task() {
    let head = "    action_model_type: DiT-B\n    diffusion_model_cfg: {num_layers: 4, attention_mode: interleaved, \
                num_attention_heads: 2, attention_head_dim: 16, output_dim: 32, dropout: 0.0}";
    check_flow_learns("QwenGR00T", &flow_cfg("QwenGR00T", head), 7, 2e-3, 400);
}

#[test]
#[ignore = "slow learning test: cargo test --release --workspace -- --ignored (CI's slow-test step)"]
fn qwen_pi_learns_the_image_and_instruction_task() {
    // Width = the LLM's 64, one DiT block per LLM layer (3).
    let head = "    action_model_type: LayerwiseFM\n    diffusion_model_cfg: {attention_head_dim: 16, output_dim: 32, dropout: 0.0}";
    check_flow_learns("QwenPI", &flow_cfg("QwenFM", head), 8, 2e-3, 400);
}

#[test]
#[ignore = "slow learning test: cargo test --release --workspace -- --ignored (CI's slow-test step)"]
fn qwen_pi_v3_learns_the_image_and_instruction_task() {
    // Projectors 64 -> 32 per LLM layer, all-cross-attention DiT.
    let head = "    action_model_type: LayerwiseFM\n    diffusion_model_cfg: {action_dit_hidden_dim: 32, attention_head_dim: 16, output_dim: 32, dropout: 0.0}";
    check_flow_learns("QwenPI_v3", &flow_cfg("QwenPI_v3", head), 9, 2e-3, 400);
}

#[test]
fn head_parameter_counts_at_starvla_default_sizes() {
    // Initialising the head draws from the RNG too.
    let _rng = rng_lock();
    use starvla_models::qwen3_vl::config::{QWEN3_VL_4B_CONFIG, Qwen3VlConfig};
    let c = Qwen3VlConfig::from_json_str(QWEN3_VL_4B_CONFIG, "4b").unwrap();
    let h = c.text_config.hidden_size;
    // OFT at Qwen3-VL-4B: input H, MLPResNet width 2H, 7-dim actions, chunk 8 (StarVLA defaults).
    let oft = OftHeadConfig::new(h, 2 * h, 7, 8).init::<NdArray<f32>>(&Default::default());
    let n_oft = oft.num_params();
    println!("OFT head (Qwen3-VL-4B, H={h}, hidden 2H, D=7): {n_oft} parameters");
    let expected = 2 * h + (h * 2 * h + 2 * h) + 2 * (2 * 2 * h + 2 * h * 2 * h + 2 * h) + 2 * 2 * h + (2 * h * 7 + 7);
    assert_eq!(n_oft, expected);
    // FAST, built: QwenFast on the tiny snapshot (untied embeddings) adds its 2048 action tokens
    // after the tokenizer's last id; the embedding and the LM head each grow by the rows past the
    // snapshot's vocabulary, and nothing else is added.
    let fast_cfg = cfg("QwenFast", "");
    let plain = starvla_models::frameworks::qwen_backbone::<NdArray<f32>>(&fast_cfg.framework, &BuildContext::of(&fast_cfg), &Default::default()).unwrap();
    let (vocab, hidden, tied) = (plain.config.text_config.vocab_size, plain.hidden_size(), plain.config.tied_embeddings());
    let model = build::<NdArray<f32>>(&fast_cfg, &Default::default()).unwrap();
    let (head, qwen) = (model.action_model.fast().expect("the FAST head"), model.qwen_vl_interface.qwen().expect("a Qwen-VL backbone"));
    let first = head.action_token_base as usize;
    assert_eq!(qwen.tokenizer.tokenizer.token_to_id("<robot_action_0>"), Some(first as u32));
    let rows = qwen.config.text_config.vocab_size;
    assert_eq!(rows, vocab.max(first + 2048), "the vocabulary ends after the last action token");
    let added = model.num_params() - plain.num_params();
    println!("FAST on the tiny snapshot: vocabulary {vocab} -> {rows} rows (first action id {first}), {added} new parameters");
    assert!(rows > vocab && !tied);
    assert_eq!(added, 2 * (rows - vocab) * hidden, "embedding + LM head rows, nothing else");
    // At Qwen3-VL-4B (tied, hidden 2560, vocabulary 151936, tokenizer 151669 ids) the same rule
    // gives 153717 rows: (153717 - 151936) x 2560 = 4,559,360 parameters (README).
}

/// Every Qwen head on every Qwen-VL family from one YAML, only `framework.qwenvl.base_vlm`
/// changed (a Qwen3-VL snapshot, a Qwen2.5-VL one, a Qwen3.5 one): one AdamW step that changes the
/// backbone's and the head's weights and lowers nothing to NaN, then `predict_action` of the
/// configured shape. (QwenFast fits its action tokenizer on the examples first.)
#[test]
fn every_qwen_head_trains_a_step_and_predicts_on_every_qwen_vl_family() {
    let _rng = rng_lock();
    let examples: Vec<Example> = task(0);
    let dit = "    action_model_type: DiT-B\n    diffusion_model_cfg: {num_layers: 2, num_attention_heads: 2, attention_head_dim: 16, output_dim: 32}";
    let pi = "    diffusion_model_cfg: {attention_head_dim: 16, output_dim: 32}";
    let pi3 = "    diffusion_model_cfg: {action_dit_hidden_dim: 32, attention_head_dim: 16, output_dim: 32}";
    let qwen3 = model_dir();
    let qwen2_5 = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/qwen2_5_vl/model_a");
    let qwen3_5 = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/qwen3_5/model_a");
    for (name, c) in [
        ("QwenOFT", cfg("QwenOFT", "")),
        ("QwenFast", cfg("QwenFast", "")),
        ("QwenGR00T", flow_cfg("QwenGR00T", dit)),
        ("QwenPI", flow_cfg("QwenPI", pi)),
        ("QwenPI_v3", flow_cfg("QwenPI_v3", pi3)),
    ] {
        for dir in [&qwen3, &qwen2_5, &qwen3_5] {
            let mut c = c.clone();
            c.framework.qwenvl.as_mut().unwrap().base_vlm = Some(dir.display().to_string());
            let label = format!("{name} on {}", dir.parent().unwrap().file_name().unwrap().to_string_lossy());
            let mut model = seeded_build(&c, 5);
            let run = tempfile::tempdir().unwrap();
            model = model.fit_to_data(&examples, run.path()).unwrap();
            let embed = |m: &AnyFramework<AB>| -> Vec<f32> {
                let mut v = Vec::new();
                m.visit(&mut FirstParams(&mut v));
                v
            };
            let before = embed(&model);
            let loss = model.forward(&examples).unwrap().weighted_total(|_| 1.0).unwrap();
            let value = loss.clone().into_scalar_f64();
            assert!(value.is_finite() && value > 0.0, "{label}: loss {value}");
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            let mut optim = AdamWConfig::new().init::<AB, AnyFramework<AB>>();
            model = optim.step(1e-3, model, grads);
            let after = embed(&model);
            assert!(after.iter().all(|x| x.is_finite()), "{label}: non-finite weights after the step");
            assert_ne!(before, after, "{label}: the step changed nothing");
            let a = model.valid().predict_action(&examples).unwrap();
            assert_eq!(a.dims(), [examples.len(), T, D], "{label}");
            println!("{label}: loss {value:.4}, predict_action {:?}", a.dims());
        }
    }
}

/// The first values of every float parameter (the backbone's come first, then the head's).
struct FirstParams<'a>(&'a mut Vec<f32>);

impl burn::module::ModuleVisitor<AB> for FirstParams<'_> {
    fn visit_float<const N: usize>(&mut self, param: &burn::module::Param<burn::tensor::Tensor<AB, N>>) {
        self.0.extend(param.val().flatten::<1>(0, N - 1).narrow(0, 0, 1).into_data().iter::<f32>());
    }
}
