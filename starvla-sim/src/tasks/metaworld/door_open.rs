//! `door-open-v3` (`metaworld/envs/sawyer_door_v3.py`): swing a door open by its handle.

use super::xyz;
use crate::error::Result;
use crate::experts::metaworld as expert;
use crate::tasks::metaworld::sawyer::{OBS_DIM, SawyerCore, SawyerTask, TaskDef};

pub const DEF: TaskDef = TaskDef {
    name: "door-open-v3",
    instruction: "Open a door with a revolving joint",
    model: "sawyer_xyz/sawyer_door_pull.xml",
    hand_low: [-0.5, 0.40, 0.05],
    hand_high: [0.5, 1.0, 0.5],
    mocap_low: None,
    mocap_high: None,
    // float64 in the Python source (no dtype)
    hand_init_pos: [0.0, 0.6, 0.2],
    reset_low: &[0.0, 0.85, 0.15],
    reset_high: &[0.1, 0.95, 0.15],
    goal_low: [-0.3, 0.4, 0.1499],
    goal_high: [-0.2, 0.5, 0.1501],
    max_path_length: 500,
};

#[derive(Default)]
pub struct DoorOpen;

impl SawyerTask for DoorOpen {
    fn def(&self) -> &TaskDef {
        &DEF
    }

    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()> {
        let v = xyz(&core.rand_vec());
        core.obj_init_pos = v;
        core.target_pos = [v[0] + -0.3, v[1] + -0.45, v[2] + 0.0];
        core.set_model_body_pos("door", v)?;
        core.set_model_site_pos("goal", core.target_pos)?;
        // `_set_obj_xyz(0)`: the door hinge closed, at rest.
        core.set_joint_state("doorjoint", 0.0)?;
        Ok(())
    }

    /// The handle geom.
    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.geom_pos("handle").map(|p| p.to_vec()).unwrap_or_default()
    }

    fn quat_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.geom_quat("handle").map(|q| q.to_vec()).unwrap_or_default()
    }

    /// `abs(obs[4] - target x) <= 0.08`: the handle has swung far enough in x.
    fn success(&self, core: &SawyerCore, obs: &[f64; OBS_DIM], _action: &[f32; 4]) -> bool {
        (obs[4] - core.target_pos[0]).abs() <= 0.08
    }

    /// `_target_site_config` is empty: no site is re-placed after a step.
    fn target_sites(&self, _core: &SawyerCore) -> Vec<(&'static str, [f64; 3])> {
        Vec::new()
    }

    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4] {
        expert::door_open(obs)
    }
}
