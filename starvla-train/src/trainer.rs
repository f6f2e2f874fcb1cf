//! The training loop: micro-batches accumulated into one optimizer step, the schedule, global
//! clipping, logging, evaluation and checkpoints with full resume state.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::time::Instant;

use burn::module::AutodiffModule;
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::tensor::backend::AutodiffBackend;
use burn::tensor::{Tensor, TensorData, backend::Backend};
use serde_json::json;
use starvla_core::checkpoint::{RunDir, TrainState};
use starvla_core::config::{LoraSave, TrainConfig};
use starvla_core::nn::{is_lora_param, merge_lora};
use starvla_core::framework::IntoScalarF64;
use starvla_core::tensor_io::{HostTensor, LoadOptions, TensorSource, collect_params, load_module};
use starvla_core::{Error, Example, Framework, Losses, Result};

use crate::data::BatchSource;
use crate::optim::{GroupedAdamW, ParamGroups};
use crate::progress::Progress;

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct LogLine {
    pub step: u64,
    /// The objective (`sum scale * loss`) averaged over the step's micro-batches.
    pub loss: f64,
    /// Each named loss, averaged likewise.
    pub losses: BTreeMap<String, f64>,
    /// Learning rate per group.
    pub lr: BTreeMap<String, f64>,
    pub grad_norm: f64,
    pub samples_per_s: f64,
    /// Action MSE on the held-out batch (normalised units), at evaluation steps.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eval_action_mse: Option<f64>,
    /// Closed-loop success in the simulator (`trainer.sim_eval`), at evaluation steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closed_loop: Option<ClosedLoop>,
}

/// One closed-loop evaluation: seeded episodes of a simulator task driven by the model.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClosedLoop {
    pub task: String,
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: f64,
    /// 95% Wilson score interval of the success rate.
    pub ci95: [f64; 2],
    /// The evaluation's `results.json` (protocol and every episode).
    pub results: std::path::PathBuf,
}

/// Called at every evaluation step with the step and the model (no autodiff): closed-loop
/// evaluation (`crate::sim_eval`).
pub type ClosedLoopHook<'a, IM> = &'a mut dyn FnMut(u64, &IM) -> Result<ClosedLoop>;

/// Knobs that are not part of the StarVLA config.
#[derive(Debug, Clone, Default)]
pub struct TrainOptions {
    /// Overrides `trainer.max_train_steps` (CI runs the default job shortened).
    pub max_steps: Option<u64>,
    /// Print progress to stderr.
    pub progress: bool,
}

/// What a finished run returns.
pub struct TrainOutcome<M> {
    pub model: M,
    pub steps: u64,
    pub history: Vec<LogLine>,
}

/// Action MSE of `model` on `examples` (normalised units, real dimensions only).
pub fn action_mse<B: Backend, F: Framework<B>>(model: &F, examples: &[Example]) -> Result<f64> {
    let pred = model.predict_action(examples)?;
    let [b, t, d] = pred.dims();
    let device = pred.device();
    let mut target = Vec::with_capacity(b * t * d);
    let mut mask = Vec::with_capacity(b * t * d);
    for (i, ex) in examples.iter().enumerate() {
        let a = ex.require_action(i)?;
        let (padded, m) = a.pad_cols(d, 0.0)?;
        target.extend_from_slice(padded.as_slice());
        for _ in 0..t {
            mask.extend(m.iter().map(|&v| v as u8 as f32));
        }
    }
    let target = Tensor::<B, 3>::from_data(TensorData::new(target, [b, t, d]), &device);
    let mask = Tensor::<B, 3>::from_data(TensorData::new(mask, [b, t, d]), &device);
    let diff = (pred - target) * mask.clone();
    Ok((diff.square().sum() / mask.sum().clamp_min(1.0)).into_scalar_f64())
}

/// The loss and learning-rate curves, redrawn at every save.
pub const CURVES_FILE: &str = "training_curves.png";

/// Names of LoRA adapter tensors inside the train state of a merged-LoRA checkpoint.
const ADAPTER_PREFIX: &str = "lora_adapter.";

fn adapter_tensors(state: &TrainState) -> BTreeMap<String, HostTensor> {
    state
        .tensors
        .iter()
        .filter_map(|(k, v)| k.strip_prefix(ADAPTER_PREFIX).map(|p| (p.to_string(), v.clone())))
        .collect()
}

/// The model file's tensors, and the extra tensors the train state must carry: without LoRA
/// every parameter; with `lora.save: merged` the merged model (adapters go to the train state
/// so a resume can unmerge); with `lora.save: adapters` only the parameters that train.
fn checkpoint_tensors<AB, M>(
    cfg: &TrainConfig,
    model: &M,
    groups: &crate::optim::ParamGroups,
) -> (BTreeMap<String, HostTensor>, BTreeMap<String, HostTensor>)
where
    AB: AutodiffBackend,
    M: AutodiffModule<AB>,
{
    let valid = model.valid();
    match cfg.lora.as_ref().map(|l| l.save) {
        None => (collect_params::<AB::InnerBackend, _>(&valid, None), BTreeMap::new()),
        Some(LoraSave::Merged) => {
            let all = collect_params::<AB::InnerBackend, _>(&valid, None);
            let adapters = all
                .iter()
                .filter(|(k, _)| is_lora_param(k))
                .map(|(k, v)| (format!("{ADAPTER_PREFIX}{k}"), v.clone()))
                .collect();
            let (merged, _) = merge_lora::<AB::InnerBackend, _>(valid);
            (collect_params::<AB::InnerBackend, _>(&merged, None), adapters)
        }
        Some(LoraSave::Adapters) => {
            let all = collect_params::<AB::InnerBackend, _>(&valid, None);
            (all.into_iter().filter(|(k, _)| groups.trains(k)).collect(), BTreeMap::new())
        }
    }
}

fn train_state<B: AutodiffBackend>(opt: &GroupedAdamW<B>, step: u64, cursor: u64) -> TrainState {
    let (tensors, adam_steps) = opt.state_dict();
    TrainState {
        tensors,
        meta: json!({"step": step, "data_cursor": cursor, "adam_steps": adam_steps}),
    }
}

/// Trains `model` on `data` as `cfg.trainer` says, writing into `run`.
pub fn train<AB, M>(
    cfg: &TrainConfig,
    model: M,
    data: &mut dyn BatchSource,
    eval_batch: Option<&[Example]>,
    run: &RunDir,
    options: &TrainOptions,
) -> Result<TrainOutcome<M>>
where
    AB: AutodiffBackend,
    M: AutodiffModule<AB> + Framework<AB>,
    M::InnerModule: Framework<AB::InnerBackend>,
{
    train_with_closed_loop::<AB, M>(cfg, model, data, eval_batch, run, options, None)
}

/// [`train`], with `closed_loop` run at every evaluation step (`trainer.sim_eval`).
pub fn train_with_closed_loop<AB, M>(
    cfg: &TrainConfig,
    model: M,
    data: &mut dyn BatchSource,
    eval_batch: Option<&[Example]>,
    run: &RunDir,
    options: &TrainOptions,
    mut closed_loop: Option<ClosedLoopHook<'_, M::InnerModule>>,
) -> Result<TrainOutcome<M>>
where
    AB: AutodiffBackend,
    M: AutodiffModule<AB> + Framework<AB>,
    M::InnerModule: Framework<AB::InnerBackend>,
{
    let t = &cfg.trainer;
    let model = crate::init::load_pretrained::<AB, M>(cfg, model, options.progress)?;
    let mut model = crate::init::attach_adapters::<AB, M>(cfg, model, options.progress)?;
    let max_steps = options.max_steps.unwrap_or(t.max_train_steps);
    let accum = t.gradient_accumulation_steps;
    let mut start = 0;
    // The resumed step, its train state and the names its model file holds.
    let mut resumed: Option<(TrainState, u64, BTreeSet<String>)> = None;
    if t.is_resume
        && let Some(step) = run.latest_step()?
    {
        let file = run.model_path(step).display().to_string();
        let source = run.load_model(step)?;
        let saved: BTreeSet<String> = source.names().map(str::to_string).collect();
        let (m, report) = load_module(model, &source, &LoadOptions::default())?;
        let state = run.load_train_state(step)?;
        model = match cfg.lora.as_ref().map(|l| l.save) {
            None => {
                report.strict(&file)?;
                m
            }
            // A merged checkpoint: base weights hold W + BA; the adapters are in the train state.
            Some(LoraSave::Merged) => {
                let adapters = adapter_tensors(&state);
                let (m, r) = load_module(m, &TensorSource::from_map(adapters, "train state (LoRA adapters)"), &LoadOptions::default())?;
                let still_missing: Vec<&String> = report.missing.iter().filter(|p| !r.loaded.contains(p)).collect();
                if !still_missing.is_empty() || !report.unexpected.is_empty() || !r.unexpected.is_empty() {
                    return Err(Error::Checkpoint {
                        file,
                        message: format!(
                            "does not match the LoRA model: missing {still_missing:?}, unexpected {:?}",
                            [report.unexpected.clone(), r.unexpected].concat()
                        ),
                    });
                }
                starvla_core::nn::unmerge_lora::<AB, M>(m).0
            }
            // An adapters-only checkpoint: what trains is in the file, the base came from init.
            Some(LoraSave::Adapters) => {
                if !report.unexpected.is_empty() {
                    return Err(Error::Checkpoint { file, message: format!("unexpected tensors {:?}", report.unexpected) });
                }
                m
            }
        };
        start = step;
        resumed = Some((state, step, saved));
    }
    let groups = ParamGroups::with_lora::<AB, M>(&model, t, cfg.lora.as_ref())?;
    if cfg.lora.as_ref().is_some_and(|l| l.save == LoraSave::Adapters)
        && let Some((_, step, saved)) = &resumed
    {
        let absent: Vec<&String> = groups.assignment.iter().filter(|(p, g)| g.is_some() && !saved.contains(*p)).map(|(p, _)| p).collect();
        if !absent.is_empty() {
            return Err(Error::Checkpoint {
                file: run.model_path(*step).display().to_string(),
                message: format!("an adapters-only checkpoint lacks trained parameters {absent:?}"),
            });
        }
    }
    let mut model = groups.stop_frozen_gradients::<AB, M>(model);
    if options.progress {
        let parts: Vec<String> = groups
            .names
            .iter()
            .zip(&groups.lrs)
            .zip(&groups.counts)
            .map(|((n, lr), c)| format!("{n}: {c} at lr {lr:e}"))
            .collect();
        eprintln!(
            "parameters: {} trained ({}), {} frozen",
            groups.trainable(),
            parts.join(", "),
            groups.frozen_count
        );
    }
    let mut opt = GroupedAdamW::<AB>::new(groups, t)?;
    let schedule = t.schedule()?;
    if let Some((state, step, _)) = resumed {
        let adam_steps: BTreeMap<String, u64> = serde_json::from_value(state.meta["adam_steps"].clone())
            .map_err(|e| Error::Checkpoint { file: run.state_meta_path(step).display().to_string(), message: e.to_string() })?;
        let device = model.devices().into_iter().next().unwrap_or_default();
        let moments: BTreeMap<String, HostTensor> =
            state.tensors.iter().filter(|(k, _)| !k.starts_with(ADAPTER_PREFIX)).map(|(k, v)| (k.clone(), v.clone())).collect();
        opt.load_state_dict(&moments, &adam_steps, &device)?;
        let cursor = state.meta["data_cursor"].as_u64().ok_or_else(|| Error::Checkpoint {
            file: run.state_meta_path(step).display().to_string(),
            message: "no `data_cursor`".into(),
        })?;
        data.seek(cursor);
        if options.progress {
            eprintln!("resumed from {} at step {step}", run.model_path(step).display());
        }
    }
    let metrics_path = run.root().join("metrics.jsonl");
    let mut history = Vec::new();
    let progress = Progress::new(start, max_steps, options.progress);
    let mut last_log = (Instant::now(), start);
    let mut rate_ema: Option<f64> = None;
    for step in start..max_steps {
        let step_started = Instant::now();
        let mut accumulator = GradientsAccumulator::<M>::new();
        let mut sums: BTreeMap<String, f64> = BTreeMap::new();
        let mut objective = 0.0;
        let mut batch_size = 0;
        for _ in 0..accum {
            let batch = data.next_batch()?;
            batch_size = batch.len();
            let mut losses = model.forward(&batch)?;
            if cfg.datasets.vlm_data.is_some() {
                let conversations = data.next_vlm_batch()?.ok_or_else(|| {
                    Error::config("config", "datasets.vlm_data", "is set but the trainer was given no VLM data source")
                })?;
                losses.insert(Losses::<AB>::VLM, model.vlm_loss(&conversations)?);
            }
            let total = losses.weighted_total(|n| t.loss_scale.weight(n))?;
            let value = total.clone().into_scalar_f64();
            if !value.is_finite() {
                return Err(Error::Input(format!(
                    "the loss is {value} at step {}; stopping (the last checkpoint is kept)",
                    step + 1
                )));
            }
            objective += value / accum as f64;
            for (name, v) in losses.to_scalars() {
                *sums.entry(name).or_default() += v / accum as f64;
            }
            let grads = total.div_scalar(accum as f64).backward();
            accumulator.accumulate::<AB>(&model, GradientsParams::from_grads(grads, &model));
        }
        let factor = schedule.factor(step);
        let (m, stats) = opt
            .step(model, accumulator.grads(), factor)
            .map_err(|e| Error::Input(format!("step {}: {e}", step + 1)))?;
        model = m;
        let done = step + 1;
        let rate = (batch_size as u64 * accum) as f64 / step_started.elapsed().as_secs_f64().max(1e-9);
        let rate = *rate_ema.insert(rate_ema.map_or(rate, |r| 0.9 * r + 0.1 * rate));
        let lr_now = t.base_lr() * factor;
        let eval_now = done % t.eval_interval == 0 || done == max_steps;
        let log_now = done % t.logging_frequency == 0 || done == max_steps;
        let (eval_action_mse, closed_loop_now) = if eval_now && (eval_batch.is_some() || closed_loop.is_some()) {
            let valid = model.valid();
            let mse = eval_batch.map(|b| action_mse(&valid, b)).transpose()?;
            let sim = closed_loop.as_mut().map(|hook| hook(done, &valid)).transpose()?;
            (mse, sim)
        } else {
            (None, None)
        };
        if log_now || eval_action_mse.is_some() || closed_loop_now.is_some() {
            let elapsed = last_log.0.elapsed().as_secs_f64().max(1e-9);
            let samples = (done - last_log.1) as f64 * (batch_size as u64 * accum) as f64;
            let line = LogLine {
                step: done,
                loss: objective,
                losses: sums,
                lr: opt
                    .groups
                    .names
                    .iter()
                    .zip(&opt.groups.lrs)
                    .map(|(n, lr)| (n.clone(), lr * factor))
                    .collect(),
                grad_norm: stats.grad_norm,
                samples_per_s: samples / elapsed,
                eval_action_mse,
                closed_loop: closed_loop_now.clone(),
            };
            last_log = (Instant::now(), done);
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&metrics_path)
                .map_err(|e| Error::io(&metrics_path, e))?;
            writeln!(f, "{}", serde_json::to_string(&line).expect("json")).map_err(|e| Error::io(&metrics_path, e))?;
            history.push(line);
        }
        progress.update(
            done,
            objective,
            lr_now,
            rate,
            &format!(
                "{}{}",
                eval_action_mse.map_or(String::new(), |m| format!("  eval action MSE {m:.4}")),
                closed_loop_now
                    .as_ref()
                    .map_or(String::new(), |c| format!("  closed loop {}/{} on {}", c.successes, c.episodes, c.task))
            ),
            log_now || closed_loop_now.is_some(),
        );
        if done % t.save_interval == 0 || done == max_steps {
            let (weights, adapters) = checkpoint_tensors::<AB, M>(cfg, &model, &opt.groups);
            let mut state = train_state(&opt, done, data.cursor());
            state.tensors.extend(adapters);
            run.save_checkpoint(done, &weights, Some(&state))?;
            if metrics_path.exists() {
                crate::plot::write_curves(&metrics_path, &run.root().join(CURVES_FILE))?;
            }
        }
    }
    Ok(TrainOutcome {
        model,
        steps: max_steps,
        history,
    })
}
