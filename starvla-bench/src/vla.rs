//! Training throughput and `predict_action` latency of one framework, built from its shipped
//! config exactly as `starvla-train` builds it, stepped by the trainer's own `train_step`.

use std::path::Path;
use std::time::Instant;

use burn::module::{AutodiffModule, Module};
use burn::optim::GradientsParams;
use burn::tensor::backend::{AutodiffBackend, Backend};
use serde_json::{Value, json};
use starvla_core::recompute::RecomputedTraining;
use starvla_core::{Error, Example, Framework, Losses, Result};
use starvla_models::frameworks::{AnyFramework, build};
use starvla_models::qwen3_vl::{MultimodalBatch, named_positions};
use starvla_train::data::BatchSource;
use starvla_train::optim::{GroupedAdamW, ParamGroups};
use starvla_train::trainer::train_step;

use crate::memory::MemorySampler;
use crate::workload::{self, Size};

/// Where a training step's time went (seconds, medians).
struct Phases {
    /// The forward pass without a graph (the losses).
    forward: f64,
    /// Of it, the time until `forward` returned, before the synchronisation: the host's time to
    /// queue the work. Close to `forward`, the pass is bound by the host, not the GPU.
    forward_queued: f64,
    /// The forward and backward passes as [`train_step`] runs them (recomputed per layer when the
    /// framework does), without clipping and the optimizer.
    forward_backward: f64,
    /// The global gradient norm alone.
    grad_norm: f64,
    /// The whole optimizer step (norm, clipping factor, AdamW), on the gradients of a backward pass.
    optimizer: f64,
}

/// Each phase a median of `runs` synchronised runs on `examples` after one untimed run. The
/// optimizer's runs update `model` (returned) as training would.
fn phases<AB: AutodiffBackend>(
    cfg: &starvla_core::config::TrainConfig,
    mut model: AnyFramework<AB>,
    opt: &mut GroupedAdamW<AB>,
    examples: &[Example],
    runs: usize,
    device: &AB::Device,
) -> Result<(Phases, AnyFramework<AB>)>
where
    AnyFramework<AB>: AutodiffModule<AB, InnerModule = AnyFramework<AB::InnerBackend>>,
{
    let weight = |n: &str| cfg.trainer.loss_scale.weight(n);
    let valid = model.valid();
    // One run more than timed, first: kernels the training step did not use compile there.
    let (mut forward, mut forward_queued) = (Vec::new(), Vec::new());
    for i in 0..=runs {
        crate::profile::region(crate::profile::Scope::Forward, i > 0);
        let t = Instant::now();
        let losses = valid.forward(examples)?;
        let queued = t.elapsed().as_secs_f64();
        sync::<AB>(device)?;
        crate::profile::region(crate::profile::Scope::Forward, false);
        if i > 0 {
            forward.push(t.elapsed().as_secs_f64());
            forward_queued.push(queued);
        }
        drop(losses);
    }
    drop(valid);
    let objective = |l: &Losses<AB>| l.weighted_total(weight);
    let (mut forward_backward, mut grad_norm, mut optimizer) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..=runs {
        let t = Instant::now();
        let grads = match model.recomputed_step(examples, &objective) {
            Some(step) => step?.1,
            None => GradientsParams::from_grads(objective(&model.forward(examples)?)?.backward(), &model),
        };
        sync::<AB>(device)?;
        let t_norm = Instant::now();
        let norm = opt.grad_norm(&model, &grads);
        sync::<AB>(device)?;
        drop(norm);
        let t_opt = Instant::now();
        let (m, stats) = opt.step(model, grads, 1.0)?;
        model = m;
        sync::<AB>(device)?;
        drop(stats);
        if i > 0 {
            forward_backward.push((t_norm - t).as_secs_f64());
            grad_norm.push((t_opt - t_norm).as_secs_f64());
            optimizer.push(t_opt.elapsed().as_secs_f64());
        }
    }
    let p = Phases {
        forward: median(forward),
        forward_queued: median(forward_queued),
        forward_backward: median(forward_backward),
        grad_norm: median(grad_norm),
        optimizer: median(optimizer),
    };
    Ok((p, model))
}

/// What one framework run measures.
#[derive(Debug, Clone)]
pub struct VlaArgs {
    pub size: Size,
    pub batch: usize,
    pub views: usize,
    pub side: usize,
    pub steps: usize,
    pub warmup: usize,
    pub infer_batches: Vec<usize>,
    pub infer_runs: usize,
    pub bf16: bool,
    /// Extra `--a.b value` overrides for this run (e.g. freezing the VLM).
    pub overrides: Vec<String>,
    /// A label for the variant (e.g. `vlm-frozen`).
    pub variant: Option<String>,
}

/// The same micro-batch every step (its content does not change the cost).
struct Repeat(Vec<Example>, u64);

impl BatchSource for Repeat {
    fn next_batch(&mut self) -> Result<Vec<Example>> {
        self.1 += 1;
        Ok(self.0.clone())
    }
    fn cursor(&self) -> u64 {
        self.1
    }
    fn seek(&mut self, c: u64) {
        self.1 = c;
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn sync<B: Backend>(device: &B::Device) -> Result<()> {
    B::sync(device).map_err(|e| Error::Input(format!("device synchronisation failed: {e:?}")))
}

fn count_params<B: Backend, M: Module<B>>(m: &M) -> usize {
    m.num_params()
}

/// The tokenised prompt batch a Qwen framework's backbone builds for `examples`, with the
/// positions of the head's named tokens (what the PyTorch reference is fed). `None` for
/// QwenFast, whose answer tokens follow the prompt.
pub fn prompt_batch<B: Backend>(model: &AnyFramework<B>, examples: &[Example]) -> Result<Option<(MultimodalBatch, Value)>> {
    let Some(bb) = model.qwen_vl_interface.qwen().filter(|_| model.action_model.fast().is_none()) else {
        return Ok(None);
    };
    let request = model.backbone_request(examples)?;
    let batch = bb.prepare_rendered(&bb.user_turns(&request)?)?;
    let named = named_positions(&bb.tokenizer, &batch, &request.named_tokens)?;
    Ok(Some((batch, json!(named))))
}

/// The median time of the backbone's pass over `examples` (`None` for QwenFast, whose backbone
/// pass is its answer's prefill).
fn prefill_ms<B: Backend>(model: &AnyFramework<B>, examples: &[Example], runs: usize, device: &B::Device) -> Result<Option<f64>> {
    if model.qwen_vl_interface.qwen().is_none() || model.action_model.fast().is_some() {
        return Ok(None);
    }
    Ok(Some(median_ms::<B, _>(runs, device, false, || model.encode(examples))?))
}

/// The median of `runs` timed calls of `f` (each synchronised), after two untimed ones; with
/// `profiled`, the timed calls are the profile's `predict` region.
fn median_ms<B: Backend, T>(runs: usize, device: &B::Device, profiled: bool, mut f: impl FnMut() -> Result<T>) -> Result<f64> {
    let mut ts = Vec::with_capacity(runs);
    for i in 0..runs + 2 {
        crate::profile::region(crate::profile::Scope::Predict, profiled && i >= 2);
        let t = Instant::now();
        let out = f()?;
        sync::<B>(device)?;
        let dt = t.elapsed().as_secs_f64();
        crate::profile::region(crate::profile::Scope::Predict, false);
        if i >= 2 {
            ts.push(dt * 1e3);
        }
        drop(out);
    }
    Ok(median(ts))
}

/// The workload as the PyTorch reference reads it: token ids, masks, image grids, positions.
fn workload_json(batch: &MultimodalBatch, named: &Value) -> Value {
    let (_, row, grids) = batch.pixel_values();
    json!({
        "input_ids": batch.input_ids,
        "attention_mask": batch.attention_mask,
        "image_grid_thw": grids,
        "pixel_row": row,
        "named_positions": named,
    })
}

/// The head's sizes for the PyTorch twin (counted parameters are compared, not trusted).
fn head_json(cfg: &starvla_core::config::TrainConfig, hidden: usize, layers: usize) -> Result<Value> {
    use starvla_models::heads::{PiVariant, gr00t_head_config, pi_head_config};
    let am = &cfg.framework.action_model;
    Ok(match cfg.framework.name.as_str() {
        "QwenOFT" => json!({"type": "oft", "input_dim": hidden, "hidden_dim": am.oft().and_then(|o| o.action_hidden_dim).unwrap_or(2 * hidden),
                           "action_dim": am.padded_action_dim(), "horizon": am.horizon_or(8), "num_blocks": 2}),
        "QwenGR00T" | "QwenPI" => {
            let (flow, file) = (am.flow().expect("a flow framework's section"), cfg.source.as_str());
            let h = if cfg.framework.name == "QwenGR00T" {
                gr00t_head_config(am, flow, hidden, file)?
            } else {
                pi_head_config(am, flow, hidden, layers, PiVariant::Layerwise, file)?
            };
            json!({"type": if cfg.framework.name == "QwenGR00T" { "gr00t" } else { "pi" },
                   "heads": h.dit.num_attention_heads, "head_dim": h.dit.attention_head_dim, "layers": h.dit.num_layers,
                   "output_dim": h.dit.output_dim, "cross_attention_dim": h.dit.cross_attention_dim,
                   "interleaved": h.dit.attention_mode == starvla_core::config::AttentionMode::Interleaved,
                   "dropout": h.dit.dropout, "pre_output": h.pre_output, "action_dim": h.action_dim, "horizon": h.action_horizon,
                   "state_dim": h.state_dim, "hidden_size": h.hidden_size, "future_tokens": h.num_target_vision_tokens,
                   "max_seq_len": h.max_seq_len, "repeat": h.repeated_diffusion_steps, "inference_steps": h.num_inference_timesteps,
                   "beta": [h.noise_beta_alpha, h.noise_beta_beta], "noise_s": h.noise_s, "buckets": h.num_timestep_buckets})
        }
        other => json!({"type": other}),
    })
}

/// Trains `framework` for `warmup + steps` steps and times `predict_action`; one JSON object.
pub fn run<AB: AutodiffBackend>(
    framework: &str,
    args: &VlaArgs,
    snapshot: &Path,
    device: &AB::Device,
    sampler: Option<&MemorySampler>,
    emit: &mut dyn FnMut(&Value) -> Result<()>,
) -> Result<Value>
where
    AnyFramework<AB>: AutodiffModule<AB, InnerModule = AnyFramework<AB::InnerBackend>>,
{
    let cfg = workload::framework_config(framework, snapshot, args.batch, args.bf16, &args.overrides)?;
    let panics_before = crate::panics::count();
    let t0 = Instant::now();
    let model = build::<AB>(&cfg, device)?;
    let (horizon, action_dim) = (model.action_horizon(), model.action_dim());
    let state_dim = cfg.framework.action_model.state_dim().unwrap_or(7);
    let examples = workload::examples(args.batch, args.views, args.side, state_dim, horizon, action_dim, 7)?;
    let scratch = tempfile::tempdir().map_err(|e| Error::io("temporary directory", e))?;
    let model = model.fit_to_data(&examples, scratch.path())?;
    let prompt = prompt_batch(&model, &examples)?;
    let seq_len = prompt.as_ref().map(|(b, _)| b.seq_len());
    let (hidden, layers) = (starvla_core::Backbone::hidden_size(&model.qwen_vl_interface), starvla_core::Backbone::num_layers(&model.qwen_vl_interface));
    let groups = ParamGroups::with_lora::<AB, _>(&model, &cfg.trainer, cfg.lora.as_ref())?;
    let (trainable, frozen) = (groups.trainable(), groups.frozen_count);
    let mut model = groups.stop_frozen_gradients::<AB, _>(model);
    let mut opt = GroupedAdamW::<AB>::new(groups, &cfg.trainer)?;
    sync::<AB>(device)?;
    let init_s = t0.elapsed().as_secs_f64();
    eprintln!("[{framework}] {} built in {init_s:.1} s: {trainable} trainable, {frozen} frozen parameters, prompt {seq_len:?} tokens", args.size.name());

    // What the PyTorch reference needs to build the same model and inputs, written before our
    // training starts: a run that fails (out of memory) still gets its PyTorch figure.
    let mut plan = json!({
        "bench": "vla_plan", "framework": framework, "variant": args.variant, "size": args.size.name(),
        "backend": std::any::type_name::<AB>(), "batch": args.batch, "views": args.views, "image_side": args.side, "seq_len": seq_len,
        "trainable_params": trainable, "frozen_params": frozen, "head": head_json(&cfg, hidden, layers)?,
        "overrides": args.overrides,
    });
    if let Some((batch, named)) = &prompt {
        plan["workload"] = workload_json(batch, named);
    }
    emit(&plan)?;

    let mut source = Repeat(examples.clone(), 0);
    let mut first_step_s = None;
    let mut losses = Vec::new();
    let mut times = Vec::new();
    let total = args.warmup + args.steps;
    let mut out = None;
    for i in 0..total {
        if i == args.warmup
            && let Some(s) = sampler
        {
            s.reset();
        }
        let t = Instant::now();
        let (m, o) = train_step::<AB, _>(&cfg, model, &mut opt, &mut source, 1.0)?;
        model = m;
        sync::<AB>(device)?;
        let dt = t.elapsed().as_secs_f64();
        if i == 0 {
            first_step_s = Some(dt);
            losses.push(o.read().objective);
            eprintln!("[{framework}] first step {dt:.1} s (kernel compilation)");
        }
        if i >= args.warmup {
            times.push(dt);
        }
        out = Some(o);
    }
    if let Some(o) = &out {
        losses.push(o.read().objective);
    }
    // The same steps without a synchronisation between them (the trainer's steady state).
    let pipelined = {
        let t = Instant::now();
        for _ in 0..args.steps {
            let (m, _) = train_step::<AB, _>(&cfg, model, &mut opt, &mut source, 1.0)?;
            model = m;
        }
        sync::<AB>(device)?;
        t.elapsed().as_secs_f64() / args.steps.max(1) as f64
    };
    let train_peak = sampler.map(MemorySampler::peak_mib);
    let pools = sampler.and_then(MemorySampler::pool_peaks_mib);
    let (p, model) = phases::<AB>(&cfg, model, &mut opt, &examples, args.steps.max(1), device)?;
    let step_s = median(times.clone());
    eprintln!(
        "[{framework}] step {:.3} s median ({:.1} samples/s), pipelined {:.3} s, peak {train_peak:?} MiB (cubecl's pools at most: in use, reserved {pools:?} MiB), loss {losses:?}",
        step_s,
        args.batch as f64 / step_s,
        pipelined
    );
    eprintln!(
        "[{framework}] of a step: forward without a graph {:.3} s (queued by the host in {:.3} s), forward + backward (as the trainer runs them, no optimizer) {:.3} s, optimizer {:.3} s of which the gradient norm {:.3} s (medians)",
        p.forward, p.forward_queued, p.forward_backward, p.optimizer, p.grad_norm
    );
    drop(opt);

    let valid = model.valid();
    drop(model);
    let inner_device = device.clone();
    let mut infer = serde_json::Map::new();
    // A FAST answer from random weights is no action chunk (decoding it is an error, by design).
    let infer_batches: &[usize] = if valid.action_model.fast().is_some() { &[] } else { &args.infer_batches };
    for &b in infer_batches {
        let ex = workload::examples(b, args.views, args.side, state_dim, horizon, action_dim, 11)?;
        let ms = median_ms::<AB::InnerBackend, _>(args.infer_runs, &inner_device, b == 1, || valid.predict_action(&ex))?;
        eprintln!("[{framework}] predict_action batch {b}: {ms:.1} ms median");
        infer.insert(format!("predict_ms_bs{b}"), json!(ms));
    }
    // The VLM's prefill alone at batch 1 (the backbone's pass with the head's prompt, every
    // hidden state kept as the heads read them).
    if let Some(ms) = prefill_ms(&valid, &workload::examples(1, args.views, args.side, state_dim, horizon, action_dim, 11)?, args.infer_runs, &inner_device)? {
        eprintln!("[{framework}] backbone prefill batch 1: {ms:.1} ms median");
        infer.insert("prefill_ms_bs1".into(), json!(ms));
    }
    let mut v = json!({
        "bench": "vla_train", "framework": framework, "variant": args.variant, "size": args.size.name(),
        "backend": std::any::type_name::<AB>(), "batch": args.batch, "views": args.views, "image_side": args.side,
        "seq_len": seq_len, "trainable_params": trainable, "frozen_params": frozen,
        "params": count_params::<AB::InnerBackend, _>(&valid),
        "init_s": init_s, "first_step_s": first_step_s, "step_s_median": step_s, "samples_per_s": args.batch as f64 / step_s,
        "step_s_pipelined": pipelined, "samples_per_s_pipelined": args.batch as f64 / pipelined,
        "forward_s_median": p.forward, "forward_queued_s_median": p.forward_queued, "forward_backward_s_median": p.forward_backward,
        "optimizer_s_median": p.optimizer, "grad_norm_s_median": p.grad_norm,
        "steps": args.steps, "warmup": args.warmup, "loss_first_last": losses, "peak_gpu_mib": train_peak,
        "pool_in_use_mib": pools.map(|p| p.0), "pool_reserved_mib": pools.map(|p| p.1),
        "head": head_json(&cfg, hidden, layers)?,
        "overrides": args.overrides,
    });
    for (k, x) in infer {
        v[k] = x;
    }
    let panics = crate::panics::count() - panics_before;
    if panics > 0 {
        eprintln!(
            "[{framework}] warning: {panics} panics during this run (cubecl's device thread drops a task it cannot allocate for): these figures are not trustworthy"
        );
    }
    v["panics"] = json!(panics);
    if let Some((batch, named)) = &prompt {
        v["workload"] = workload_json(batch, named);
    }
    Ok(v)
}
