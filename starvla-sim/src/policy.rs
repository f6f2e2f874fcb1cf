//! What drives a task during an episode: a [`Controller`] turns an [`Observation`] into an
//! action chunk in the environment's units. The model side is starvla-models' one
//! [`Policy`] (normalisation, `predict_action`, slicing, un-normalisation); this module only
//! adapts the simulator to it: [`observation_example`] makes the `Example` a policy is given, and
//! [`InProcess`] runs a policy in this process (a checkpoint on the CPU, or the model the trainer
//! holds). [`crate::remote::RemotePolicy`] reaches a policy served by `starvla-serve` with the
//! same example.

use std::path::Path;

use burn::backend::NdArray;
use burn::tensor::backend::Backend;
use starvla_core::{Example, Framework, Matrix, RgbImage};
use starvla_models::frameworks::AnyFramework;
use starvla_models::policy::Policy;

use crate::error::{Result, SimError};

/// What a controller sees at one step.
pub struct Observation<'a> {
    /// The policy camera, as the task renders it.
    pub image: &'a RgbImage,
    /// Proprioceptive state.
    pub state: &'a [f32],
    pub instruction: &'a str,
    pub robot_tag: &'a str,
}

/// Observation -> chunk of actions (rows), in the environment's units.
pub trait Controller {
    /// A short description for the results' protocol (checkpoint, step, framework).
    fn describe(&self) -> serde_json::Value;
    /// Called at each episode start.
    fn reset(&mut self) {}
    /// Predicts an action chunk `[T][D]`.
    fn predict(&mut self, obs: &Observation) -> Result<Vec<Vec<f32>>>;
}

/// The raw example of an observation: the render, the instruction, and the un-normalised state
/// when the model takes one (the policy resizes and normalises).
pub fn observation_example(obs: &Observation, with_state: bool) -> Result<Example> {
    let ex = Example::new(vec![obs.image.clone()], obs.instruction);
    if !with_state {
        return Ok(ex);
    }
    let state = Matrix::new(1, obs.state.len(), obs.state.to_vec()).map_err(perr)?;
    Ok(ex.with_state(state))
}

/// Evaluation executes the predicted actions as they are: a run trained on relative actions
/// (`datasets.vla_data.action_mode` other than `abs`) cannot be evaluated yet.
pub fn check_absolute_actions(action_mode: Option<&str>, what: &str) -> Result<()> {
    match action_mode.filter(|m| *m != "abs") {
        Some(mode) => Err(SimError::Unsupported(format!(
            "{what}: datasets.vla_data.action_mode `{mode}`: evaluation executes the predicted actions as they are (abs); relative modes are not converted back yet"
        ))),
        None => Ok(()),
    }
}

/// The CPU backend of a checkpoint evaluated in process.
pub type Cpu = NdArray<f32>;

fn perr(e: impl std::fmt::Display) -> SimError {
    SimError::Policy(e.to_string())
}

/// A policy run in this process, acting as the task's embodiment (the statistics' only one, or
/// the task's robot tag among several).
pub struct InProcess<B: Backend, M: Framework<B> = AnyFramework<B>> {
    policy: Policy<B, M>,
    description: serde_json::Value,
}

impl InProcess<Cpu> {
    /// The latest checkpoint of the run directory `root`, on the CPU.
    pub fn load(root: &Path) -> Result<Self> {
        let policy = Policy::<Cpu>::load(root, None, &Default::default()).map_err(|e| SimError::Policy(format!("{}: {e}", root.display())))?;
        let info = policy.info();
        let description = serde_json::json!({
            "kind": "checkpoint",
            "checkpoint": root.display().to_string(),
            "step": info.checkpoint.as_ref().map(|c| c.1),
            "framework": info.framework,
            "action_horizon": info.action_chunk_size,
            "unnorm_keys": info.unnorm_keys,
            "include_state": info.state_dim.is_some(),
        });
        Self::new(policy, description, &root.display().to_string())
    }
}

impl<B: Backend, M: Framework<B>> InProcess<B, M> {
    /// `description` is what the results' protocol records as the policy; `what` names the run
    /// in errors.
    pub fn new(policy: Policy<B, M>, description: serde_json::Value, what: &str) -> Result<Self> {
        check_absolute_actions(policy.info().action_mode.as_deref(), what)?;
        Ok(Self { policy, description })
    }

    pub fn policy(&self) -> &Policy<B, M> {
        &self.policy
    }
}

impl<B: Backend, M: Framework<B>> Controller for InProcess<B, M> {
    fn describe(&self) -> serde_json::Value {
        self.description.clone()
    }

    fn predict(&mut self, obs: &Observation) -> Result<Vec<Vec<f32>>> {
        let key = self.policy.unnorm_key(None, Some(obs.robot_tag)).map_err(perr)?;
        let ex = observation_example(obs, self.policy.info().state_dim.is_some())?;
        let chunk = self.policy.predict(&[ex], &[&key]).map_err(perr)?.remove(0);
        let [t, _] = chunk.shape();
        Ok((0..t).map(|r| chunk.row(r).to_vec()).collect())
    }
}
