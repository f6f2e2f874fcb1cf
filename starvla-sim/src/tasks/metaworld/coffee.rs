//! `coffee-push-v3` and `coffee-pull-v3` (`metaworld/envs/sawyer_coffee_{push,pull}_v3.py`): move
//! a mug under a coffee machine or out from under it. One env, two sets of data: ranges, which
//! end of the move the machine stands at, and which goal site is re-placed.

use super::{dist, xyz};
use crate::error::Result;
use crate::experts::metaworld as expert;
use crate::tasks::metaworld::sawyer::{OBS_DIM, SawyerCore, SawyerTask, TaskDef};

const fn def(name: &'static str, instruction: &'static str, reset: (&'static [f64], &'static [f64]), goal: ([f64; 3], [f64; 3])) -> TaskDef {
    TaskDef {
        name,
        instruction,
        model: "sawyer_xyz/sawyer_coffee.xml",
        hand_low: [-0.5, 0.40, 0.05],
        hand_high: [0.5, 1.0, 0.5],
        mocap_low: None,
        mocap_high: None,
        // float64 in the Python sources
        hand_init_pos: [0.0, 0.4, 0.2],
        reset_low: reset.0,
        reset_high: reset.1,
        goal_low: goal.0,
        goal_high: goal.1,
        max_path_length: 500,
    }
}

pub const PUSH: TaskDef = def(
    "coffee-push-v3",
    "Push a mug under a coffee machine",
    // obj_low + goal_low, obj_high + goal_high (split in two at reset)
    (&[-0.1, 0.55, -0.001, -0.05, 0.7, -0.001], &[0.1, 0.65, 0.001, 0.05, 0.75, 0.001]),
    ([-0.05, 0.7, -0.001], [0.05, 0.75, 0.001]),
);
pub const PULL: TaskDef = def(
    "coffee-pull-v3",
    "Pull a mug from a coffee machine",
    (&[-0.05, 0.7, -0.001, -0.1, 0.55, -0.001], &[0.05, 0.75, 0.001, 0.1, 0.65, 0.001]),
    ([-0.1, 0.55, -0.001], [0.1, 0.65, 0.001]),
);

pub struct Coffee {
    def: &'static TaskDef,
    pushes: bool,
}

impl Coffee {
    pub fn push() -> Self {
        Self { def: &PUSH, pushes: true }
    }

    pub fn pull() -> Self {
        Self { def: &PULL, pushes: false }
    }
}

impl SawyerTask for Coffee {
    fn def(&self) -> &TaskDef {
        self.def
    }

    /// Mug start and goal at least 15 cm apart in the plane; the machine 22 cm behind the goal
    /// (push) or the start (pull).
    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()> {
        let mut v = core.rand_vec();
        while dist(&v[..2], &v[3..5]) < 0.15 {
            v = core.rand_vec();
        }
        let (mug_init, mug_goal) = (xyz(&v[..3]), xyz(&v[3..]));
        core.set_coffee_mug_xyz(mug_init)?;
        core.obj_init_pos = mug_init;
        let under = if self.pushes { mug_goal } else { mug_init };
        core.set_model_body_pos("coffee_machine", [under[0] + 0.0, under[1] + 0.22, under[2] + 0.0])?;
        core.target_pos = mug_goal;
        core.set_model_site_pos("mug_goal", core.target_pos)?;
        Ok(())
    }

    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.body_com("obj").map(|p| p.to_vec()).unwrap_or_default()
    }

    fn quat_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.geom_quat("mug").map(|q| q.to_vec()).unwrap_or_default()
    }

    /// `|mug - target| <= 0.07`, with the observed mug.
    fn success(&self, core: &SawyerCore, obs: &[f64; OBS_DIM], _action: &[f32; 4]) -> bool {
        dist(&xyz(&obs[4..7]), &core.target_pos) <= 0.07
    }

    /// coffee-push re-places `coffee_goal`, coffee-pull `mug_goal`.
    fn target_sites(&self, core: &SawyerCore) -> Vec<(&'static str, [f64; 3])> {
        vec![(if self.pushes { "coffee_goal" } else { "mug_goal" }, core.target_pos)]
    }

    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4] {
        if self.pushes { expert::coffee_push(obs) } else { expert::coffee_pull(obs) }
    }
}
