//! `box-close-v3` (`metaworld/envs/sawyer_box_close_v3.py`): pick up a box's lid and put it on.

use super::{dist, xyz};
use crate::error::Result;
use crate::experts::metaworld as expert;
use crate::tasks::metaworld::sawyer::{FRAME_SKIP, OBS_DIM, SawyerCore, SawyerTask, TaskDef};

/// The lid's starting height: `init_config["obj_init_pos"][2]`, a float32 in the source.
const LID_Z: f64 = 0.02f32 as f64;

pub const DEF: TaskDef = TaskDef {
    name: "box-close-v3",
    instruction: "Grasp the cover and close the box with it",
    model: "sawyer_xyz/sawyer_box.xml",
    hand_low: [-0.5, 0.40, 0.05],
    hand_high: [0.5, 1.0, 0.5],
    mocap_low: None,
    mocap_high: None,
    // float32 in the Python source
    hand_init_pos: [0.0, 0.6f32 as f64, 0.2f32 as f64],
    reset_low: &[-0.05, 0.5, 0.02, -0.1, 0.7, 0.133],
    reset_high: &[0.05, 0.55, 0.02, 0.1, 0.8, 0.133],
    goal_low: [-0.1, 0.7, 0.133],
    goal_high: [0.1, 0.8, 0.133],
    max_path_length: 500,
};

#[derive(Default)]
pub struct BoxClose;

impl SawyerTask for BoxClose {
    fn def(&self) -> &TaskDef {
        &DEF
    }

    /// Lid and box at least 25 cm apart in the plane; the box moved (keeping its height), then
    /// `frame_skip` bare `mj_step`s, then the lid placed.
    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()> {
        let box_height = core.body_com("boxbody")?[2];
        let mut v = core.rand_vec();
        while dist(&v[..2], &v[3..5]) < 0.25 {
            v = core.rand_vec();
        }
        core.obj_init_pos = [v[0], v[1], LID_Z];
        core.target_pos = xyz(&v[3..]);
        core.set_model_body_pos("boxbody", [v[3], v[4], box_height])?;
        core.physics.step(FRAME_SKIP);
        core.set_obj_xyz(core.obj_init_pos)?;
        core.set_model_site_pos("goal", core.target_pos)?;
        Ok(())
    }

    /// The lid (`top_link`).
    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.body_com("top_link").map(|p| p.to_vec()).unwrap_or_default()
    }

    fn quat_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.body_xquat("top_link").map(|q| q.to_vec()).unwrap_or_default()
    }

    /// `|lid - target| < 0.08`, with the observed lid.
    fn success(&self, core: &SawyerCore, obs: &[f64; OBS_DIM], _action: &[f32; 4]) -> bool {
        dist(&xyz(&obs[4..7]), &core.target_pos) < 0.08
    }

    /// No goal site is re-placed after a step.
    fn target_sites(&self, _core: &SawyerCore) -> Vec<(&'static str, [f64; 3])> {
        Vec::new()
    }

    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4] {
        expert::box_close(obs)
    }
}
