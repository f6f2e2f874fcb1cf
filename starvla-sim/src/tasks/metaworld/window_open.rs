//! `window-open-v3` (`metaworld/envs/sawyer_window_open_v3.py`): slide a closed window open.

use super::xyz;
use crate::error::Result;
use crate::experts::metaworld as expert;
use crate::tasks::metaworld::sawyer::{OBS_DIM, SawyerCore, SawyerTask, TaskDef};

/// `TARGET_RADIUS`.
const TARGET_RADIUS: f64 = 0.05;

pub const DEF: TaskDef = TaskDef {
    name: "window-open-v3",
    instruction: "Push and open a window",
    model: "sawyer_xyz/sawyer_window_horizontal.xml",
    hand_low: [-0.5, 0.40, 0.05],
    hand_high: [0.5, 1.0, 0.5],
    mocap_low: None,
    mocap_high: None,
    // float32 in the Python source
    hand_init_pos: [0.0, 0.4f32 as f64, 0.2f32 as f64],
    reset_low: &[-0.1, 0.7, 0.16],
    reset_high: &[0.1, 0.9, 0.16],
    goal_low: [-0.5, 0.40, 0.05],
    goal_high: [0.5, 1.0, 0.5],
    max_path_length: 500,
};

#[derive(Default)]
pub struct WindowOpen;

impl SawyerTask for WindowOpen {
    fn def(&self) -> &TaskDef {
        &DEF
    }

    /// The window body is moved in the model and its slide set in `qpos`, both without
    /// `mj_forward`, so the reset observation is the pre-reset kinematics, as in Python.
    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()> {
        let v = xyz(&core.rand_vec());
        core.obj_init_pos = v;
        core.target_pos = [v[0] + 0.2, v[1] + 0.0, v[2] + 0.0];
        core.set_model_body_pos("window", v)?;
        core.set_joint_qpos("window_slide", 0.0)?;
        core.set_model_site_pos("goal", core.target_pos)?;
        Ok(())
    }

    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.site_pos("handleOpenStart").map(|p| p.to_vec()).unwrap_or_default()
    }

    fn quat_objects(&self, _core: &SawyerCore) -> Vec<f64> {
        vec![0.0; 4]
    }

    /// `|handle x - target x| <= TARGET_RADIUS`, on the live handle site.
    fn success(&self, core: &SawyerCore, _obs: &[f64; OBS_DIM], _action: &[f32; 4]) -> bool {
        core.site_pos("handleOpenStart").is_ok_and(|h| (h[0] - core.target_pos[0]).abs() <= TARGET_RADIUS)
    }

    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4] {
        expert::window_open(obs)
    }
}
