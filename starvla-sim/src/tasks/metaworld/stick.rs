//! `stick-push-v3` and `stick-pull-v3` (`metaworld/envs/sawyer_stick_{push,pull}_v3.py`): grab
//! a stick and use it to push a thermos (on two slide joints) away, or hook its handle and pull
//! it. One model; ranges, where the thermos starts, the observed thermos point and the success
//! test differ.

use super::{dist, xyz};
use crate::error::{Result, SimError};
use crate::experts::metaworld as expert;
use crate::physics::Kind;
use crate::tasks::metaworld::sawyer::{OBS_DIM, SawyerCore, SawyerTask, TaskDef};

/// `stick_init_pos[2]`: the stick's starting height.
const STICK_Z: f64 = 0.02;

const fn def(
    name: &'static str,
    instruction: &'static str,
    hand_low: [f64; 3],
    reset: (&'static [f64], &'static [f64]),
    goal: ([f64; 3], [f64; 3]),
) -> TaskDef {
    TaskDef {
        name,
        instruction,
        model: "sawyer_xyz/sawyer_stick_obj.xml",
        hand_low,
        hand_high: [0.5, 1.0, 0.5],
        mocap_low: None,
        mocap_high: None,
        // float64 in the Python sources
        hand_init_pos: [0.0, 0.6, 0.2],
        reset_low: reset.0,
        reset_high: reset.1,
        goal_low: goal.0,
        goal_high: goal.1,
        max_path_length: 500,
    }
}

pub const PUSH: TaskDef = def(
    "stick-push-v3",
    "Grasp a stick and push a box using the stick",
    [-0.5, 0.40, 0.05],
    // obj_low + goal_low, obj_high + goal_high
    (&[-0.08, 0.58, 0.000, 0.399, 0.55, 0.1319], &[-0.03, 0.62, 0.001, 0.401, 0.6, 0.1321]),
    ([0.399, 0.55, 0.1319], [0.401, 0.6, 0.1321]),
);
pub const PULL: TaskDef = def(
    "stick-pull-v3",
    "Grasp a stick and pull a box with the stick",
    [-0.5, 0.35, 0.05],
    (&[-0.1, 0.55, 0.000, 0.35, 0.45, 0.0199], &[0.0, 0.65, 0.001, 0.45, 0.55, 0.0201]),
    ([0.35, 0.45, 0.0199], [0.45, 0.55, 0.0201]),
);

pub struct Stick {
    def: &'static TaskDef,
    pushes: bool,
}

impl Stick {
    pub fn push() -> Self {
        Self { def: &PUSH, pushes: true }
    }

    pub fn pull() -> Self {
        Self { def: &PULL, pushes: false }
    }
}

impl SawyerTask for Stick {
    fn def(&self) -> &TaskDef {
        self.def
    }

    /// Stick and goal at least 10 cm apart in the plane; the stick through its free joint
    /// (`_set_stick_xyz`), the thermos on its slides. stick-push takes
    /// the goal height from the `insertion` site as it stands before the thermos is placed.
    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()> {
        let mut v = core.rand_vec();
        while dist(&v[..2], &v[3..5]) < 0.1 {
            v = core.rand_vec();
        }
        let stick = [v[0], v[1], STICK_Z];
        let goal_z = if self.pushes { core.site_pos("insertion")?[2] } else { STICK_Z };
        core.target_pos = [v[3], v[4], goal_z];
        core.set_obj_xyz(stick)?;
        // `_set_obj_xyz`: qpos[16:18] = slides, qvel[16:18] = 0; the slides' velocities sit at
        // 15 and 16, so numpy's clipped slice zeroes only the y slide's (kept as it is).
        let slides = if self.pushes { [0.0, 0.0] } else { [0.0, 0.09] };
        let mut qpos = core.physics.qpos().to_vec();
        let mut qvel = core.physics.qvel().to_vec();
        if qpos.len() < 18 || qvel.len() < 17 {
            return Err(SimError::Input(format!("{}: the thermos slides are not at qpos[16..18]", self.def.model)));
        }
        qpos[16..18].copy_from_slice(&slides);
        let end = qvel.len().min(18);
        qvel[16..end].fill(0.0);
        core.physics.set_state(&qpos, &qvel)?;
        core.obj_init_pos = core.body_com("object")?;
        core.set_model_site_pos("goal", core.target_pos)?;
        Ok(())
    }

    /// The stick, then the thermos's `insertion` site (stick-push: 9 cm further in y).
    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64> {
        let (Ok(s), Ok(i)) = (core.body_com("stick"), core.site_pos("insertion")) else { return Vec::new() };
        let dy = if self.pushes { 0.09 } else { 0.0 };
        vec![s[0], s[1], s[2], i[0] + 0.0, i[1] + dy, i[2] + 0.0]
    }

    /// The stick's orientation (from its body matrix), zeros for the thermos.
    fn quat_objects(&self, core: &SawyerCore) -> Vec<f64> {
        let Ok(q) = core.body_quat("stick") else { return Vec::new() };
        [q, [0.0; 4]].concat()
    }

    /// stick-push: the stick held (both pads pushing on it, gripper not closed, lifted 1 cm) and
    /// the thermos within 12 cm of the goal; stick-pull: the handle within 12 cm of the goal with
    /// the stick's end hooked in it.
    fn success(&self, core: &SawyerCore, obs: &[f64; OBS_DIM], _action: &[f32; 4]) -> bool {
        let thermos = xyz(&obs[11..14]);
        let near = dist(&thermos, &core.target_pos) <= 0.12;
        if self.pushes {
            let Ok(geom) = core.physics.id(Kind::Geom, "objGeom") else { return false };
            let held = core.touching_object(geom) && obs[3] > 0.0 && obs[6] - 0.01 > STICK_Z;
            held && near
        } else {
            let Ok(end) = core.site_pos("stick_end") else { return false };
            let inserted = end[0] >= thermos[0] && (end[1] - thermos[1]).abs() <= 0.040 && (end[2] - thermos[2]).abs() <= 0.060;
            near && inserted
        }
    }

    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4] {
        if self.pushes { expert::stick_push(obs) } else { expert::stick_pull(obs) }
    }
}
