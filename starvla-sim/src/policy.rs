//! Policies the evaluation runner can drive: anything that turns an observation into an action
//! chunk in the environment's units. [`CheckpointPolicy`] runs any starvla `Framework` in
//! process from a run directory (StarVLA layout), un-normalising with the run's statistics;
//! [`FrameworkPolicy`] drives a framework held by the caller (the trainer's closed-loop
//! evaluation, on the training device) with the same [`PolicySpec`].

use std::marker::PhantomData;
use std::path::{Path, PathBuf};

use burn::backend::NdArray;
use burn::tensor::Tensor;
use burn::tensor::backend::Backend;
use starvla_core::checkpoint::RunDir;
use starvla_core::config::TrainConfig;
use starvla_core::normalize::Normalizer;
use starvla_core::statistics::DatasetStatistics;
use starvla_core::resize::{Filter, resize};
use starvla_core::tensor_io::{LoadOptions, load_module};
use starvla_core::{Example, Framework, Matrix, RgbImage};
use starvla_models::frameworks::{AnyFramework, build};

use crate::error::{Result, SimError};

/// What a policy sees at one step.
pub struct Observation<'a> {
    /// The policy camera, as the task renders it.
    pub image: &'a RgbImage,
    /// Proprioceptive state.
    pub state: &'a [f32],
    pub instruction: &'a str,
    pub robot_tag: &'a str,
}

/// A policy: observation -> chunk of actions (rows), in the environment's units.
pub trait Policy {
    /// A short description for the results' protocol (checkpoint, step, framework).
    fn describe(&self) -> serde_json::Value;
    /// Called at each episode start.
    fn reset(&mut self) {}
    /// Predicts an action chunk `[T][D]`.
    fn predict(&mut self, obs: &Observation) -> Result<Vec<Vec<f32>>>;
}

/// The image a model is given: the task's render resized (bicubic) to the training resolution
/// `[H, W]` when it differs. Shared by the in-process and the remote policy so both send the same
/// pixels.
pub fn policy_image(image: &RgbImage, size: Option<[usize; 2]>) -> RgbImage {
    match size {
        Some([h, w]) if image.height() != h || image.width() != w => resize(image, w, h, Filter::Bicubic),
        _ => image.clone(),
    }
}

/// The CPU backend of the in-process policy.
pub type Cpu = NdArray<f32>;

/// What turns a framework's normalised output into the environment's actions, and an observation
/// into the example it was trained on: the embodiment, its statistics, the image size and
/// whether state goes in. Built from a run's config and statistics.
pub struct PolicySpec {
    normalizer: Normalizer,
    include_state: bool,
    tag: String,
    image_size: Option<[usize; 2]>,
    /// Action dimensions of the embodiment's statistics (a padded model predicts more).
    action_dim: usize,
}

fn perr(e: impl std::fmt::Display) -> SimError {
    SimError::Policy(e.to_string())
}

impl PolicySpec {
    /// From the run's config (`datasets.vla_data`) and statistics (one embodiment); `what` names
    /// the run in errors.
    pub fn new(config: &TrainConfig, stats: &DatasetStatistics, what: &str) -> Result<Self> {
        let vla = config.datasets.vla_data.clone().ok_or_else(|| {
            SimError::Policy(format!(
                "{what}: the config has no datasets.vla_data (a run of the built-in reach task?); the policy needs the LeRobot data config its statistics belong to"
            ))
        })?;
        if let Some(mode) = vla.action_mode.as_deref().filter(|m| *m != "abs") {
            return Err(SimError::Unsupported(format!(
                "{what}: datasets.vla_data.action_mode `{mode}`: evaluation executes the predicted actions as they are (abs); relative modes are not converted back yet"
            )));
        }
        let tag = stats
            .single_tag()
            .map(str::to_string)
            .ok_or_else(|| SimError::Policy(format!("{what}: dataset_statistics.json has several embodiments; one expected")))?;
        let tag_stats = stats.get(&tag).map_err(perr)?;
        Ok(Self {
            normalizer: starvla_data::stats::normalizer_for(tag_stats, &vla).map_err(perr)?,
            include_state: vla.include_state,
            action_dim: tag_stats.action.dim(),
            image_size: Some(vla.obs_image_size.unwrap_or([224, 224])),
            tag,
        })
    }

    /// The embodiment tag the policy acts as.
    pub fn robot_tag(&self) -> &str {
        &self.tag
    }

    /// Action dimensions of the embodiment (what the policy returns per step).
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// One chunk from `framework` for `obs`, un-normalised into the environment's units.
    pub fn predict<B: Backend, F: Framework<B>>(&self, framework: &F, obs: &Observation) -> Result<Vec<Vec<f32>>> {
        let image = policy_image(obs.image, self.image_size);
        let mut ex = Example::new(vec![image], obs.instruction).with_robot_tag(self.tag.clone());
        if self.include_state {
            let mut s = Matrix::new(1, obs.state.len(), obs.state.to_vec()).map_err(perr)?;
            if let Some(n) = &self.normalizer.state {
                n.normalize(&mut s).map_err(perr)?;
            }
            ex = ex.with_state(s);
        }
        let out: Tensor<B, 3> = framework.predict_action(&[ex]).map_err(perr)?;
        let [_, t, d] = out.dims();
        let values: Vec<f32> = out.into_data().convert::<f32>().to_vec().map_err(|e| perr(format!("{e:?}")))?;
        if d < self.action_dim {
            return Err(perr(format!("the model predicts {d}-D actions, the statistics of `{}` have {}", self.tag, self.action_dim)));
        }
        // The embodiment's leading dimensions, as starvla-serve returns them.
        let dk = self.action_dim;
        let values: Vec<f32> = values.chunks_exact(d).flat_map(|row| row[..dk].iter().copied()).collect();
        let mut chunk = Matrix::new(t, dk, values).map_err(perr)?;
        self.normalizer.action.unnormalize(&mut chunk).map_err(perr)?;
        Ok((0..t).map(|r| chunk.row(r).to_vec()).collect())
    }
}

/// A framework held elsewhere (e.g. the model being trained, on its training device) as a policy.
pub struct FrameworkPolicy<'a, B: Backend, F: Framework<B>> {
    pub framework: &'a F,
    pub spec: &'a PolicySpec,
    /// What the results' protocol records as the policy.
    pub description: serde_json::Value,
    pub _backend: PhantomData<B>,
}

impl<'a, B: Backend, F: Framework<B>> FrameworkPolicy<'a, B, F> {
    pub fn new(framework: &'a F, spec: &'a PolicySpec, description: serde_json::Value) -> Self {
        Self { framework, spec, description, _backend: PhantomData }
    }
}

impl<B: Backend, F: Framework<B>> Policy for FrameworkPolicy<'_, B, F> {
    fn describe(&self) -> serde_json::Value {
        self.description.clone()
    }

    fn predict(&mut self, obs: &Observation) -> Result<Vec<Vec<f32>>> {
        self.spec.predict(self.framework, obs)
    }
}

/// A trained starvla run directory (`config.yaml`, `dataset_statistics.json`,
/// `checkpoints/steps_<N>_model.safetensors`) as a policy on the CPU.
pub struct CheckpointPolicy {
    framework: AnyFramework<Cpu>,
    spec: PolicySpec,
    root: PathBuf,
    step: u64,
}

impl CheckpointPolicy {
    /// Loads the latest checkpoint of the run at `root`.
    pub fn load(root: &Path) -> Result<Self> {
        let run = RunDir::open(root).map_err(perr)?;
        let config = run.read_config().map_err(perr)?;
        let stats = run.read_statistics().map_err(perr)?;
        let step = run
            .latest_step()
            .map_err(perr)?
            .ok_or_else(|| SimError::Policy(format!("{}: no checkpoint in summary.jsonl / checkpoints/", root.display())))?;
        let spec = PolicySpec::new(&config, &stats, &root.display().to_string())?;
        let device = Default::default();
        let framework = build::<Cpu>(&config, &device).map_err(perr)?;
        let source = run.load_model(step).map_err(perr)?;
        let (framework, report) = load_module(framework, &source, &LoadOptions::default()).map_err(perr)?;
        if !report.missing.is_empty() {
            return Err(SimError::Policy(format!(
                "{}: checkpoint step {step} lacks parameters {:?}",
                root.display(),
                report.missing
            )));
        }
        Ok(Self { framework, spec, root: root.to_path_buf(), step })
    }
}

impl Policy for CheckpointPolicy {
    fn describe(&self) -> serde_json::Value {
        serde_json::json!({
            "kind": "checkpoint",
            "checkpoint": self.root.display().to_string(),
            "step": self.step,
            "framework": self.framework.name(),
            "action_horizon": self.framework.action_horizon(),
            "robot_tag": self.spec.robot_tag(),
            "include_state": self.spec.include_state,
        })
    }

    fn predict(&mut self, obs: &Observation) -> Result<Vec<Vec<f32>>> {
        self.spec.predict(&self.framework, obs)
    }
}
