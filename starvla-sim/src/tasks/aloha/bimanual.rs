//! The two ViperX 300s arms of gym-aloha's scenes (`bimanual_viperx_*.xml`) stepped as gym-aloha's
//! dm_control `control.Environment` steps them, with the 14-D joint view of `sim.py`.
//!
//! dm_control (`Physics.step`, `legacy_step=True`) runs `mj_step2` on the state `mj_step1` left,
//! `n_sub_steps - 1` full `mj_step`s, then `mj_step1` again, so after a control step the contacts
//! (which the reward reads) are those of the *new* state. [`Bimanual::step`] does the same.

use crate::error::{Result, SimError};
use crate::physics::Physics;
use crate::tasks::aloha::reward::RewardGeoms;
use crate::tasks::aloha::task::AlohaTask;

/// gym-aloha's `DT`: one control step, seconds (50 Hz).
pub const DT: f64 = 0.02;
/// Robot joints in qpos before the objects: per arm 6 joints + 2 finger slides.
pub const ROBOT_QPOS: usize = 16;
/// `START_ARM_POSE` of `constants.py` (qpos and ctrl of both arms at reset).
pub const START_ARM_POSE: [f64; 16] = [0.0, -0.96, 1.16, 0.0, -0.3, 0.0, 0.02239, -0.02239, 0.0, -0.96, 1.16, 0.0, -0.3, 0.0, 0.02239, -0.02239];
/// `PUPPET_GRIPPER_POSITION_OPEN` / `_CLOSE` (left finger slide, metres).
pub const GRIPPER_OPEN: f64 = 0.05800;
pub const GRIPPER_CLOSE: f64 = 0.01844;

/// `normalize_puppet_gripper_position`: finger slide (m) to 0 (closed) .. 1 (open).
pub fn normalize_gripper(x: f64) -> f64 {
    (x - GRIPPER_CLOSE) / (GRIPPER_OPEN - GRIPPER_CLOSE)
}

/// `unnormalize_puppet_gripper_position`: 0 (closed) .. 1 (open) to the finger slide (m).
pub fn unnormalize_gripper(x: f64) -> f64 {
    x * (GRIPPER_OPEN - GRIPPER_CLOSE) + GRIPPER_CLOSE
}

/// One gym-aloha scene: joint-position (`bimanual_viperx_<task>.xml`, 16 position actuators) or
/// end-effector (`bimanual_viperx_end_effector_<task>.xml`, two mocap welds + 4 finger actuators).
pub struct Bimanual {
    pub physics: Physics,
    task: AlohaTask,
    geoms: RewardGeoms,
    /// physics steps per control step: `round(DT / timestep)` as dm_control's `compute_n_steps`.
    n_sub_steps: usize,
}

impl Bimanual {
    /// Loads a scene and checks the layout gym-aloha relies on (16 robot qpos, then the objects).
    pub fn load(physics: Physics, task: AlohaTask) -> Result<Self> {
        let objects = physics.qpos().len().checked_sub(ROBOT_QPOS);
        if objects != Some(task.object_qpos()) {
            return Err(SimError::Input(format!(
                "{}: {} qpos values, gym-aloha's {} scene has {} (16 robot + {} object)",
                physics.path().display(),
                physics.qpos().len(),
                task.name(),
                ROBOT_QPOS + task.object_qpos(),
                task.object_qpos()
            )));
        }
        let ratio = DT / physics.timestep();
        let n_sub_steps = ratio.round() as usize;
        if n_sub_steps == 0 || (ratio - n_sub_steps as f64).abs() > 1e-8 {
            return Err(SimError::Input(format!(
                "{}: timestep {} does not divide gym-aloha's control step {DT}",
                physics.path().display(),
                physics.timestep()
            )));
        }
        let geoms = RewardGeoms::find(&physics, task)?;
        Ok(Self { physics, task, geoms, n_sub_steps })
    }

    /// Physics steps per control step (10 for the 2 ms default timestep).
    pub fn n_sub_steps(&self) -> usize {
        self.n_sub_steps
    }

    /// `mj_resetData`, arms at `START_ARM_POSE`, objects at `object_qpos`; `ctrl` as given; then
    /// `mj_forward` (dm_control's `reset_context` exit). Mocap poses are set by the caller first
    /// through `before_forward`.
    pub fn reset(&mut self, object_qpos: &[f64], ctrl: &[f64], before_forward: impl FnOnce(&mut Physics)) -> Result<()> {
        if object_qpos.len() != self.task.object_qpos() {
            return Err(SimError::Input(format!("{}: object pose of {} values, expected {}", self.task.name(), object_qpos.len(), self.task.object_qpos())));
        }
        let p = &mut self.physics;
        p.reset();
        p.qpos_mut()[..ROBOT_QPOS].copy_from_slice(&START_ARM_POSE);
        p.qpos_mut()[ROBOT_QPOS..].copy_from_slice(object_qpos);
        p.ctrl_mut().copy_from_slice(ctrl);
        before_forward(p);
        p.forward();
        Ok(())
    }

    /// One control step with the controls already set: dm_control's legacy `Physics.step`.
    pub fn step(&mut self) {
        self.physics.step2();
        self.physics.step(self.n_sub_steps - 1);
        self.physics.step1();
    }

    /// `get_qpos`: per arm 6 joint angles and the normalised left finger slide (`agent_pos`).
    pub fn agent_pos(&self) -> [f64; 14] {
        let q = self.physics.qpos();
        let mut out = [0.0; 14];
        out[..6].copy_from_slice(&q[..6]);
        out[6] = normalize_gripper(q[6]);
        out[7..13].copy_from_slice(&q[8..14]);
        out[13] = normalize_gripper(q[14]);
        out
    }

    /// The objects' free-joint poses (`get_env_state`: qpos after the robot).
    pub fn object_qpos(&self) -> &[f64] {
        &self.physics.qpos()[ROBOT_QPOS..]
    }

    /// The task's reward (0..=4) from the current contacts (`get_reward` of `sim.py`).
    pub fn reward(&self) -> u32 {
        self.geoms.reward(&self.physics)
    }
}
