//! Closed-loop evaluation while training (`trainer.sim_eval`): at every `eval_interval` and at
//! the last step, the model being trained drives a starvla-sim task on its training device for
//! seeded episodes. Each evaluation writes `<run>/sim_eval/steps_<N>/results.json` (the
//! simulator's protocol and every episode) and its success rate goes into `metrics.jsonl`.

use std::path::{Path, PathBuf};

use burn::tensor::backend::Backend;
use starvla_core::config::datasets::DEFAULT_OBS_IMAGE_SIZE;
use starvla_core::config::{SimEvalConfig, TrainConfig};
use starvla_core::statistics::DatasetStatistics;
use starvla_core::{Error, Framework, Result};
use starvla_models::policy::Policy;
use starvla_sim::eval::{EvalConfig, evaluate};
use starvla_sim::policy::{InProcess, check_absolute_actions};

use crate::metrics::ClosedLoop;

/// The folder of a run that holds the closed-loop results.
pub const SIM_EVAL_DIR: &str = "sim_eval";

/// What `trainer.sim_eval` asks for, checked against the task and the data before training.
pub struct SimEvaluator {
    cfg: SimEvalConfig,
    /// The run's config and statistics: the model being trained becomes a policy with them.
    run_cfg: TrainConfig,
    stats: DatasetStatistics,
    /// The embodiment the task's actions belong to.
    robot_tag: String,
    size: usize,
    root: PathBuf,
    /// Say on stderr when an evaluation starts (it renders for a while on a CPU).
    progress: bool,
}

/// The square camera size the simulator renders for `cfg`: `trainer.sim_eval.size`, else the
/// data's image size (`obs_image_size`, default 224) height.
pub fn camera_size(cfg: &TrainConfig) -> usize {
    cfg.trainer.sim_eval.as_ref().and_then(|s| s.size).unwrap_or_else(|| cfg.datasets.vla_data.as_ref().map_or(DEFAULT_OBS_IMAGE_SIZE, |v| v.image_size())[0])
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
        let what = run_root.display().to_string();
        check_absolute_actions(cfg.datasets.vla_data.as_ref().and_then(|v| v.action_mode.as_deref()), &what).map_err(sim_error)?;
        let robot_tag = match stats.single_tag() {
            Some(t) => t.to_string(),
            None if stats.tags.contains_key(info.robot_tag) => info.robot_tag.to_string(),
            None => {
                return Err(Error::config(
                    "config",
                    "trainer.sim_eval.task",
                    format!(
                        "the training data has several embodiments ({}) and none is {}'s `{}`",
                        stats.tags.keys().cloned().collect::<Vec<_>>().join(", "),
                        info.name,
                        info.robot_tag
                    ),
                ));
            }
        };
        let data_dim = stats.get(&robot_tag)?.action.dim();
        if data_dim != info.action_dim {
            return Err(Error::config(
                "config",
                "trainer.sim_eval.task",
                format!("{} takes {}-D actions; the training data's embodiment `{}` has {}", info.name, info.action_dim, robot_tag, data_dim),
            ));
        }
        Ok(Some(Self { cfg: sim, run_cfg: cfg.clone(), stats: stats.clone(), robot_tag, size: camera_size(cfg), root: run_root.to_path_buf(), progress }))
    }

    /// Rollout videos per evaluation: `trainer.sim_eval.videos` where this build encodes mp4s.
    fn videos(&self) -> usize {
        if self.cfg.videos > 0 && !cfg!(feature = "video") {
            static SAID: std::sync::Once = std::sync::Once::new();
            SAID.call_once(|| eprintln!("note: trainer.sim_eval.videos: this build has no `video` feature (FFmpeg); no rollout videos"));
            return 0;
        }
        self.cfg.videos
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
            videos: self.videos(),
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
            "robot_tag": self.robot_tag,
        });
        if self.progress {
            eprintln!("\nstep {step}: closed-loop evaluation, {} episodes of {} ...", self.cfg.episodes, self.cfg.task);
        }
        let policy = Policy::<B, &F>::new(model, &self.run_cfg, self.stats.clone())?;
        let mut controller = InProcess::new(policy, description, &self.root.display().to_string()).map_err(sim_error)?;
        let report = evaluate(&config, &mut controller).map_err(sim_error)?;
        Ok(ClosedLoop {
            task: self.cfg.task.clone(),
            episodes: report.episodes.len(),
            successes: report.successes,
            success_rate: report.success_rate,
            ci95: report.ci95,
            results: out.join("results.json"),
            videos: report.videos,
        })
    }
}
