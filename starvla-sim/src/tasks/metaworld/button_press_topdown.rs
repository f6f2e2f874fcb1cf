//! `button-press-topdown-v3` (`metaworld/envs/sawyer_button_press_topdown_v3.py`): press a
//! button down from above.

use super::xyz;
use crate::error::Result;
use crate::experts::metaworld as expert;
use crate::tasks::metaworld::sawyer::{OBS_DIM, SawyerCore, SawyerTask, TaskDef};

pub const DEF: TaskDef = TaskDef {
    name: "button-press-topdown-v3",
    instruction: "Press a button from the top",
    model: "sawyer_xyz/sawyer_button_press_topdown.xml",
    hand_low: [-0.5, 0.40, 0.05],
    hand_high: [0.5, 1.0, 0.5],
    mocap_low: None,
    mocap_high: None,
    // float32 in the Python source
    hand_init_pos: [0.0, 0.4f32 as f64, 0.2f32 as f64],
    reset_low: &[-0.1, 0.8, 0.115],
    reset_high: &[0.1, 0.9, 0.115],
    goal_low: [-0.5, 0.40, 0.05],
    goal_high: [0.5, 1.0, 0.5],
    max_path_length: 500,
};

#[derive(Default)]
pub struct ButtonPressTopdown;

impl SawyerTask for ButtonPressTopdown {
    fn def(&self) -> &TaskDef {
        &DEF
    }

    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()> {
        let v = xyz(&core.rand_vec());
        core.obj_init_pos = v;
        core.set_model_body_pos("box", v)?;
        core.physics.forward();
        core.target_pos = core.site_pos("hole")?;
        Ok(())
    }

    /// The button top: `button` + (0, 0, 0.193).
    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.body_com("button").map(|p| vec![p[0], p[1], p[2] + 0.193]).unwrap_or_default()
    }

    fn quat_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.body_xquat("button").map(|q| q.to_vec()).unwrap_or_default()
    }

    /// `obj_to_target = |target z - button z| <= 0.024`.
    fn success(&self, core: &SawyerCore, obs: &[f64; OBS_DIM], _action: &[f32; 4]) -> bool {
        (core.target_pos[2] - obs[6]).abs() <= 0.024
    }

    /// No goal site is re-placed after a step.
    fn target_sites(&self, _core: &SawyerCore) -> Vec<(&'static str, [f64; 3])> {
        Vec::new()
    }

    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4] {
        expert::button_press_topdown(obs)
    }
}
