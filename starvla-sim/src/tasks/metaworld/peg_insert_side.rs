//! `peg-insert-side-v3` (`metaworld/envs/sawyer_peg_insertion_side_v3.py`): pick up a peg and
//! insert it sideways into a hole in a box.

use super::{dist, xyz};
use crate::error::Result;
use crate::experts::metaworld as expert;
use crate::tasks::metaworld::sawyer::{OBS_DIM, SawyerCore, SawyerTask, TaskDef};

/// The hole sits this far from the box body (`_target_pos = pos_box + (0.03, 0, 0.13)`).
const HOLE: [f64; 3] = [0.03, 0.0, 0.13];

pub const DEF: TaskDef = TaskDef {
    name: "peg-insert-side-v3",
    instruction: "Insert a peg sideways",
    model: "sawyer_xyz/sawyer_peg_insertion_side.xml",
    hand_low: [-0.5, 0.40, 0.05],
    hand_high: [0.5, 1.0, 0.5],
    mocap_low: None,
    mocap_high: None,
    // float64 in the Python source
    hand_init_pos: [0.0, 0.6, 0.2],
    // obj_low + goal_low (the box), obj_high + goal_high
    reset_low: &[0.0, 0.5, 0.02, -0.35, 0.4, -0.001],
    reset_high: &[0.2, 0.7, 0.02, -0.25, 0.7, 0.001],
    // goal_low/high + HOLE, summed in float64 as numpy does
    goal_low: [-0.35 + 0.03, 0.4 + 0.0, -0.001 + 0.13],
    goal_high: [-0.25 + 0.03, 0.7 + 0.0, 0.001 + 0.13],
    max_path_length: 500,
};

#[derive(Default)]
pub struct PegInsertSide;

impl SawyerTask for PegInsertSide {
    fn def(&self) -> &TaskDef {
        &DEF
    }

    /// Peg and box at least 10 cm apart in xy; the peg is placed through its free joint
    /// (`mj_forward`), the box in the model only.
    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()> {
        let mut v = core.rand_vec();
        while dist(&v[..2], &v[3..5]) < 0.1 {
            v = core.rand_vec();
        }
        let (peg, pos_box) = (xyz(&v[..3]), xyz(&v[3..]));
        core.obj_init_pos = peg;
        core.set_obj_xyz(peg)?;
        core.set_model_body_pos("box", pos_box)?;
        core.target_pos = [pos_box[0] + HOLE[0], pos_box[1] + HOLE[1], pos_box[2] + HOLE[2]];
        core.set_model_site_pos("goal", core.target_pos)?;
        Ok(())
    }

    /// The grasp site of the peg.
    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.site_pos("pegGrasp").map(|p| p.to_vec()).unwrap_or_default()
    }

    fn quat_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.site_quat("pegGrasp").map(|q| q.to_vec()).unwrap_or_default()
    }

    /// `obj_to_target = |(pegHead - target) * (1, 2, 2)| <= 0.07`: the peg head is in the hole.
    fn success(&self, core: &SawyerCore, _obs: &[f64; OBS_DIM], _action: &[f32; 4]) -> bool {
        let Ok(head) = core.site_pos("pegHead") else { return false };
        let t = core.target_pos;
        let scaled = [(head[0] - t[0]) * 1.0, (head[1] - t[1]) * 2.0, (head[2] - t[2]) * 2.0];
        dist(&scaled, &[0.0; 3]) <= 0.07
    }

    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4] {
        expert::peg_insert_side(obs)
    }
}
