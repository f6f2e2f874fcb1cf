//! `door-lock-v3` and `door-unlock-v3` (`metaworld/envs/sawyer_door_{lock,unlock}_v3.py`): turn
//! the lock on a door down (lock) or round from locked (unlock). One model; the two differ in
//! how the lock starts, which lock site is observed, where the goal is and how it is measured.

use super::xyz;
use crate::error::Result;
use crate::experts::metaworld as expert;
use crate::tasks::metaworld::sawyer::{FRAME_SKIP, OBS_DIM, SawyerCore, SawyerTask, TaskDef};

const HAND_LOW: [f64; 3] = [-0.5, 0.40, -0.15];
const HAND_HIGH: [f64; 3] = [0.5, 1.0, 0.5];

const fn def(name: &'static str, instruction: &'static str, goal: ([f64; 3], [f64; 3])) -> TaskDef {
    TaskDef {
        name,
        instruction,
        model: "sawyer_xyz/sawyer_door_lock.xml",
        hand_low: HAND_LOW,
        hand_high: HAND_HIGH,
        mocap_low: None,
        mocap_high: None,
        // float32 in the Python sources
        hand_init_pos: [0.0, 0.6f32 as f64, 0.2f32 as f64],
        reset_low: &[-0.1, 0.8, 0.15],
        reset_high: &[0.1, 0.85, 0.15],
        goal_low: goal.0,
        goal_high: goal.1,
        max_path_length: 500,
    }
}

/// door-lock's goal space is the hand bounds.
pub const LOCK: TaskDef = def("door-lock-v3", "Lock the door by rotating the lock clockwise", (HAND_LOW, HAND_HIGH));
pub const UNLOCK: TaskDef = def("door-unlock-v3", "Unlock the door by rotating the lock counter-clockwise", ([0.0, 0.64, 0.2100], [0.2, 0.7, 0.2111]));

pub struct DoorLock {
    def: &'static TaskDef,
    locks: bool,
}

impl DoorLock {
    pub fn lock() -> Self {
        Self { def: &LOCK, locks: true }
    }

    pub fn unlock() -> Self {
        Self { def: &UNLOCK, locks: false }
    }
}

impl SawyerTask for DoorLock {
    fn def(&self) -> &TaskDef {
        self.def
    }

    /// The door at the drawn position; door-lock then lets the lock settle for `frame_skip` bare
    /// `mj_step`s, door-unlock sets it turned (`qpos[9] = 1.5708`, at rest). The goal is offset
    /// from the `lock_link` body where it then is.
    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()> {
        let v = xyz(&core.rand_vec());
        core.set_model_body_pos("door", v)?;
        let offset = if self.locks {
            core.physics.step(FRAME_SKIP);
            [0.0, -0.04, -0.1]
        } else {
            #[allow(clippy::approx_constant)] // MetaWorld's literal, not pi/2: the same state as Python
            core.set_qpos_state(9, &[1.5708], true)?;
            [0.1, -0.04, 0.0]
        };
        let lock = core.body_com("lock_link")?;
        core.obj_init_pos = lock;
        core.target_pos = [lock[0] + offset[0], lock[1] + offset[1], lock[2] + offset[2]];
        Ok(())
    }

    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64> {
        let site = if self.locks { "lockStartLock" } else { "lockStartUnlock" };
        core.site_pos(site).map(|p| p.to_vec()).unwrap_or_default()
    }

    fn quat_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.body_xquat("door_link").map(|q| q.to_vec()).unwrap_or_default()
    }

    /// `obj_to_target <= 0.02`: in z for door-lock, in x for door-unlock (observed lock site).
    fn success(&self, core: &SawyerCore, obs: &[f64; OBS_DIM], _action: &[f32; 4]) -> bool {
        let axis = if self.locks { 2 } else { 0 };
        (core.target_pos[axis] - obs[4 + axis]).abs() <= 0.02
    }

    /// The task's goal site at the goal, the other one parked out of sight.
    fn target_sites(&self, core: &SawyerCore) -> Vec<(&'static str, [f64; 3])> {
        let (goal, other) = if self.locks { ("goal_lock", "goal_unlock") } else { ("goal_unlock", "goal_lock") };
        vec![(goal, core.target_pos), (other, [10.0, 10.0, 10.0])]
    }

    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4] {
        if self.locks { expert::door_lock(obs) } else { expert::door_unlock(obs) }
    }
}
