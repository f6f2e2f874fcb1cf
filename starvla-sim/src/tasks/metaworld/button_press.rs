//! The button-press family beside MT10's top-down one: `button-press-v3`,
//! `button-press-wall-v3` (`sawyer_button_press{,_wall}_v3.py`: press a button forward in y, the
//! second behind a wall) and `button-press-topdown-wall-v3`
//! (`sawyer_button_press_topdown_wall_v3.py`: press down in z behind a wall). They differ only
//! in data: model, ranges, which axis the button travels along, the success threshold, the policy.

use super::xyz;
use crate::error::Result;
use crate::experts::metaworld as expert;
use crate::tasks::metaworld::sawyer::{OBS_DIM, SawyerCore, SawyerTask, TaskDef};

const fn def(name: &'static str, instruction: &'static str, model: &'static str, reset_low: &'static [f64], reset_high: &'static [f64]) -> TaskDef {
    TaskDef {
        name,
        instruction,
        model,
        hand_low: [-0.5, 0.40, 0.05],
        hand_high: [0.5, 1.0, 0.5],
        mocap_low: None,
        mocap_high: None,
        // float32 in the Python sources
        hand_init_pos: [0.0, 0.4f32 as f64, 0.2f32 as f64],
        reset_low,
        reset_high,
        // goal_space = the hand bounds
        goal_low: [-0.5, 0.40, 0.05],
        goal_high: [0.5, 1.0, 0.5],
        max_path_length: 500,
    }
}

pub const PRESS: TaskDef = def("button-press-v3", "Press a button", "sawyer_xyz/sawyer_button_press.xml", &[-0.1, 0.85, 0.115], &[0.1, 0.9, 0.115]);
pub const WALL: TaskDef =
    def("button-press-wall-v3", "Bypass a wall and press a button", "sawyer_xyz/sawyer_button_press_wall.xml", &[-0.05, 0.85, 0.1149], &[0.05, 0.9, 0.1151]);
pub const TOPDOWN_WALL: TaskDef = def(
    "button-press-topdown-wall-v3",
    "Bypass a wall and press a button from the top",
    "sawyer_xyz/sawyer_button_press_topdown_wall.xml",
    &[-0.1, 0.8, 0.115],
    &[0.1, 0.9, 0.115],
);

pub struct ButtonPress {
    def: &'static TaskDef,
    /// The axis the button travels along (1: y, forward; 2: z, top-down).
    axis: usize,
    /// `obj_to_target <= threshold` is success.
    threshold: f64,
    policy: fn(&[f64; OBS_DIM]) -> [f32; 4],
}

impl ButtonPress {
    pub fn press() -> Self {
        Self { def: &PRESS, axis: 1, threshold: 0.02, policy: expert::button_press }
    }

    pub fn wall() -> Self {
        Self { def: &WALL, axis: 1, threshold: 0.03, policy: expert::button_press_wall }
    }

    pub fn topdown_wall() -> Self {
        Self { def: &TOPDOWN_WALL, axis: 2, threshold: 0.024, policy: expert::button_press_topdown_wall }
    }
}

impl SawyerTask for ButtonPress {
    fn def(&self) -> &TaskDef {
        self.def
    }

    /// The box at the drawn position; the forward buttons also reset their joint (`qpos[9] = 0`,
    /// at rest, `set_state`), the top-down one only runs `mj_forward`; the goal is the `hole` site.
    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()> {
        let v = xyz(&core.rand_vec());
        core.obj_init_pos = v;
        core.set_model_body_pos("box", v)?;
        if self.axis == 1 {
            core.set_qpos_state(9, &[0.0], true)?;
        } else {
            core.physics.forward();
        }
        core.target_pos = core.site_pos("hole")?;
        Ok(())
    }

    /// The button face: `button` + 0.193 toward the arm (y) or up (z).
    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64> {
        let face = if self.axis == 1 { [0.0, -0.193, 0.0] } else { [0.0, 0.0, 0.193] };
        core.body_com("button").map(|p| vec![p[0] + face[0], p[1] + face[1], p[2] + face[2]]).unwrap_or_default()
    }

    fn quat_objects(&self, core: &SawyerCore) -> Vec<f64> {
        core.body_xquat("button").map(|q| q.to_vec()).unwrap_or_default()
    }

    /// `obj_to_target = |target - button|` along the travel axis, observed button.
    fn success(&self, core: &SawyerCore, obs: &[f64; OBS_DIM], _action: &[f32; 4]) -> bool {
        (core.target_pos[self.axis] - obs[4 + self.axis]).abs() <= self.threshold
    }

    /// No goal site is re-placed after a step.
    fn target_sites(&self, _core: &SawyerCore) -> Vec<(&'static str, [f64; 3])> {
        Vec::new()
    }

    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4] {
        (self.policy)(obs)
    }
}
