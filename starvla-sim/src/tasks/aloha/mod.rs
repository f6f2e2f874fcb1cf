//! ALOHA bimanual tasks of the PyPI package `gym-aloha` 0.1.5 (`AlohaTransferCube-v0`,
//! `AlohaInsertion-v0`) on our MuJoCo: two ViperX 300s arms under joint-position control, MJCF
//! and meshes read from the unpacked package (`.mujoco/gym_aloha/assets`).
//!
//! As gym-aloha (`env.py`, `tasks/sim.py`, dm_control's `control.Environment`):
//! - observation: the `top` camera and `agent_pos`, 14-D `[left 6 joints, left gripper, right 6
//!   joints, right gripper]`, grippers normalised to 0 (closed) .. 1 (open);
//! - action: 14-D absolute joint positions in the same layout, grippers un-normalised to the
//!   finger slides `[g, -g]`; one step is `DT` = 0.02 s = 10 physics steps (50 Hz);
//! - reset: arms at `START_ARM_POSE`, objects where `sample_box_pose(seed)` /
//!   `sample_insertion_pose(seed)` put them (numpy's `RandomState`, bit for bit: [`sampling`]);
//! - reward 0..=4 from contacts ([`reward`]), success = reward 4 (the episode ends there, as
//!   gym-aloha's `terminated`); horizon 400 (LeRobot's `episode_length`).
//!
//! The scripted expert is ACT's ([`crate::experts::aloha`]): end-effector waypoints in the mocap
//! scene, replayed as a joint trajectory here.

pub mod bimanual;
pub mod reward;
pub mod sampling;
pub mod task;

use starvla_core::RgbImage;

use crate::assets;
use crate::error::{Result, SimError};
use crate::experts::aloha as expert;
use crate::physics::Physics;
use crate::tasks::{Env, StepInfo, TaskInfo};
use bimanual::{Bimanual, START_ARM_POSE, unnormalize_gripper};
pub use reward::MAX_REWARD;
pub use task::AlohaTask;

/// A task's constants.
#[derive(Debug, Clone)]
pub struct AlohaDef {
    /// The gymnasium id without the `gym_aloha/` namespace.
    pub name: &'static str,
    pub task: AlohaTask,
    /// The task string of LeRobot's `aloha_sim_*` datasets.
    pub instruction: &'static str,
    /// Joint-position scene below `gym_aloha/assets/`.
    pub model: &'static str,
    /// End-effector (mocap) scene the expert plans in.
    pub ee_model: &'static str,
}

/// The ported tasks.
pub static TASKS: &[AlohaDef] = &[
    AlohaDef {
        name: "AlohaTransferCube-v0",
        task: AlohaTask::TransferCube,
        instruction: "Pick up the cube with the right arm and transfer it to the left arm.",
        model: "bimanual_viperx_transfer_cube.xml",
        ee_model: "bimanual_viperx_end_effector_transfer_cube.xml",
    },
    AlohaDef {
        name: "AlohaInsertion-v0",
        task: AlohaTask::Insertion,
        instruction: "Insert the peg into the socket.",
        model: "bimanual_viperx_insertion.xml",
        ee_model: "bimanual_viperx_end_effector_insertion.xml",
    },
];

/// Episode length (LeRobot's `AlohaEnv.episode_length`, ACT's `episode_len`).
pub const HORIZON: usize = 400;

/// The task definition for a name: `AlohaTransferCube-v0`, `gym_aloha/AlohaTransferCube-v0`,
/// `transfer_cube` / `transfer-cube` (and the same for insertion).
pub fn find(name: &str) -> Option<&'static AlohaDef> {
    let bare = name.strip_prefix("gym_aloha/").or_else(|| name.strip_prefix("aloha/")).unwrap_or(name);
    TASKS.iter().find(|d| d.name == bare || d.task.name() == bare || d.task.name().replace('_', "-") == bare)
}

/// gym-aloha's `AlohaEnv(task, obs_type="pixels_agent_pos")` on our MuJoCo.
pub struct AlohaEnv {
    def: &'static AlohaDef,
    scene: Bimanual,
    info: TaskInfo,
    seed: u32,
    steps: usize,
    reward: u32,
    /// The expert's joint trajectory for `seed`, planned on the first `expert_action` call.
    plan: Option<expert::Plan>,
    /// The mocap scene the expert plans in (loaded on first use).
    ee_scene: Option<Bimanual>,
    /// How the expert departs from ACT's script (none by default).
    variation: expert::Variation,
}

impl AlohaEnv {
    /// Loads the task's joint-position scene from the unpacked package.
    pub fn new(name: &str) -> Result<Self> {
        let def =
            find(name).ok_or_else(|| SimError::UnknownTask { name: name.to_string(), known: TASKS.iter().map(|d| d.name).collect::<Vec<_>>().join(", ") })?;
        let physics = Physics::from_xml(assets::aloha_dir()?.join("assets").join(def.model))?;
        let scene = Bimanual::load(physics, def.task)?;
        let info = TaskInfo {
            suite: "aloha",
            name: def.name,
            instruction: def.instruction,
            horizon: HORIZON,
            action_dim: 14,
            state_dim: 14,
            camera: "top",
            robot_tag: "aloha",
            fps: 1.0 / bimanual::DT,
        };
        Ok(Self { def, scene, info, seed: 0, steps: 0, reward: 0, plan: None, ee_scene: None, variation: expert::Variation::default() })
    }

    pub fn def(&self) -> &'static AlohaDef {
        self.def
    }

    /// The joint-position scene.
    pub fn scene(&self) -> &Bimanual {
        &self.scene
    }

    /// The reward of the last step (0 after a reset).
    pub fn reward(&self) -> u32 {
        self.reward
    }

    /// The reward of the current physics state's contacts (after `Physics::set_state`, for
    /// checks against recorded states).
    pub fn reward_of_current_state(&self) -> u32 {
        self.scene.reward()
    }

    /// Steps taken since the reset.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The expert's plan for the current seed, computing it if needed.
    pub fn expert_plan(&mut self) -> Result<&expert::Plan> {
        if self.plan.as_ref().map(|p| (p.seed, p.variation)) != Some((self.seed, self.variation)) {
            if self.ee_scene.is_none() {
                let path = assets::aloha_dir()?.join("assets").join(self.def.ee_model);
                self.ee_scene = Some(Bimanual::load(Physics::from_xml(path)?, self.def.task)?);
            }
            let ee = self.ee_scene.as_mut().expect("loaded above");
            self.plan = Some(expert::plan(self.def.task, ee, self.seed, HORIZON, self.variation)?);
        }
        Ok(self.plan.as_ref().expect("planned above"))
    }

    /// `before_step`: arm joints as given, each gripper `[g, -g]` with `g` un-normalised.
    fn set_action(&mut self, a: &[f64; 14]) {
        let ctrl = self.scene.physics.ctrl_mut();
        ctrl[..6].copy_from_slice(&a[..6]);
        let gl = unnormalize_gripper(a[6]);
        ctrl[6] = gl;
        ctrl[7] = -gl;
        ctrl[8..14].copy_from_slice(&a[7..13]);
        let gr = unnormalize_gripper(a[13]);
        ctrl[14] = gr;
        ctrl[15] = -gr;
    }
}

/// A seed as numpy's `RandomState` takes it.
pub fn numpy_seed(seed: u64) -> Result<u32> {
    u32::try_from(seed).map_err(|_| SimError::Input(format!("seed {seed}: gym-aloha seeds numpy's RandomState, which takes 0..=4294967295")))
}

impl Env for AlohaEnv {
    fn info(&self) -> &TaskInfo {
        &self.info
    }

    /// gym-aloha's `reset(seed)`: the sampled object poses, arms and controls at `START_ARM_POSE`.
    fn reset(&mut self, seed: u64) -> Result<()> {
        self.seed = numpy_seed(seed)?;
        let objects = self.def.task.sample(self.seed);
        self.scene.reset(&objects, &START_ARM_POSE, |_| {})?;
        self.steps = 0;
        self.reward = 0;
        Ok(())
    }

    fn step(&mut self, action: &[f32]) -> Result<StepInfo> {
        let a: [f32; 14] = action.try_into().map_err(|_| SimError::Input(format!("{}: action of {} values, expected 14", self.info.name, action.len())))?;
        if let Some(i) = a.iter().position(|v| !v.is_finite()) {
            return Err(SimError::Input(format!("{}: action[{i}] = {} is not finite", self.info.name, a[i])));
        }
        if self.steps >= HORIZON {
            return Err(SimError::Input(format!("{}: step {} past the horizon {HORIZON}; reset first", self.info.name, self.steps)));
        }
        self.set_action(&a.map(|v| v as f64));
        self.scene.step();
        self.steps += 1;
        self.reward = self.scene.reward();
        Ok(StepInfo { success: self.reward == MAX_REWARD, truncated: self.steps == HORIZON, reward: Some(self.reward as f64) })
    }

    fn state(&self) -> Vec<f32> {
        self.scene.agent_pos().iter().map(|v| *v as f32).collect()
    }

    /// ACT's scripted expert is open loop (its trajectory is fixed at the first step from the
    /// initial object poses), so the whole episode is planned once per seed in the mocap scene
    /// and the step-`t` joint target of that plan is returned: the same actions ACT's
    /// `record_sim_episodes.py` replays. It does not react to a state that a different policy
    /// has driven elsewhere.
    fn expert_action(&mut self) -> Result<Vec<f32>> {
        let t = self.steps;
        let plan = self.expert_plan()?;
        let a = plan.joint_actions.get(t).ok_or_else(|| SimError::Input(format!("expert: no action past step {t}")))?;
        Ok(a.iter().map(|v| *v as f32).collect())
    }

    fn physics(&mut self) -> &mut Physics {
        &mut self.scene.physics
    }

    fn set_handover_jitter(&mut self, meters: f64) -> Result<()> {
        self.variation = expert::Variation { meet_jitter: meters }.validated()?;
        Ok(())
    }

    fn postprocess_image(&self, image: RgbImage) -> RgbImage {
        image
    }
}
