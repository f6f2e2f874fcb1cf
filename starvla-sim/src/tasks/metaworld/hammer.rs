//! `hammer-v3` (`metaworld/envs/sawyer_hammer_v3.py`): pick up a hammer and drive a nail into a
//! box on the wall.

use super::xyz;
use crate::error::Result;
use crate::experts::metaworld as expert;
use crate::physics::Kind;
use crate::tasks::metaworld::sawyer::{OBS_DIM, SawyerCore, SawyerTask, TaskDef};

/// The nail's box: not randomised.
const BOX_POS: [f64; 3] = [0.24, 0.85, 0.0];

pub const DEF: TaskDef = TaskDef {
    name: "hammer-v3",
    instruction: "Hammer a screw on the wall",
    model: "sawyer_xyz/sawyer_hammer.xml",
    hand_low: [-0.5, 0.40, 0.05],
    hand_high: [0.5, 1.0, 0.5],
    mocap_low: None,
    mocap_high: None,
    // float64 in the Python source
    hand_init_pos: [0.0, 0.4, 0.2],
    reset_low: &[-0.1, 0.4, 0.0],
    reset_high: &[0.1, 0.5, 0.0],
    goal_low: [0.2399, 0.7399, 0.109],
    goal_high: [0.2401, 0.7401, 0.111],
    max_path_length: 500,
};

#[derive(Default)]
pub struct Hammer;

impl SawyerTask for Hammer {
    fn def(&self) -> &TaskDef {
        &DEF
    }

    /// The box placed in the model only, so the goal (its `goal` site) is read where the last
    /// forward left it, as the package does; the hammer through its free joint.
    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()> {
        core.set_model_body_pos("box", BOX_POS)?;
        core.target_pos = core.site_pos("goal")?;
        let v = xyz(&core.rand_vec());
        core.obj_init_pos = v;
        core.set_obj_xyz(v)?;
        Ok(())
    }

    /// Two objects: the hammer and the nail.
    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64> {
        let (Ok(h), Ok(n)) = (core.body_com("hammer"), core.body_com("nail_link")) else { return Vec::new() };
        [h, n].concat()
    }

    fn quat_objects(&self, core: &SawyerCore) -> Vec<f64> {
        let (Ok(h), Ok(n)) = (core.body_xquat("hammer"), core.body_xquat("nail_link")) else { return Vec::new() };
        [h, n].concat()
    }

    /// The nail driven in: `NailSlideJoint` past 9 cm.
    fn success(&self, core: &SawyerCore, _obs: &[f64; OBS_DIM], _action: &[f32; 4]) -> bool {
        let Ok(joint) = core.physics.id(Kind::Joint, "NailSlideJoint") else { return false };
        core.physics.qpos()[core.physics.joint_qposadr(joint)] > 0.09
    }

    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4] {
        expert::hammer(obs)
    }
}
