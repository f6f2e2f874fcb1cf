//! `door-close-v3` (`metaworld/envs/sawyer_door_close_v3.py`): swing an open door shut.

use super::{dist, xyz};
use crate::error::Result;
use crate::experts::metaworld as expert;
use crate::tasks::metaworld::sawyer::{OBS_DIM, SawyerCore, SawyerTask, TaskDef};

pub const DEF: TaskDef = TaskDef {
    name: "door-close-v3",
    instruction: "Close a door with a revolving joint",
    model: "sawyer_xyz/sawyer_door_pull.xml",
    hand_low: [-0.5, 0.40, 0.05],
    hand_high: [0.5, 1.0, 0.5],
    mocap_low: None,
    mocap_high: None,
    // float32 in the Python source
    hand_init_pos: [-0.5, 0.6f32 as f64, 0.2f32 as f64],
    reset_low: &[0.0, 0.85, 0.15],
    reset_high: &[0.1, 0.95, 0.15],
    goal_low: [0.2, 0.65, 0.1499],
    goal_high: [0.3, 0.75, 0.1501],
    max_path_length: 500,
};

#[derive(Default)]
pub struct DoorClose;

impl SawyerTask for DoorClose {
    fn def(&self) -> &TaskDef {
        &DEF
    }

    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()> {
        let v = xyz(&core.rand_vec());
        core.obj_init_pos = v;
        core.target_pos = [v[0] + 0.2, v[1] + -0.2, v[2] + 0.0];
        core.set_model_body_pos("door", v)?;
        core.set_model_site_pos("goal", core.target_pos)?;
        // `_set_obj_xyz(-1.5708)`: the door starts swung open, at rest.
        #[allow(clippy::approx_constant)] // MetaWorld's literal, not pi/2: the same state as Python
        core.set_joint_state("doorjoint", -1.5708)?;
        Ok(())
    }

    /// The handle geom.
    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.geom_pos("handle").map(|p| p.to_vec()).unwrap_or_default()
    }

    fn quat_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.geom_quat("handle").map(|q| q.to_vec()).unwrap_or_default()
    }

    /// `obj_to_target = |handle - target| <= 0.08`, with the observed handle.
    fn success(&self, core: &SawyerCore, obs: &[f64; OBS_DIM], _action: &[f32; 4]) -> bool {
        dist(&xyz(&obs[4..7]), &core.target_pos) <= 0.08
    }

    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4] {
        expert::door_close(obs)
    }
}
