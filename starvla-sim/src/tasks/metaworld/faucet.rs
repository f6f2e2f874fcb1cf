//! `faucet-open-v3` and `faucet-close-v3` (`metaworld/envs/sawyer_faucet_{open,close}_v3.py`):
//! turn a faucet handle round to one side or the other. One env, two sets of data: which handle
//! end is observed, which goal site is used, and which side the goal is on.

use super::{dist, xyz};
use crate::error::Result;
use crate::experts::metaworld as expert;
use crate::tasks::metaworld::sawyer::{OBS_DIM, SawyerCore, SawyerTask, TaskDef};

/// `_handle_length`: the goal sits this far to the side of the faucet base.
const HANDLE_LENGTH: f64 = 0.175;
/// `_target_radius`.
const TARGET_RADIUS: f64 = 0.07;

const fn def(name: &'static str, instruction: &'static str, low: &'static [f64], high: &'static [f64]) -> TaskDef {
    TaskDef {
        name,
        instruction,
        model: "sawyer_xyz/sawyer_faucet.xml",
        hand_low: [-0.5, 0.40, -0.15],
        hand_high: [0.5, 1.0, 0.5],
        mocap_low: None,
        mocap_high: None,
        // float64 in the Python sources
        hand_init_pos: [0.0, 0.4, 0.2],
        reset_low: low,
        reset_high: high,
        // goal_space = the hand bounds
        goal_low: [-0.5, 0.40, -0.15],
        goal_high: [0.5, 1.0, 0.5],
        max_path_length: 500,
    }
}

pub const OPEN: TaskDef = def("faucet-open-v3", "Rotate the faucet counter-clockwise", &[-0.05, 0.8, 0.0], &[0.05, 0.85, 0.0]);
pub const CLOSE: TaskDef = def("faucet-close-v3", "Rotate the faucet clockwise", &[-0.1, 0.8, 0.0], &[0.1, 0.85, 0.0]);

pub struct Faucet {
    def: &'static TaskDef,
    /// +1 opens (goal toward +x), -1 closes.
    side: f64,
}

impl Faucet {
    pub fn open() -> Self {
        Self { def: &OPEN, side: 1.0 }
    }

    pub fn close() -> Self {
        Self { def: &CLOSE, side: -1.0 }
    }

    fn opens(&self) -> bool {
        self.side > 0.0
    }

    /// (the goal site, the other one, the observed handle-end site)
    fn sites(&self) -> (&'static str, &'static str, &'static str) {
        if self.opens() { ("goal_open", "goal_close", "handleStartOpen") } else { ("goal_close", "goal_open", "handleStartClose") }
    }
}

impl SawyerTask for Faucet {
    fn def(&self) -> &TaskDef {
        self.def
    }

    /// The faucet base at the drawn position, the goal beside it; only faucet-close runs
    /// `mj_forward` before observing (faucet-open's first observation reads the handle site where
    /// the previous state left it, as the package's does).
    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()> {
        let v = xyz(&core.rand_vec());
        core.obj_init_pos = v;
        core.set_model_body_pos("faucetBase", v)?;
        core.target_pos = [v[0] + self.side * HANDLE_LENGTH, v[1] + 0.0, v[2] + 0.125];
        if !self.opens() {
            core.physics.forward();
        }
        core.set_model_site_pos(self.sites().0, core.target_pos)?;
        Ok(())
    }

    /// The handle end: its site lowered by 1 cm.
    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.site_pos(self.sites().2).map(|p| vec![p[0], p[1], p[2] - 0.01]).unwrap_or_default()
    }

    fn quat_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.body_xquat("faucetBase").map(|q| q.to_vec()).unwrap_or_default()
    }

    /// `target_to_obj <= 0.07`; faucet-open shifts the observed end by (-0.04, 0, 0.03) first.
    fn success(&self, core: &SawyerCore, obs: &[f64; OBS_DIM], _action: &[f32; 4]) -> bool {
        let mut obj = xyz(&obs[4..7]);
        if self.opens() {
            obj = [obj[0] + -0.04, obj[1] + 0.0, obj[2] + 0.03];
        }
        dist(&obj, &core.target_pos) <= TARGET_RADIUS
    }

    /// The goal site at the goal, the other one parked out of sight.
    fn target_sites(&self, core: &SawyerCore) -> Vec<(&'static str, [f64; 3])> {
        let (goal, other, _) = self.sites();
        vec![(goal, core.target_pos), (other, [10.0, 10.0, 10.0])]
    }

    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4] {
        if self.opens() { expert::faucet_open(obs) } else { expert::faucet_close(obs) }
    }
}
