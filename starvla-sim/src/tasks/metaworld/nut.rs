//! `assembly-v3` and `disassemble-v3` (`metaworld/envs/sawyer_{assembly,disassemble}_peg_v3.py`):
//! put a round nut (with a handle, the "wrench") onto a peg, or lift it off. One model; the
//! ranges, where the peg goes and the success test differ.

use super::{dist, xyz};
use crate::error::Result;
use crate::experts::metaworld as expert;
use crate::tasks::metaworld::sawyer::{OBS_DIM, SawyerCore, SawyerTask, TaskDef};

const fn def(name: &'static str, instruction: &'static str, hand_init_y: f32, reset: (&'static [f64], &'static [f64]), goal: ([f64; 3], [f64; 3])) -> TaskDef {
    TaskDef {
        name,
        instruction,
        model: "sawyer_xyz/sawyer_assembly_peg.xml",
        hand_low: [-0.5, 0.40, 0.05],
        hand_high: [0.5, 1.0, 0.5],
        mocap_low: None,
        mocap_high: None,
        // float32 in the Python sources
        hand_init_pos: [0.0, hand_init_y as f64, 0.2f32 as f64],
        reset_low: reset.0,
        reset_high: reset.1,
        goal_low: goal.0,
        goal_high: goal.1,
        max_path_length: 500,
    }
}

pub const ASSEMBLY: TaskDef = def(
    "assembly-v3",
    "Pick up a nut and place it onto a peg",
    0.6,
    (&[0.0, 0.6, 0.02, -0.1, 0.75, 0.1], &[0.0, 0.6, 0.02, 0.1, 0.85, 0.1]),
    ([-0.1, 0.75, 0.1], [0.1, 0.85, 0.1]),
);
/// Its goal space is the reset's goal part raised 5 mm.
pub const DISASSEMBLE: TaskDef = def(
    "disassemble-v3",
    "Pick a nut out of a peg",
    0.4,
    (&[0.0, 0.6, 0.025, -0.1, 0.6, 0.1699], &[0.1, 0.75, 0.02501, 0.1, 0.75, 0.1701]),
    ([-0.1 + 0.0, 0.6 + 0.0, 0.1699 + 0.005], [0.1 + 0.0, 0.75 + 0.0, 0.1701 + 0.005]),
);

pub struct Nut {
    def: &'static TaskDef,
    assembles: bool,
}

impl Nut {
    pub fn assembly() -> Self {
        Self { def: &ASSEMBLY, assembles: true }
    }

    pub fn disassemble() -> Self {
        Self { def: &DISASSEMBLE, assembles: false }
    }
}

impl SawyerTask for Nut {
    fn def(&self) -> &TaskDef {
        self.def
    }

    /// Nut and goal at least 10 cm apart in the plane. assembly: the peg 5 cm under the goal;
    /// disassemble: the peg under the nut (`mj_forward` before the nut is placed), the goal 15 cm
    /// above the nut.
    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()> {
        let mut v = core.rand_vec();
        while dist(&v[..2], &v[3..5]) < 0.1 {
            v = core.rand_vec();
        }
        let nut = xyz(&v[..3]);
        core.obj_init_pos = nut;
        if self.assembles {
            core.target_pos = xyz(&v[3..]);
            let t = core.target_pos;
            core.set_obj_xyz(nut)?;
            core.set_model_body_pos("peg", [t[0] - 0.0, t[1] - 0.0, t[2] - 0.05])?;
            core.set_model_site_pos("pegTop", t)?;
        } else {
            core.target_pos = [nut[0] + 0.0, nut[1] + 0.0, nut[2] + 0.15];
            core.set_model_body_pos("peg", [nut[0] + 0.0, nut[1] + 0.0, nut[2] + 0.03])?;
            core.set_model_site_pos("pegTop", [nut[0] + 0.0, nut[1] + 0.0, nut[2] + 0.08])?;
            core.physics.forward();
            core.set_obj_xyz(nut)?;
        }
        Ok(())
    }

    /// The nut's `RoundNut-8` site (on its handle).
    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.site_pos("RoundNut-8").map(|p| p.to_vec()).unwrap_or_default()
    }

    fn quat_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.body_xquat("RoundNut").map(|q| q.to_vec()).unwrap_or_default()
    }

    /// assembly: the nut's centre (`RoundNut` site) within 2 cm of the peg in the plane and
    /// below the peg top; disassemble: the observed handle above the goal height.
    fn success(&self, core: &SawyerCore, obs: &[f64; OBS_DIM], _action: &[f32; 4]) -> bool {
        if self.assembles {
            let Ok(c) = core.site_pos("RoundNut") else { return false };
            let t = core.target_pos;
            let e = [t[0] - c[0], t[1] - c[1], t[2] - c[2]];
            (e[0] * e[0] + e[1] * e[1]).sqrt() < 0.02 && e[2] > 0.0
        } else {
            obs[6] > core.target_pos[2]
        }
    }

    fn target_sites(&self, core: &SawyerCore) -> Vec<(&'static str, [f64; 3])> {
        vec![("pegTop", core.target_pos)]
    }

    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4] {
        if self.assembles { expert::assembly(obs) } else { expert::disassemble(obs) }
    }
}
