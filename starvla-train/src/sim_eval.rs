//! Closed-loop evaluation while training (`trainer.sim_eval`): at every `eval_interval` and at
//! the last step, the model being trained drives a starvla-sim task on its training device for
//! seeded episodes. Each evaluation writes `<run>/sim_eval/steps_<N>/results.json` (the
//! simulator's protocol and every episode) and its success rate goes into `metrics.jsonl`.

use std::path::{Path, PathBuf};

use burn::tensor::backend::Backend;
use starvla_core::config::{SimEvalConfig, TrainConfig};
use starvla_core::statistics::DatasetStatistics;
use starvla_core::{Error, Framework, Result};
use starvla_sim::eval::{EvalConfig, evaluate};
use starvla_sim::policy::{FrameworkPolicy, PolicySpec};

use crate::trainer::ClosedLoop;

/// The folder of a run that holds the closed-loop results.
pub const SIM_EVAL_DIR: &str = "sim_eval";

/// What `trainer.sim_eval` asks for, checked against the task and the data before training.
pub struct SimEvaluator {
    cfg: SimEvalConfig,
    spec: PolicySpec,
    size: usize,
    root: PathBuf,
    /// Say on stderr when an evaluation starts (it renders for a while on a CPU).
    progress: bool,
}

/// The square camera size the simulator renders for `cfg`: `trainer.sim_eval.size`, else the
/// data's `obs_image_size` height, else 224.
pub fn camera_size(cfg: &TrainConfig) -> usize {
    cfg.trainer
        .sim_eval
        .as_ref()
        .and_then(|s| s.size)
        .or_else(|| cfg.datasets.vla_data.as_ref().and_then(|v| v.obs_image_size).map(|[h, _]| h))
        .unwrap_or(224)
}

fn sim_error(e: starvla_sim::SimError) -> Error {
    Error::Input(format!("trainer.sim_eval: {e}"))
}

impl SimEvaluator {
    /// `None` when the config has no `trainer.sim_eval`. Errors before any step if the task is
    /// unknown, its assets are missing, or its actions do not match the training data.
    pub fn from_config(cfg: &TrainConfig, stats: &DatasetStatistics, run_root: &Path, progress: bool) -> Result<Option<Self>> {
        let Some(sim) = cfg.trainer.sim_eval.clone() else {
            return Ok(None);
        };
        let env = starvla_sim::tasks::make(&sim.task).map_err(|e| Error::config("config", "trainer.sim_eval.task", e.to_string()))?;
        let info = env.info().clone();
        let spec = PolicySpec::new(cfg, stats, &run_root.display().to_string()).map_err(sim_error)?;
        if spec.action_dim() != info.action_dim {
            return Err(Error::config(
                "config",
                "trainer.sim_eval.task",
                format!(
                    "{} takes {}-D actions; the training data's embodiment `{}` has {}",
                    info.name,
                    info.action_dim,
                    spec.robot_tag(),
                    spec.action_dim()
                ),
            ));
        }
        Ok(Some(Self { cfg: sim, spec, size: camera_size(cfg), root: run_root.to_path_buf(), progress }))
    }

    /// The task evaluated.
    pub fn task(&self) -> &str {
        &self.cfg.task
    }

    /// Runs the episodes with `model` (after `step` optimizer steps).
    pub fn evaluate<B: Backend, F: Framework<B>>(&self, step: u64, model: &F) -> Result<ClosedLoop> {
        let out = self.root.join(SIM_EVAL_DIR).join(format!("steps_{step}"));
        let config = EvalConfig {
            task: self.cfg.task.clone(),
            episodes: self.cfg.episodes,
            first_seed: self.cfg.seed,
            size: self.size,
            videos: 0,
            ensemble: self.cfg.ensemble,
            execute: self.cfg.execute,
            out: out.clone(),
            checkpoint: Some(self.root.clone()),
            max_steps: self.cfg.max_steps,
        };
        let description = serde_json::json!({
            "kind": "in-training",
            "run": self.root.display().to_string(),
            "step": step,
            "framework": model.name(),
            "action_horizon": model.action_horizon(),
            "robot_tag": self.spec.robot_tag(),
        });
        if self.progress {
            eprintln!("\nstep {step}: closed-loop evaluation, {} episodes of {} ...", self.cfg.episodes, self.cfg.task);
        }
        let mut policy = FrameworkPolicy::<B, F>::new(model, &self.spec, description);
        let report = evaluate(&config, &mut policy).map_err(sim_error)?;
        Ok(ClosedLoop {
            task: self.cfg.task.clone(),
            episodes: report.episodes.len(),
            successes: report.successes,
            success_rate: report.success_rate,
            ci95: report.ci95,
            results: out.join("results.json"),
        })
    }
}
