//! `drawer-close-v3` (`metaworld/envs/sawyer_drawer_close_v3.py`): push an open drawer shut.

use super::{dist, xyz};
use crate::error::Result;
use crate::experts::metaworld as expert;
use crate::tasks::metaworld::sawyer::{OBS_DIM, SawyerCore, SawyerTask, TaskDef};

/// `maxDist`: how far the drawer starts open.
const MAX_DIST: f64 = 0.15;

pub const DEF: TaskDef = TaskDef {
    name: "drawer-close-v3",
    instruction: "Push and close a drawer",
    model: "sawyer_xyz/sawyer_drawer.xml",
    hand_low: [-0.5, 0.40, 0.05],
    hand_high: [0.5, 1.0, 0.5],
    mocap_low: None,
    mocap_high: None,
    // float32 in the Python source
    hand_init_pos: [0.0, 0.6f32 as f64, 0.2f32 as f64],
    reset_low: &[-0.1, 0.9, 0.0],
    reset_high: &[0.1, 0.9, 0.0],
    goal_low: [-0.5, 0.40, 0.05],
    goal_high: [0.5, 1.0, 0.5],
    max_path_length: 500,
};

#[derive(Default)]
pub struct DrawerClose;

impl SawyerTask for DrawerClose {
    fn def(&self) -> &TaskDef {
        &DEF
    }

    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()> {
        let v = xyz(&core.rand_vec());
        core.set_model_body_pos("drawer", v)?;
        core.target_pos = [v[0], v[1] - 0.16, v[2] + 0.09];
        // `_set_obj_xyz(-maxDist)`: the drawer slide joint (qpos 9), drawer open.
        let mut qpos = core.physics.qpos().to_vec();
        let qvel = core.physics.qvel().to_vec();
        qpos[9] = -MAX_DIST;
        core.physics.set_state(&qpos, &qvel)?;
        core.obj_init_pos = xyz(&self.pos_objects(core));
        core.set_model_site_pos("goal", core.target_pos)?;
        Ok(())
    }

    /// The handle: `drawer_link` + (0, -0.16, 0.05).
    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.body_com("drawer_link").map(|p| vec![p[0], p[1] - 0.16, p[2] + 0.05]).unwrap_or_default()
    }

    fn quat_objects(&self, _core: &SawyerCore) -> Vec<f64> {
        vec![0.0; 4]
    }

    /// `target_to_obj <= TARGET_RADIUS + 0.015`.
    fn success(&self, core: &SawyerCore, obs: &[f64; OBS_DIM], _action: &[f32; 4]) -> bool {
        dist(&obs[4..7], &core.target_pos) <= 0.05 + 0.015
    }

    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4] {
        expert::drawer_close(obs)
    }
}
