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
use starvla_core::framework::IntoScalarF64;
use starvla_core::nn::{is_lora_param, merge_lora};
use starvla_core::recompute::RecomputedTraining;
use starvla_core::tensor_io::{HostTensor, LoadOptions, TensorSource, collect_params, load_module};
use starvla_core::{Error, Example, Framework, Losses, Result};

use crate::data::BatchSource;
use crate::optim::{GroupedAdamW, ParamGroups, StepStats};
use crate::progress::Progress;

pub use crate::metrics::{ClosedLoop, LogLine};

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
    state.tensors.iter().filter_map(|(k, v)| k.strip_prefix(ADAPTER_PREFIX).map(|p| (p.to_string(), v.clone()))).collect()
}

/// The model file's tensors, and the extra tensors the train state must carry: without LoRA
/// every parameter; with `lora.save: merged` the merged model (adapters go to the train state
/// so a resume can unmerge); with `lora.save: adapters` only the parameters that train.
fn checkpoint_tensors<AB, M>(cfg: &TrainConfig, model: &M, groups: &crate::optim::ParamGroups) -> (BTreeMap<String, HostTensor>, BTreeMap<String, HostTensor>)
where
    AB: AutodiffBackend,
    M: AutodiffModule<AB>,
{
    let valid = model.valid();
    match cfg.lora.as_ref().map(|l| l.save) {
        None => (collect_params::<AB::InnerBackend, _>(&valid, None), BTreeMap::new()),
        Some(LoraSave::Merged) => {
            let all = collect_params::<AB::InnerBackend, _>(&valid, None);
            let adapters = all.iter().filter(|(k, _)| is_lora_param(k)).map(|(k, v)| (format!("{ADAPTER_PREFIX}{k}"), v.clone())).collect();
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
    TrainState { tensors, meta: json!({"step": step, "data_cursor": cursor, "adam_steps": adam_steps}) }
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
    M: AutodiffModule<AB> + Framework<AB> + RecomputedTraining<AB>,
    M::InnerModule: Framework<AB::InnerBackend>,
{
    train_with_closed_loop::<AB, M>(cfg, model, data, eval_batch, run, options, None)
}

/// What one optimizer step leaves on the device; [`StepOutput::read`] brings it to the host
/// (a synchronisation: the trainer does it at logging and evaluation steps only).
pub struct StepOutput<B: Backend> {
    /// The objective (`sum scale * loss`) averaged over the micro-batches, `[1]`.
    pub objective: Tensor<B, 1>,
    /// Each named loss, averaged likewise.
    pub losses: BTreeMap<String, Tensor<B, 1>>,
    pub stats: StepStats<B>,
    /// Examples in the step (micro-batch size x accumulation).
    pub samples: usize,
}

/// [`StepOutput`] on the host.
#[derive(Debug, Clone, PartialEq)]
pub struct StepValues {
    pub objective: f64,
    pub losses: BTreeMap<String, f64>,
    pub grad_norm: f64,
}

impl<B: Backend> StepOutput<B> {
    /// One read for every value of the step.
    pub fn read(&self) -> StepValues {
        let mut parts = vec![self.objective.clone(), self.stats.grad_norm.clone()];
        parts.extend(self.losses.values().cloned());
        let v = Tensor::cat(parts.into_iter().map(|t| t.cast(burn::tensor::DType::F32)).collect(), 0)
            .into_data()
            .convert::<f64>()
            .to_vec::<f64>()
            .unwrap_or_default();
        let at = |i: usize| v.get(i).copied().unwrap_or(f64::NAN);
        StepValues { objective: at(0), grad_norm: at(1), losses: self.losses.keys().enumerate().map(|(i, k)| (k.clone(), at(2 + i))).collect() }
    }
}

/// One optimizer step: `trainer.gradient_accumulation_steps` micro-batches from `data` (each
/// with a VLM micro-batch when `datasets.vlm_data` is set), their gradients accumulated, then
/// AdamW with the schedule's factor. Nothing is read back to the host.
pub fn train_step<AB, M>(
    cfg: &TrainConfig,
    model: M,
    opt: &mut GroupedAdamW<AB>,
    data: &mut dyn BatchSource,
    lr_factor: f64,
) -> Result<(M, StepOutput<AB::InnerBackend>)>
where
    AB: AutodiffBackend,
    M: AutodiffModule<AB> + Framework<AB> + RecomputedTraining<AB>,
{
    let t = &cfg.trainer;
    let accum = t.gradient_accumulation_steps;
    let mut accumulator = GradientsAccumulator::<M>::new();
    let mut sums: BTreeMap<String, Tensor<AB::InnerBackend, 1>> = BTreeMap::new();
    let mut objective: Option<Tensor<AB::InnerBackend, 1>> = None;
    let mut samples = 0;
    let add = |acc: Option<Tensor<AB::InnerBackend, 1>>, v: Tensor<AB::InnerBackend, 1>| match acc {
        Some(a) => a + v,
        None => v,
    };
    let weight = |n: &str| t.loss_scale.weight(n);
    let share = |v: &Tensor<AB, 1>| v.clone().inner().cast(burn::tensor::DType::F32).div_scalar(accum as f64);
    for _ in 0..accum {
        let batch = data.next_batch()?;
        samples += batch.len();
        let mut vlm_batch =
            || data.next_vlm_batch()?.ok_or_else(|| Error::config("config", "datasets.vlm_data", "is set but the trainer was given no VLM data source"));
        let objective_of = |l: &Losses<AB>| Ok(l.weighted_total(weight)?.div_scalar(accum as f64));
        let losses = match model.recomputed_step(&batch, &objective_of) {
            // Activations recomputed per layer: the action losses' gradients are in; the VLM
            // loss, when co-training, gets its own backward pass.
            Some(step) => {
                let (mut losses, grads) = step?;
                accumulator.accumulate::<AB>(&model, grads);
                if cfg.datasets.vlm_data.is_some() {
                    let vlm_loss = model.vlm_loss(&vlm_batch()?)?;
                    let mut vlm = Losses::<AB>::default();
                    vlm.insert(Losses::<AB>::VLM, vlm_loss.clone());
                    let grads = objective_of(&vlm)?.backward();
                    accumulator.accumulate::<AB>(&model, GradientsParams::from_grads(grads, &model));
                    losses.insert(Losses::<AB>::VLM, vlm_loss);
                }
                losses
            }
            None => {
                let mut losses = model.forward(&batch)?;
                if cfg.datasets.vlm_data.is_some() {
                    losses.insert(Losses::<AB>::VLM, model.vlm_loss(&vlm_batch()?)?);
                }
                let grads = objective_of(&losses)?.backward();
                accumulator.accumulate::<AB>(&model, GradientsParams::from_grads(grads, &model));
                losses
            }
        };
        // Read from the inner backend: the graphs are spent.
        let mut inner = Losses::<AB::InnerBackend>::default();
        for (name, v) in losses.iter() {
            inner.insert(name, v.clone().inner());
            let prev = sums.remove(name);
            sums.insert(name.to_string(), add(prev, share(v)));
        }
        let total = inner.weighted_total(weight)?.cast(burn::tensor::DType::F32).div_scalar(accum as f64);
        objective = Some(add(objective.take(), total));
    }
    let (model, stats) = opt.step(model, accumulator.grads(), lr_factor)?;
    let objective = objective.ok_or_else(|| Error::config("trainer", "trainer.gradient_accumulation_steps", "must be at least 1"))?;
    Ok((model, StepOutput { objective, losses: sums, stats, samples }))
}

/// Restores the run's latest checkpoint into `model` for `trainer.is_resume`: the weights (with
/// LoRA's merged or adapters-only layouts), and returns its train state, step and the names its
/// model file holds.
#[allow(clippy::type_complexity)]
fn resume_model<AB, M>(cfg: &TrainConfig, model: M, run: &RunDir) -> Result<(M, Option<(TrainState, u64, BTreeSet<String>)>)>
where
    AB: AutodiffBackend,
    M: AutodiffModule<AB>,
{
    let Some(step) = (if cfg.trainer.is_resume { run.latest_step()? } else { None }) else {
        return Ok((model, None));
    };
    let file = run.model_path(step).display().to_string();
    let source = run.load_model(step)?;
    let saved: BTreeSet<String> = source.names().map(str::to_string).collect();
    let (m, report) = load_module(model, &source, &LoadOptions::default())?;
    let state = run.load_train_state(step)?;
    let model = match cfg.lora.as_ref().map(|l| l.save) {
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
    Ok((model, Some((state, step, saved))))
}

/// The optimizer's moments and the data cursor of a resumed train state.
fn resume_optimizer<AB: AutodiffBackend>(
    opt: &mut GroupedAdamW<AB>,
    state: &TrainState,
    step: u64,
    run: &RunDir,
    data: &mut dyn BatchSource,
    device: &burn::tensor::Device<AB::InnerBackend>,
) -> Result<()> {
    let meta_file = || run.state_meta_path(step).display().to_string();
    let adam_steps: BTreeMap<String, u64> =
        serde_json::from_value(state.meta["adam_steps"].clone()).map_err(|e| Error::Checkpoint { file: meta_file(), message: e.to_string() })?;
    let moments: BTreeMap<String, HostTensor> =
        state.tensors.iter().filter(|(k, _)| !k.starts_with(ADAPTER_PREFIX)).map(|(k, v)| (k.clone(), v.clone())).collect();
    opt.load_state_dict(&moments, &adam_steps, device)?;
    let cursor = state.meta["data_cursor"].as_u64().ok_or_else(|| Error::Checkpoint { file: meta_file(), message: "no `data_cursor`".into() })?;
    data.seek(cursor);
    Ok(())
}

/// The parameter groups, with an adapters-only resume checked to hold every trained parameter.
fn param_groups<AB, M>(cfg: &TrainConfig, model: &M, run: &RunDir, resumed: Option<(u64, &BTreeSet<String>)>) -> Result<ParamGroups>
where
    AB: AutodiffBackend,
    M: AutodiffModule<AB>,
{
    let groups = ParamGroups::with_lora::<AB, M>(model, &cfg.trainer, cfg.lora.as_ref())?;
    if cfg.lora.as_ref().is_some_and(|l| l.save == LoraSave::Adapters)
        && let Some((step, saved)) = resumed
    {
        let absent: Vec<&String> = groups.assignment.iter().filter(|(p, g)| g.is_some() && !saved.contains(*p)).map(|(p, _)| p).collect();
        if !absent.is_empty() {
            return Err(Error::Checkpoint {
                file: run.model_path(step).display().to_string(),
                message: format!("an adapters-only checkpoint lacks trained parameters {absent:?}"),
            });
        }
    }
    Ok(groups)
}

fn print_groups(groups: &ParamGroups) {
    let parts: Vec<String> = groups.names.iter().zip(&groups.lrs).zip(&groups.counts).map(|((n, lr), c)| format!("{n}: {c} at lr {lr:e}")).collect();
    eprintln!("parameters: {} trained ({}), {} frozen", groups.trainable(), parts.join(", "), groups.frozen_count);
}

/// `metrics.jsonl`, the history and the progress line: device values are read only for the
/// steps that log or evaluate.
struct Logger {
    metrics_path: std::path::PathBuf,
    history: Vec<LogLine>,
    progress: Progress,
    last_log: (Instant, u64),
    rate_ema: Option<f64>,
    /// The objective of the last step that was read (what the progress line shows between reads).
    shown_loss: f64,
}

impl Logger {
    fn append(&mut self, line: LogLine) -> Result<()> {
        let path = &self.metrics_path;
        let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(|e| Error::io(path, e))?;
        writeln!(f, "{}", serde_json::to_string(&line).expect("json")).map_err(|e| Error::io(path, e))?;
        self.history.push(line);
        Ok(())
    }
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
    M: AutodiffModule<AB> + Framework<AB> + RecomputedTraining<AB>,
    M::InnerModule: Framework<AB::InnerBackend>,
{
    let t = &cfg.trainer;
    let model = crate::init::load_pretrained::<AB, M>(cfg, model, options.progress)?;
    let model = crate::init::attach_adapters::<AB, M>(cfg, model, options.progress)?;
    let max_steps = options.max_steps.unwrap_or(t.max_train_steps);
    let (model, resumed) = resume_model::<AB, M>(cfg, model, run)?;
    let groups = param_groups::<AB, M>(cfg, &model, run, resumed.as_ref().map(|(_, s, n)| (*s, n)))?;
    let mut model = groups.stop_frozen_gradients::<AB, M>(model);
    if options.progress {
        print_groups(&groups);
    }
    let mut opt = GroupedAdamW::<AB>::new(groups, t)?;
    let schedule = t.schedule()?;
    let mut start = 0;
    if let Some((state, step, _)) = &resumed {
        let device = model.devices().into_iter().next().unwrap_or_default();
        resume_optimizer(&mut opt, state, *step, run, data, &device)?;
        start = *step;
        if options.progress {
            eprintln!("resumed from {} at step {step}", run.model_path(*step).display());
        }
    }
    let mut log = Logger {
        metrics_path: run.root().join("metrics.jsonl"),
        history: Vec::new(),
        progress: Progress::new(start, max_steps, options.progress),
        last_log: (Instant::now(), start),
        rate_ema: None,
        shown_loss: f64::NAN,
    };
    for step in start..max_steps {
        let step_started = Instant::now();
        let factor = schedule.factor(step);
        let (m, out) = train_step::<AB, M>(cfg, model, &mut opt, data, factor).map_err(|e| match e {
            Error::Input(msg) => Error::Input(format!("step {}: {msg}", step + 1)),
            other => other,
        })?;
        model = m;
        let done = step + 1;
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
        let read = log_now || eval_action_mse.is_some() || closed_loop_now.is_some();
        // The step's wall time counts only once its work is done: a read waits for the device.
        let values = read.then(|| out.read());
        let rate = out.samples as f64 / step_started.elapsed().as_secs_f64().max(1e-9);
        let rate = *log.rate_ema.insert(log.rate_ema.map_or(rate, |r| 0.9 * r + 0.1 * rate));
        if let Some(v) = &values {
            if !v.objective.is_finite() {
                return Err(Error::Input(format!("the loss is {} at step {done}; stopping (the last checkpoint is kept)", v.objective)));
            }
            if !v.grad_norm.is_finite() {
                return Err(Error::Input(format!(
                    "step {done}: gradient norm is {}; that step was skipped, stopping (the last checkpoint is kept)",
                    v.grad_norm
                )));
            }
            let elapsed = log.last_log.0.elapsed().as_secs_f64().max(1e-9);
            let samples = (done - log.last_log.1) as f64 * out.samples as f64;
            let line = LogLine {
                step: done,
                loss: v.objective,
                losses: v.losses.clone(),
                lr: opt.groups.names.iter().zip(&opt.groups.lrs).map(|(n, lr)| (n.clone(), lr * factor)).collect(),
                grad_norm: v.grad_norm,
                samples_per_s: samples / elapsed,
                eval_action_mse,
                closed_loop: closed_loop_now.clone(),
            };
            log.last_log = (Instant::now(), done);
            log.append(line)?;
        }
        let extra = format!(
            "{}{}",
            eval_action_mse.map_or(String::new(), |m| format!("  eval action MSE {m:.4}")),
            closed_loop_now.as_ref().map_or(String::new(), |c| format!("  closed loop {}/{} on {}", c.successes, c.episodes, c.task))
        );
        if let Some(v) = &values {
            log.shown_loss = v.objective;
        }
        log.progress.update(done, log.shown_loss, t.base_lr() * factor, rate, &extra, log_now || closed_loop_now.is_some());
        if done % t.save_interval == 0 || done == max_steps {
            save(cfg, &model, &opt, run, done, data.cursor(), &log.metrics_path)?;
        }
    }
    Ok(TrainOutcome { model, steps: max_steps, history: log.history })
}

/// A checkpoint (weights, optimizer state, data cursor) and the redrawn curves.
fn save<AB, M>(cfg: &TrainConfig, model: &M, opt: &GroupedAdamW<AB>, run: &RunDir, step: u64, cursor: u64, metrics: &std::path::Path) -> Result<()>
where
    AB: AutodiffBackend,
    M: AutodiffModule<AB>,
{
    let (weights, adapters) = checkpoint_tensors::<AB, M>(cfg, model, &opt.groups);
    let mut state = train_state(opt, step, cursor);
    state.tensors.extend(adapters);
    run.save_checkpoint(step, &weights, Some(&state))?;
    if metrics.exists() {
        crate::plot::write_curves(metrics, &run.root().join(CURVES_FILE))?;
    }
    Ok(())
}
