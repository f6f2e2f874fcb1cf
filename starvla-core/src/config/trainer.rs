//! `trainer:` — steps, intervals, learning-rate groups, schedule, freezing, clipping, accumulation.

use indexmap::IndexMap;
use serde::{Deserialize, Serialize};

use super::lenient::{f64_lenient, lr_map_lenient, module_list, opt_f64_lenient, ser_module_list};
use crate::error::{Error, Result};

/// `trainer:`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainerConfig {
    #[serde(default = "d_max_steps")]
    pub max_train_steps: u64,
    #[serde(default)]
    pub num_warmup_steps: u64,
    #[serde(default = "d_save")]
    pub save_interval: u64,
    #[serde(default = "d_eval")]
    pub eval_interval: u64,
    #[serde(default = "d_log")]
    pub logging_frequency: u64,
    /// `base` plus one entry per module path (a parameter group each), in file order.
    #[serde(default = "d_lr", deserialize_with = "lr_map_lenient")]
    pub learning_rate: IndexMap<String, f64>,
    #[serde(default)]
    pub lr_scheduler_type: SchedulerType,
    #[serde(default)]
    pub scheduler_specific_kwargs: SchedulerKwargs,
    /// Module paths whose parameters do not train (StarVLA: comma-separated string).
    #[serde(default, deserialize_with = "module_list", serialize_with = "ser_module_list")]
    pub freeze_modules: Vec<String>,
    #[serde(default)]
    pub loss_scale: LossScale,
    /// Clip gradients to this global L2 norm; null disables clipping.
    #[serde(default, deserialize_with = "opt_f64_lenient")]
    pub gradient_clipping: Option<f64>,
    /// StarVLA's unused alias of `gradient_clipping`; honoured here, and must agree with it.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "opt_f64_lenient")]
    pub max_grad_norm: Option<f64>,
    #[serde(default = "d_one")]
    pub gradient_accumulation_steps: u64,
    #[serde(default)]
    pub optimizer: OptimizerConfig,
    /// Initialise from this starvla checkpoint (a `.safetensors` file or a run directory).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pretrained_checkpoint: Option<String>,
    /// With `pretrained_checkpoint`: only these module paths are loaded (all when empty).
    #[serde(default, deserialize_with = "module_list", serialize_with = "ser_module_list")]
    pub reload_modules: Vec<String>,
    /// Resume model, optimizer, scheduler and data cursor from the run's latest checkpoint.
    #[serde(default)]
    pub is_resume: bool,
    /// QwenPI_v3 reads its repeat count here (StarVLA).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub repeated_diffusion_steps: Option<usize>,
    /// Checkpoints are always safetensors here; `pt` is accepted and written as safetensors.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub save_format: Option<String>,
    /// Closed-loop success in a starvla-sim task at every `eval_interval` (a starvla extension).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sim_eval: Option<SimEvalConfig>,
}

/// `trainer.sim_eval`: evaluate the policy closed loop in a starvla-sim task (`starvla-sim tasks`
/// lists them) at every `eval_interval` and at the last step: `episodes` seeded episodes from
/// `seed` upwards, the task's camera rendered at `size` (default: `datasets.vla_data.obs_image_size`),
/// a new chunk every `execute` actions (default: the whole chunk) or ACT's temporal `ensemble`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimEvalConfig {
    pub task: String,
    #[serde(default = "d_sim_episodes")]
    pub episodes: usize,
    #[serde(default = "d_sim_seed")]
    pub seed: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub execute: Option<usize>,
    #[serde(default)]
    pub ensemble: bool,
    /// End episodes after this many steps if the task's horizon is longer (recorded in each
    /// results.json): failed episodes cost the whole horizon of rendering.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_steps: Option<usize>,
    /// Write the first this many episodes of each evaluation as mp4 rollout videos (needs the
    /// `video` feature; a build without it says so and writes none).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub videos: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

fn d_sim_episodes() -> usize {
    10
}
/// Evaluation seeds start far from the seeds demonstrations are usually recorded with (0 up).
fn d_sim_seed() -> u64 {
    1000
}

fn d_max_steps() -> u64 {
    100_000
}
fn d_save() -> u64 {
    5_000
}
fn d_eval() -> u64 {
    100
}
fn d_log() -> u64 {
    10
}
fn d_one() -> u64 {
    1
}
fn d_lr() -> IndexMap<String, f64> {
    IndexMap::from([("base".to_string(), 1e-4)])
}

impl Default for TrainerConfig {
    fn default() -> Self {
        serde_json::from_value(serde_json::json!({})).expect("trainer defaults")
    }
}

impl TrainerConfig {
    /// The base learning rate (StarVLA's default 1e-4 when `base` is absent).
    pub fn base_lr(&self) -> f64 {
        self.learning_rate.get("base").copied().unwrap_or(1e-4)
    }

    /// Named parameter groups (module path, learning rate) in file order, `base` excluded.
    pub fn lr_groups(&self) -> impl Iterator<Item = (&str, f64)> {
        self.learning_rate.iter().filter(|(k, _)| k.as_str() != "base").map(|(k, v)| (k.as_str(), *v))
    }

    /// The global-norm clip, reconciling `gradient_clipping` and `max_grad_norm`.
    pub fn clip_norm(&self) -> Result<Option<f64>> {
        match (self.gradient_clipping, self.max_grad_norm) {
            (Some(a), Some(b)) if (a - b).abs() > 1e-12 => {
                Err(Error::config("trainer", "trainer.max_grad_norm", format!("{b} disagrees with trainer.gradient_clipping = {a}; set one of them")))
            }
            (a, b) => Ok(a.or(b).filter(|v| *v > 0.0)),
        }
    }

    /// The learning-rate schedule of this config.
    pub fn schedule(&self) -> Result<Schedule> {
        Schedule::new(self.lr_scheduler_type, self.num_warmup_steps, self.max_train_steps, self.base_lr(), &self.scheduler_specific_kwargs)
    }

    /// Checks values that types alone cannot.
    pub fn validate(&self) -> Result<()> {
        let bad = |key: &str, msg: &str| Err(Error::config("trainer", format!("trainer.{key}"), msg));
        if self.gradient_accumulation_steps == 0 {
            return bad("gradient_accumulation_steps", "must be at least 1");
        }
        for (k, v) in &self.learning_rate {
            if !v.is_finite() || *v < 0.0 {
                return bad(&format!("learning_rate.{k}"), "must be a finite non-negative number");
            }
        }
        if self.logging_frequency == 0 || self.save_interval == 0 || self.eval_interval == 0 {
            return bad("logging_frequency", "intervals must be at least 1");
        }
        if let Some(f) = &self.save_format
            && f != "safetensors"
            && f != "pt"
        {
            return bad("save_format", "expected `safetensors` (or `pt`, written as safetensors)");
        }
        if let Some(sim) = &self.sim_eval {
            if sim.task.trim().is_empty() {
                return bad("sim_eval.task", "names no task (`starvla-sim tasks` lists them)");
            }
            if sim.episodes == 0 {
                return bad("sim_eval.episodes", "must be at least 1");
            }
            for (key, v) in [("size", sim.size), ("execute", sim.execute), ("max_steps", sim.max_steps)] {
                if v == Some(0) {
                    return bad(&format!("sim_eval.{key}"), "must be at least 1");
                }
            }
            if sim.ensemble && sim.execute.is_some() {
                return bad("sim_eval.execute", "temporal ensembling queries every step; set `execute` or `ensemble`, not both");
            }
        }
        self.clip_norm()?;
        self.schedule()?;
        self.optimizer.validate()
    }
}

/// `trainer.lr_scheduler_type` (transformers' `get_scheduler` names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SchedulerType {
    CosineWithMinLr,
    Cosine,
    Linear,
    #[default]
    Constant,
    ConstantWithWarmup,
}

/// `trainer.scheduler_specific_kwargs`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SchedulerKwargs {
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "opt_f64_lenient")]
    pub min_lr: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "opt_f64_lenient")]
    pub min_lr_rate: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "opt_f64_lenient")]
    pub num_cycles: Option<f64>,
}

/// A learning-rate multiplier `f(step)`; a group's rate is `lr_group * f(step)`, exactly as
/// transformers' LambdaLR schedules (so `min_lr` is a floor relative to `base`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    kind: SchedulerType,
    warmup: u64,
    total: u64,
    min_lr_rate: f64,
    num_cycles: f64,
}

impl Schedule {
    pub fn new(kind: SchedulerType, warmup: u64, total: u64, base_lr: f64, kw: &SchedulerKwargs) -> Result<Self> {
        let min_lr_rate = match (kind, kw.min_lr, kw.min_lr_rate) {
            (SchedulerType::CosineWithMinLr, Some(_), Some(_)) => {
                return Err(Error::config("trainer", "trainer.scheduler_specific_kwargs", "set exactly one of min_lr and min_lr_rate"));
            }
            (SchedulerType::CosineWithMinLr, Some(m), None) if base_lr > 0.0 => m / base_lr,
            (SchedulerType::CosineWithMinLr, Some(_), None) => 0.0,
            (SchedulerType::CosineWithMinLr, None, Some(r)) => r,
            (SchedulerType::CosineWithMinLr, None, None) => {
                return Err(Error::config("trainer", "trainer.scheduler_specific_kwargs.min_lr", "cosine_with_min_lr needs min_lr or min_lr_rate"));
            }
            _ => 0.0,
        };
        Ok(Self { kind, warmup, total, min_lr_rate, num_cycles: kw.num_cycles.unwrap_or(0.5) })
    }

    /// The multiplier at optimizer step `step` (0-based, before the step's update).
    pub fn factor(&self, step: u64) -> f64 {
        let warm = |s: u64| s as f64 / (self.warmup.max(1)) as f64;
        let progress = |s: u64| (s.saturating_sub(self.warmup)) as f64 / (self.total.saturating_sub(self.warmup).max(1)) as f64;
        match self.kind {
            SchedulerType::Constant => 1.0,
            SchedulerType::ConstantWithWarmup => {
                if step < self.warmup {
                    warm(step)
                } else {
                    1.0
                }
            }
            SchedulerType::Linear => {
                if step < self.warmup {
                    warm(step)
                } else {
                    ((self.total.saturating_sub(step)) as f64 / (self.total.saturating_sub(self.warmup).max(1)) as f64).max(0.0)
                }
            }
            SchedulerType::Cosine | SchedulerType::CosineWithMinLr => {
                if step < self.warmup {
                    return warm(step);
                }
                let p = progress(step);
                let c = 0.5 * (1.0 + (std::f64::consts::PI * self.num_cycles * 2.0 * p).cos());
                if self.kind == SchedulerType::Cosine { c.max(0.0) } else { (c * (1.0 - self.min_lr_rate) + self.min_lr_rate).max(0.0) }
            }
        }
    }
}

/// `trainer.loss_scale`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossScale {
    #[serde(default = "d_one_f", deserialize_with = "f64_lenient")]
    pub vla: f64,
    #[serde(default = "d_vlm", deserialize_with = "f64_lenient")]
    pub vlm: f64,
}

fn d_one_f() -> f64 {
    1.0
}
fn d_vlm() -> f64 {
    0.1
}

impl Default for LossScale {
    fn default() -> Self {
        Self { vla: 1.0, vlm: 0.1 }
    }
}

impl LossScale {
    /// The weight of a named loss: `vlm_loss` takes `vlm`, every other loss `vla`.
    pub fn weight(&self, loss_name: &str) -> f64 {
        if loss_name == "vlm_loss" { self.vlm } else { self.vla }
    }
}

/// `trainer.optimizer`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimizerConfig {
    #[serde(default = "d_adamw")]
    pub name: String,
    #[serde(default = "d_betas")]
    pub betas: [f64; 2],
    #[serde(default = "d_eps", deserialize_with = "f64_lenient")]
    pub eps: f64,
    #[serde(default, deserialize_with = "f64_lenient")]
    pub weight_decay: f64,
}

fn d_adamw() -> String {
    "AdamW".into()
}
fn d_betas() -> [f64; 2] {
    [0.9, 0.999]
}
fn d_eps() -> f64 {
    1e-8
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        Self { name: d_adamw(), betas: d_betas(), eps: d_eps(), weight_decay: 0.0 }
    }
}

impl OptimizerConfig {
    pub fn validate(&self) -> Result<()> {
        if !self.name.eq_ignore_ascii_case("adamw") {
            return Err(Error::config("trainer", "trainer.optimizer.name", format!("unsupported optimizer `{}`; only AdamW", self.name)));
        }
        if self.betas.iter().any(|b| !(0.0..1.0).contains(b)) {
            return Err(Error::config("trainer", "trainer.optimizer.betas", "each beta must be in [0, 1)"));
        }
        Ok(())
    }
}
