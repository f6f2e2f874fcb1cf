//! `drawer-open-v3` (`metaworld/envs/sawyer_drawer_open_v3.py`): pull a closed drawer open.

use super::{dist, xyz};
use crate::error::Result;
use crate::experts::metaworld as expert;
use crate::tasks::metaworld::sawyer::{OBS_DIM, SawyerCore, SawyerTask, TaskDef};

/// `maxDist`: how far the drawer must be pulled.
const MAX_DIST: f64 = 0.2;

pub const DEF: TaskDef = TaskDef {
    name: "drawer-open-v3",
    instruction: "Open a drawer",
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
pub struct DrawerOpen;

impl SawyerTask for DrawerOpen {
    fn def(&self) -> &TaskDef {
        &DEF
    }

    /// The drawer body is moved in the model only (no `mj_forward`), so the reset observation
    /// shows the handle where the physics last put it, as in Python.
    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()> {
        let v = xyz(&core.rand_vec());
        core.obj_init_pos = v;
        core.set_model_body_pos("drawer", v)?;
        core.target_pos = [v[0] + 0.0, v[1] + (-0.16 - MAX_DIST), v[2] + 0.09];
        core.set_model_site_pos("goal", core.target_pos)?;
        Ok(())
    }

    /// The handle: `drawer_link` + (0, -0.16, 0).
    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.body_com("drawer_link").map(|p| vec![p[0] + 0.0, p[1] + -0.16, p[2] + 0.0]).unwrap_or_default()
    }

    fn quat_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.body_xquat("drawer_link").map(|q| q.to_vec()).unwrap_or_default()
    }

    /// `handle_error = |obs handle - target| <= 0.03`.
    fn success(&self, core: &SawyerCore, obs: &[f64; OBS_DIM], _action: &[f32; 4]) -> bool {
        dist(&obs[4..7], &core.target_pos) <= 0.03
    }

    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4] {
        expert::drawer_open(obs)
    }
}
