//! The handle family: `handle-press-v3`, `handle-press-side-v3`, `handle-pull-v3`,
//! `handle-pull-side-v3` (`metaworld/envs/sawyer_handle_{press,pull}{,_side}_v3.py`): press a
//! handle down or pull it up, facing the arm or sideways. One env, four sets of data: model,
//! ranges, the observed handle site, the handle's starting joint value, the goal site, and how
//! success is measured.

use super::{dist, xyz};
use crate::error::Result;
use crate::experts::metaworld as expert;
use crate::tasks::metaworld::sawyer::{OBS_DIM, SawyerCore, SawyerTask, TaskDef};

/// The hand bounds, also the goal space of the sideways variants.
const HAND_LOW: [f64; 3] = [-0.5, 0.40, 0.05];
const HAND_HIGH: [f64; 3] = [0.5, 1.0, 0.5];

const fn def(
    name: &'static str,
    instruction: &'static str,
    model: &'static str,
    reset: (&'static [f64], &'static [f64]),
    goal: ([f64; 3], [f64; 3]),
) -> TaskDef {
    TaskDef {
        name,
        instruction,
        model,
        hand_low: HAND_LOW,
        hand_high: HAND_HIGH,
        mocap_low: None,
        mocap_high: None,
        // float64 in the Python sources
        hand_init_pos: [0.0, 0.6, 0.2],
        reset_low: reset.0,
        reset_high: reset.1,
        goal_low: goal.0,
        goal_high: goal.1,
        max_path_length: 500,
    }
}

pub const PRESS: TaskDef = def(
    "handle-press-v3",
    "Press a handle down",
    "sawyer_xyz/sawyer_handle_press.xml",
    (&[-0.1, 0.8, -0.001], &[0.1, 0.9, 0.001]),
    ([-0.1, 0.55, 0.04], [0.1, 0.70, 0.08]),
);
pub const PRESS_SIDE: TaskDef = def(
    "handle-press-side-v3",
    "Press a handle down sideways",
    "sawyer_xyz/sawyer_handle_press_sideways.xml",
    (&[-0.35, 0.65, -0.001], &[-0.25, 0.75, 0.001]),
    (HAND_LOW, HAND_HIGH),
);
pub const PULL: TaskDef = def(
    "handle-pull-v3",
    "Pull a handle up",
    "sawyer_xyz/sawyer_handle_press.xml",
    (&[-0.1, 0.8, -0.001], &[0.1, 0.9, 0.001]),
    ([-0.1, 0.55, 0.04], [0.1, 0.70, 0.18]),
);
pub const PULL_SIDE: TaskDef = def(
    "handle-pull-side-v3",
    "Pull a handle up sideways",
    "sawyer_xyz/sawyer_handle_press_sideways.xml",
    (&[-0.35, 0.65, 0.0], &[-0.25, 0.75, 0.0]),
    (HAND_LOW, HAND_HIGH),
);

/// How `obj_to_target` is measured.
#[derive(Clone, Copy)]
enum Metric {
    /// `|handle z - target z|`.
    Height,
    /// `|handle - target|` in 3-D.
    Distance,
}

pub struct Handle {
    def: &'static TaskDef,
    /// The site `_get_pos_objects` reads.
    site: &'static str,
    /// `_set_obj_xyz(value)`: the handle joint (`qpos[9]`) at reset.
    joint_init: f64,
    /// The site whose position becomes the goal.
    goal_site: &'static str,
    metric: Metric,
    threshold: f64,
    policy: fn(&[f64; OBS_DIM]) -> [f32; 4],
}

impl Handle {
    pub fn press() -> Self {
        Self {
            def: &PRESS,
            site: "handleStart",
            joint_init: -0.001,
            goal_site: "goalPress",
            metric: Metric::Height,
            threshold: 0.02,
            policy: expert::handle_press,
        }
    }

    pub fn press_side() -> Self {
        Self { def: &PRESS_SIDE, policy: expert::handle_press_side, ..Self::press() }
    }

    pub fn pull() -> Self {
        Self {
            def: &PULL,
            site: "handleRight",
            joint_init: -0.1,
            goal_site: "goalPull",
            metric: Metric::Height,
            // `SawyerXYZEnv.TARGET_RADIUS` (handle-pull does not override it)
            threshold: 0.05,
            policy: expert::handle_pull,
        }
    }

    pub fn pull_side() -> Self {
        Self { def: &PULL_SIDE, site: "handleCenter", metric: Metric::Distance, threshold: 0.08, policy: expert::handle_pull_side, ..Self::pull() }
    }
}

impl SawyerTask for Handle {
    fn def(&self) -> &TaskDef {
        self.def
    }

    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()> {
        let v = xyz(&core.rand_vec());
        core.obj_init_pos = v;
        core.set_model_body_pos("box", v)?;
        // `_set_obj_xyz`: qpos[9] and qvel[9] = 0, `set_state`.
        core.set_qpos_state(9, &[self.joint_init], true)?;
        core.target_pos = core.site_pos(self.goal_site)?;
        // (handle-pull-side then sets `obj_init_pos` to the handle site; only its reward reads it)
        Ok(())
    }

    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.site_pos(self.site).map(|p| p.to_vec()).unwrap_or_default()
    }

    /// `np.zeros(4)` (the handle's orientation is not observed).
    fn quat_objects(&self, _core: &SawyerCore) -> Vec<f64> {
        vec![0.0; 4]
    }

    /// The observed handle against the goal site (handle-press reads the site afresh, the same
    /// value the observation holds).
    fn success(&self, core: &SawyerCore, obs: &[f64; OBS_DIM], _action: &[f32; 4]) -> bool {
        let obj = xyz(&obs[4..7]);
        let d = match self.metric {
            Metric::Height => (obj[2] - core.target_pos[2]).abs(),
            Metric::Distance => dist(&obj, &core.target_pos),
        };
        d <= self.threshold
    }

    /// No goal site is re-placed after a step.
    fn target_sites(&self, _core: &SawyerCore) -> Vec<(&'static str, [f64; 3])> {
        Vec::new()
    }

    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4] {
        (self.policy)(obs)
    }
}
