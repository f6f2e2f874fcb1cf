//! Tasks: a seeded reset, a step from one action, a success flag, an instruction, and what a
//! policy observes (camera images + proprioceptive state). Suites: [`metaworld`] (Sawyer, MT10)
//! and [`aloha`] (gym-aloha's bimanual transfer cube and insertion).

pub mod aloha;
pub mod metaworld;

use starvla_core::RgbImage;

use crate::error::{Result, SimError};
use crate::physics::Physics;
use crate::render::Renderer;

/// What one step reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInfo {
    /// The task's success function on the state after the step.
    pub success: bool,
    /// The step count reached the task's horizon.
    pub truncated: bool,
    /// The task's own reward for the step where the suite defines one (gym-aloha's contact
    /// stages 0-4); `None` for MetaWorld, whose shaped reward starvla-sim does not compute.
    pub reward: Option<f64>,
}

/// Fixed facts about a task.
#[derive(Debug, Clone)]
pub struct TaskInfo {
    /// Suite name (`metaworld`, `aloha`).
    pub suite: &'static str,
    /// Task name as the suite spells it (`pick-place-v3`).
    pub name: &'static str,
    /// The one language instruction of the task.
    pub instruction: &'static str,
    /// Steps before truncation.
    pub horizon: usize,
    /// Action dimension.
    pub action_dim: usize,
    /// Proprioceptive state dimension.
    pub state_dim: usize,
    /// The camera the policy sees.
    pub camera: &'static str,
    /// The embodiment tag used for statistics (`dataset_statistics.json` key).
    pub robot_tag: &'static str,
    /// Control frequency in Hz (of one `step`).
    pub fps: f64,
}

/// A simulated task.
pub trait Env {
    /// Fixed facts: name, instruction, horizon, dimensions, camera.
    fn info(&self) -> &TaskInfo;
    /// Resets to the initial state drawn from `seed`.
    fn reset(&mut self, seed: u64) -> Result<()>;
    /// Applies one action (`info().action_dim` values).
    fn step(&mut self, action: &[f32]) -> Result<StepInfo>;
    /// The proprioceptive state the policy sees (`info().state_dim` values).
    fn state(&self) -> Vec<f32>;
    /// The scripted expert's action for the current state.
    fn expert_action(&mut self) -> Result<Vec<f32>>;
    /// The simulation.
    fn physics(&mut self) -> &mut Physics;
    /// Moves the scripted expert's handover (meeting) point by a per-seed offset of up to
    /// `meters` per axis (0: the expert as ported). Only bimanual tasks hand over.
    fn set_handover_jitter(&mut self, meters: f64) -> Result<()> {
        if meters == 0.0 {
            return Ok(());
        }
        Err(crate::error::SimError::Input(format!("{}: its expert has no handover to jitter (--handover-jitter is for the ALOHA tasks)", self.info().name)))
    }
    /// Turns a raw render of `info().camera` into the policy's image (e.g. LeRobot's 180 degree
    /// flip of MetaWorld's `corner2`).
    fn postprocess_image(&self, image: RgbImage) -> RgbImage {
        image
    }
}

/// A renderer for `env`'s policy camera at `width x height`.
pub fn camera(env: &mut dyn Env, width: usize, height: usize) -> Result<Renderer> {
    let cam = env.info().camera;
    Renderer::new(env.physics(), cam, width, height)
}

/// Renders the policy's image of the current state.
pub fn observe(env: &mut dyn Env, renderer: &mut Renderer) -> Result<RgbImage> {
    let raw = renderer.render(env.physics())?;
    Ok(env.postprocess_image(raw))
}

/// Every task's name, suite and instruction.
pub fn list() -> Vec<(&'static str, &'static str, &'static str)> {
    let metaworld = metaworld::TASKS.iter().map(|t| ("metaworld", t.name, t.instruction));
    let aloha = aloha::TASKS.iter().map(|t| ("aloha", t.name, t.instruction));
    metaworld.chain(aloha).collect()
}

/// Builds a task by name (`reach-v3`, or `metaworld/reach-v3`; `AlohaInsertion-v0`,
/// `gym_aloha/AlohaInsertion-v0` or `insertion`).
pub fn make(name: &str) -> Result<Box<dyn Env>> {
    if aloha::find(name).is_some() {
        return Ok(Box::new(aloha::AlohaEnv::new(name)?));
    }
    let bare = name.strip_prefix("metaworld/").or_else(|| name.strip_prefix("metaworld-")).unwrap_or(name);
    if metaworld::TASKS.iter().any(|t| t.name == bare) {
        return Ok(Box::new(metaworld::SawyerEnv::new(bare)?));
    }
    Err(SimError::UnknownTask { name: name.to_string(), known: list().iter().map(|(_, n, _)| *n).collect::<Vec<_>>().join(", ") })
}
