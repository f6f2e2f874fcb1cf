//! The shared Sawyer mocap end-effector control of MetaWorld's `sawyer_xyz_env.py`
//! (`SawyerMocapBase` + `SawyerXYZEnv`) and gymnasium's `MujocoEnv` parts it relies on.

use starvla_core::RgbImage;

use super::quat;
use crate::assets;
use crate::error::{Result, SimError};
use crate::physics::{Kind, Physics};
use crate::render::rotate_180;
use crate::rng::NumpyRng;
use crate::tasks::{Env, StepInfo, TaskInfo};

/// Length of MetaWorld's flat observation: `[hand(3), gripper(1), objects(14)]` now and at the
/// previous step, then the goal (3).
pub const OBS_DIM: usize = 39;
/// Gymnasium's `frame_skip` for every MetaWorld task: physics steps per control step.
pub const FRAME_SKIP: usize = 5;
/// `_HAND_SPACE` of the observation space (the hand position is clipped to it).
const HAND_LOW: [f64; 3] = [-0.525, 0.348, -0.0525];
const HAND_HIGH: [f64; 3] = [0.525, 1.025, 0.7];
/// `SawyerXYZEnv.action_scale`: one action unit moves the mocap 1 cm.
const ACTION_SCALE: f32 = 1.0 / 100.0;
/// LeRobot moves camera 2 (`corner2`) here before rendering.
const CORNER2_POS: [f64; 3] = [0.75, 0.075, 0.7];

/// A task's constants (the `__init__` of its `sawyer_*_v3.py`).
#[derive(Debug, Clone)]
pub struct TaskDef {
    pub name: &'static str,
    /// LeRobot's `TASK_DESCRIPTIONS` entry.
    pub instruction: &'static str,
    /// MJCF path below `metaworld/assets/`.
    pub model: &'static str,
    pub hand_low: [f64; 3],
    pub hand_high: [f64; 3],
    /// `mocap_low/high` (default: the hand bounds).
    pub mocap_low: Option<[f64; 3]>,
    pub mocap_high: Option<[f64; 3]>,
    pub hand_init_pos: [f64; 3],
    /// `_random_reset_space` low / high.
    pub reset_low: &'static [f64],
    pub reset_high: &'static [f64],
    /// `goal_space` (the observed goal is clipped to it).
    pub goal_low: [f64; 3],
    pub goal_high: [f64; 3],
    /// `max_path_length`.
    pub max_path_length: usize,
}

/// The task-specific part of a MetaWorld env.
pub trait SawyerTask: Send {
    fn def(&self) -> &TaskDef;
    /// `reset_model()` after `_reset_hand()` has run: draws from `core.rand_vec()`, places objects,
    /// sets `core.target_pos` and `core.obj_init_pos`.
    fn reset_model(&mut self, core: &mut SawyerCore) -> Result<()>;
    /// `_get_pos_objects()` (3 values per object).
    fn pos_objects(&self, core: &SawyerCore) -> Vec<f64>;
    /// `_get_quat_objects()` (4 values per object).
    fn quat_objects(&self, core: &SawyerCore) -> Vec<f64>;
    /// The `success` of `evaluate_state(obs, action)`.
    fn success(&self, core: &SawyerCore, obs: &[f64; OBS_DIM], action: &[f32; 4]) -> bool;
    /// The package's scripted policy (`metaworld/policies/sawyer_*_v3_policy.py`).
    fn policy(&self, obs: &[f64; OBS_DIM]) -> [f32; 4];
    /// `_target_site_config`: sites re-placed at these positions after every step.
    fn target_sites(&self, core: &SawyerCore) -> Vec<(&'static str, [f64; 3])> {
        vec![("goal", core.target_pos)]
    }
}

/// The simulation and the state `SawyerXYZEnv` keeps between calls.
pub struct SawyerCore {
    pub physics: Physics,
    pub rng: NumpyRng,
    pub hand_init_pos: [f64; 3],
    pub mocap_low: [f64; 3],
    pub mocap_high: [f64; 3],
    pub target_pos: [f64; 3],
    pub obj_init_pos: [f64; 3],
    pub init_tcp: [f64; 3],
    pub last_rand_vec: Vec<f64>,
    reset_low: Vec<f64>,
    reset_high: Vec<f64>,
    prev_obs: [f64; 18],
    ids: BaseIds,
}

#[derive(Debug, Clone, Copy)]
struct BaseIds {
    hand: usize,
    mocap: usize,
    right_claw: usize,
    left_claw: usize,
    right_ee: usize,
    left_ee: usize,
    leftpad_geom: usize,
    rightpad_geom: usize,
}

impl SawyerCore {
    fn new(physics: Physics, def: &TaskDef) -> Result<Self> {
        let ids = BaseIds {
            hand: physics.id(Kind::Body, "hand")?,
            mocap: physics.id(Kind::Body, "mocap")?,
            right_claw: physics.id(Kind::Body, "rightclaw")?,
            left_claw: physics.id(Kind::Body, "leftclaw")?,
            right_ee: physics.id(Kind::Site, "rightEndEffector")?,
            left_ee: physics.id(Kind::Site, "leftEndEffector")?,
            leftpad_geom: physics.id(Kind::Geom, "leftpad_geom")?,
            rightpad_geom: physics.id(Kind::Geom, "rightpad_geom")?,
        };
        let mocap_id = physics.model().body_mocapid()[ids.mocap];
        if mocap_id != 0 {
            return Err(SimError::Input(format!("{}: body `mocap` has mocap id {mocap_id}, MetaWorld drives mocap 0", physics.path().display())));
        }
        Ok(Self {
            physics,
            rng: NumpyRng::new(0),
            hand_init_pos: def.hand_init_pos,
            mocap_low: def.mocap_low.unwrap_or(def.hand_low),
            mocap_high: def.mocap_high.unwrap_or(def.hand_high),
            target_pos: [0.0; 3],
            obj_init_pos: [0.0; 3],
            init_tcp: [0.0; 3],
            last_rand_vec: Vec::new(),
            reset_low: def.reset_low.to_vec(),
            reset_high: def.reset_high.to_vec(),
            prev_obs: [0.0; 18],
            ids,
        })
    }

    /// `get_body_com(name)` (gymnasium: the body frame position `data.body(name).xpos`).
    pub fn body_com(&self, name: &str) -> Result<[f64; 3]> {
        Ok(self.physics.body_xpos(self.physics.id(Kind::Body, name)?))
    }

    /// `get_endeff_pos()`: the `hand` body.
    pub fn endeff_pos(&self) -> [f64; 3] {
        self.physics.body_xpos(self.ids.hand)
    }

    /// `tcp_center`: midpoint of the two finger sites.
    pub fn tcp_center(&self) -> [f64; 3] {
        let r = self.physics.site_xpos(self.ids.right_ee);
        let l = self.physics.site_xpos(self.ids.left_ee);
        [(r[0] + l[0]) / 2.0, (r[1] + l[1]) / 2.0, (r[2] + l[2]) / 2.0]
    }

    /// `_get_site_pos(name)`.
    pub fn site_pos(&self, name: &str) -> Result<[f64; 3]> {
        Ok(self.physics.site_xpos(self.physics.id(Kind::Site, name)?))
    }

    /// scipy quaternion `[x, y, z, w]` of a geom's world orientation.
    pub fn geom_quat(&self, name: &str) -> Result<[f64; 4]> {
        Ok(quat::from_matrix(&self.physics.geom_xmat(self.physics.id(Kind::Geom, name)?)))
    }

    /// scipy quaternion `[x, y, z, w]` of a body frame's world orientation (`data.body(name).xmat`).
    pub fn body_quat(&self, name: &str) -> Result<[f64; 4]> {
        Ok(quat::from_matrix(&self.physics.body_xmat(self.physics.id(Kind::Body, name)?)))
    }

    /// scipy quaternion `[x, y, z, w]` of a site's world orientation.
    pub fn site_quat(&self, name: &str) -> Result<[f64; 4]> {
        Ok(quat::from_matrix(&self.physics.site_xmat(self.physics.id(Kind::Site, name)?)))
    }

    /// `data.joint(name).qpos = value` for a one-value joint (slide or hinge), no `mj_forward`
    /// (as the package assigns it).
    pub fn set_joint_qpos(&mut self, name: &str, value: f64) -> Result<()> {
        let adr = self.physics.joint_qposadr(self.physics.id(Kind::Joint, name)?);
        self.physics.qpos_mut()[adr] = value;
        Ok(())
    }

    /// A task's own `_set_obj_xyz` for a one-value joint: that joint's qpos and qvel set (at
    /// rest), then `set_state` (`mj_forward`).
    pub fn set_joint_state(&mut self, name: &str, value: f64) -> Result<()> {
        let id = self.physics.id(Kind::Joint, name)?;
        let (qadr, vadr) = (self.physics.joint_qposadr(id), self.physics.joint_dofadr(id));
        let mut qpos = self.physics.qpos().to_vec();
        let mut qvel = self.physics.qvel().to_vec();
        qpos[qadr] = value;
        qvel[vadr] = 0.0;
        self.physics.set_state(&qpos, &qvel)
    }

    /// A task's own `_set_obj_xyz` that writes `qpos[start..]` by index (the joints after the
    /// arm's nine), then `set_state` (`mj_forward`). `zero_qvel`: the same qvel entries are
    /// zeroed too (button and handle tasks); the plate-slide tasks leave qvel as it is. The arm
    /// and fingers are one-dof joints, so qpos and qvel indices agree here.
    pub fn set_qpos_state(&mut self, start: usize, values: &[f64], zero_qvel: bool) -> Result<()> {
        let mut qpos = self.physics.qpos().to_vec();
        let mut qvel = self.physics.qvel().to_vec();
        let end = start + values.len();
        if end > qpos.len() || (zero_qvel && end > qvel.len()) {
            return Err(SimError::Input(format!(
                "{}: qpos[{start}..{end}] past the model's {} positions / {} velocities",
                self.physics.path().display(),
                qpos.len(),
                qvel.len()
            )));
        }
        qpos[start..end].copy_from_slice(values);
        if zero_qvel {
            qvel[start..end].fill(0.0);
        }
        self.physics.set_state(&qpos, &qvel)
    }

    /// The coffee tasks' `_set_obj_xyz(pos)`: the mug's free joint comes first in
    /// `sawyer_coffee.xml` (`qpos[0:3]`); it also zeroes `qvel[9:15]` (arm joint velocities in
    /// that model, not the mug's), then `set_state`.
    pub fn set_coffee_mug_xyz(&mut self, pos: [f64; 3]) -> Result<()> {
        let mut qpos = self.physics.qpos().to_vec();
        let mut qvel = self.physics.qvel().to_vec();
        if qvel.len() < 15 {
            return Err(SimError::Input(format!("{}: {} velocities, the coffee tasks need 15", self.physics.path().display(), qvel.len())));
        }
        qpos[0..3].copy_from_slice(&pos);
        qvel[9..15].fill(0.0);
        self.physics.set_state(&qpos, &qvel)
    }

    /// `self.model.site(name).pos` (the site's position in its body frame).
    pub fn model_site_pos(&self, name: &str) -> Result<[f64; 3]> {
        Ok(self.physics.model().site_pos()[self.physics.id(Kind::Site, name)?])
    }

    /// `self.model.body(name).pos` (the body's position in its parent frame).
    pub fn model_body_pos(&self, name: &str) -> Result<[f64; 3]> {
        Ok(self.physics.model().body_pos()[self.physics.id(Kind::Body, name)?])
    }

    /// `data.geom(name).xpos`.
    pub fn geom_pos(&self, name: &str) -> Result<[f64; 3]> {
        Ok(self.physics.geom_xpos(self.physics.id(Kind::Geom, name)?))
    }

    /// `_get_state_rand_vec()` with `seeded_rand_vec`: one draw from the reset space.
    pub fn rand_vec(&mut self) -> Vec<f64> {
        let v = self.rng.uniform(&self.reset_low, &self.reset_high);
        self.last_rand_vec = v.clone();
        v
    }

    /// `do_simulation(ctrl, FRAME_SKIP)`.
    pub fn do_simulation(&mut self, ctrl: [f64; 2]) {
        self.physics.ctrl_mut()[..2].copy_from_slice(&ctrl);
        self.physics.step(FRAME_SKIP);
        self.physics.rne_post_constraint();
    }

    /// `_reset_hand()`: 50 control steps holding the mocap at the initial hand position with the
    /// gripper open, then `init_tcp`.
    pub fn reset_hand(&mut self) {
        for _ in 0..50 {
            self.physics.mocap_pos_mut()[0] = self.hand_init_pos;
            self.physics.mocap_quat_mut()[0] = [1.0, 0.0, 1.0, 0.0];
            self.do_simulation([-1.0, 1.0]);
        }
        self.init_tcp = self.tcp_center();
    }

    /// `_set_obj_xyz(pos)`: the first free joint after the arm (qpos 9..12), at rest.
    pub fn set_obj_xyz(&mut self, pos: [f64; 3]) -> Result<()> {
        let mut qpos = self.physics.qpos().to_vec();
        let mut qvel = self.physics.qvel().to_vec();
        qpos[9..12].copy_from_slice(&pos);
        qvel[9..15].fill(0.0);
        self.physics.set_state(&qpos, &qvel)
    }

    /// `self.model.site(name).pos = pos`.
    pub fn set_model_site_pos(&mut self, name: &str, pos: [f64; 3]) -> Result<()> {
        let id = self.physics.id(Kind::Site, name)?;
        self.physics.model_mut().site_pos_mut()[id] = pos;
        Ok(())
    }

    /// `self.model.body(name).pos = pos`.
    pub fn set_model_body_pos(&mut self, name: &str, pos: [f64; 3]) -> Result<()> {
        let id = self.physics.id(Kind::Body, name)?;
        self.physics.model_mut().body_pos_mut()[id] = pos;
        Ok(())
    }

    /// `data.body(name).xquat` (MuJoCo order w, x, y, z).
    pub fn body_xquat(&self, name: &str) -> Result<[f64; 4]> {
        Ok(self.physics.body_xquat(self.physics.id(Kind::Body, name)?))
    }

    /// `touching_object(geom)`: both finger pads push on the geom (positive contact force).
    pub fn touching_object(&self, geom: usize) -> bool {
        let (mut left, mut right) = (0.0, 0.0);
        for (g1, g2, efc) in self.physics.contacts() {
            if efc < 0 || (g1 != geom && g2 != geom) {
                continue;
            }
            let f = self.physics.efc_force(efc as usize);
            if g1 == self.ids.leftpad_geom || g2 == self.ids.leftpad_geom {
                left += f;
            }
            if g1 == self.ids.rightpad_geom || g2 == self.ids.rightpad_geom {
                right += f;
            }
        }
        left > 0.0 && right > 0.0
    }

    /// `_get_curr_obs_combined_no_goal()`.
    fn curr_obs(&self, task: &dyn SawyerTask) -> [f64; 18] {
        let mut out = [0.0; 18];
        out[..3].copy_from_slice(&self.endeff_pos());
        let r = self.physics.body_xpos(self.ids.right_claw);
        let l = self.physics.body_xpos(self.ids.left_claw);
        let d = ((r[0] - l[0]).powi(2) + (r[1] - l[1]).powi(2) + (r[2] - l[2]).powi(2)).sqrt();
        out[3] = (d / 0.1).clamp(0.0, 1.0);
        let pos = task.pos_objects(self);
        let quat = task.quat_objects(self);
        let mut k = 4;
        for (p, q) in pos.chunks(3).zip(quat.chunks(4)) {
            for v in p.iter().chain(q) {
                if k < 18 {
                    out[k] = *v;
                }
                k += 1;
            }
        }
        out
    }

    /// `_get_obs()` (frame stacked, goal visible as in MT benchmarks); `clip`: clipped to the
    /// observation space, as `step` returns it (`reset` returns it unclipped).
    fn obs(&mut self, task: &dyn SawyerTask, clip: bool) -> [f64; OBS_DIM] {
        let curr = self.curr_obs(task);
        let mut obs = [0.0; OBS_DIM];
        obs[..18].copy_from_slice(&curr);
        obs[18..36].copy_from_slice(&self.prev_obs);
        obs[36..].copy_from_slice(&self.target_pos);
        self.prev_obs = curr;
        if !clip {
            return obs;
        }
        let def = task.def();
        for base in [0, 18] {
            for a in 0..3 {
                obs[base + a] = obs[base + a].clamp(HAND_LOW[a], HAND_HIGH[a]);
            }
            obs[base + 3] = obs[base + 3].clamp(-1.0, 1.0);
        }
        for a in 0..3 {
            obs[36 + a] = obs[36 + a].clamp(def.goal_low[a], def.goal_high[a]);
        }
        obs
    }
}

/// A MetaWorld task ready to run: LeRobot's `MetaworldEnv` over `SawyerXYZEnv`.
pub struct SawyerEnv {
    core: SawyerCore,
    task: Box<dyn SawyerTask>,
    info: TaskInfo,
    obs: [f64; OBS_DIM],
    path_length: usize,
}

impl SawyerEnv {
    /// Loads `task`'s MJCF from the unpacked package and applies the constructor's settings
    /// (mocap welds, LeRobot's `corner2` position). By name: `SawyerEnv::new` (`super::tasks`).
    pub fn with_task(task: Box<dyn SawyerTask>) -> Result<Self> {
        let def = task.def().clone();
        let dir = assets::metaworld_dir()?;
        let mut physics = Physics::from_xml(dir.join("assets").join(def.model))?;
        // SawyerMocapBase.reset_mocap_welds
        physics.set_weld_data(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 5.0]);
        physics.forward();
        let cam = physics.id(Kind::Camera, "corner2")?;
        physics.model_mut().cam_pos_mut()[cam] = CORNER2_POS;
        let core = SawyerCore::new(physics, &def)?;
        let info = TaskInfo {
            suite: "metaworld",
            name: def.name,
            instruction: def.instruction,
            horizon: def.max_path_length,
            action_dim: 4,
            state_dim: 4,
            camera: "corner2",
            robot_tag: "sawyer",
            fps: 80.0,
        };
        Ok(Self { core, task, info, obs: [0.0; OBS_DIM], path_length: 0 })
    }

    /// MetaWorld's flat 39-D observation of the current step.
    pub fn observation(&self) -> &[f64; OBS_DIM] {
        &self.obs
    }

    /// The simulation and reset state (read).
    pub fn core(&self) -> &SawyerCore {
        &self.core
    }

    /// The task (its constants and policy).
    pub fn task(&self) -> &dyn SawyerTask {
        self.task.as_ref()
    }

    /// Steps taken since the reset.
    pub fn path_length(&self) -> usize {
        self.path_length
    }

    /// `reset_model()` including `_reset_hand()`.
    fn reset_model(&mut self) -> Result<()> {
        self.core.reset_hand();
        self.task.reset_model(&mut self.core)?;
        self.obs = self.core.obs(self.task.as_ref(), false);
        Ok(())
    }

    /// `set_xyz_action` (numpy float32 arithmetic, as MetaWorld computes it), the gripper
    /// command, `FRAME_SKIP` physics steps, the target sites, `mj_forward`, the observation.
    fn apply(&mut self, action: &[f32; 4]) {
        let mut pos = self.core.physics.mocap_pos()[0];
        for a in 0..3 {
            let delta = action[a].clamp(-1.0, 1.0) * ACTION_SCALE;
            pos[a] = (pos[a] + delta as f64).clamp(self.core.mocap_low[a], self.core.mocap_high[a]);
        }
        self.core.physics.mocap_pos_mut()[0] = pos;
        self.core.physics.mocap_quat_mut()[0] = [1.0, 0.0, 1.0, 0.0];
        self.core.do_simulation([action[3] as f64, -(action[3] as f64)]);
        for (site, pos) in self.task.target_sites(&self.core) {
            if let Ok(id) = self.core.physics.id(Kind::Site, site) {
                self.core.physics.set_site_xpos(id, pos);
            }
        }
        self.core.physics.forward();
        self.obs = self.core.obs(self.task.as_ref(), true);
    }
}

impl Env for SawyerEnv {
    fn info(&self) -> &TaskInfo {
        &self.info
    }

    /// LeRobot's `reset(seed)`: `env.seed(seed)` then MetaWorld's `reset()`, which runs
    /// `reset_model()`, gymnasium's `mj_resetData` and `reset_model()` again (both draw from the
    /// generator, so the second draw decides the episode, as in Python).
    fn reset(&mut self, seed: u64) -> Result<()> {
        self.core.rng = NumpyRng::new(seed);
        self.path_length = 0;
        self.reset_model()?;
        self.core.physics.reset();
        self.reset_model()?;
        let curr: [f64; 18] = self.obs[..18].try_into().expect("18");
        self.core.prev_obs = curr;
        self.obs[18..36].copy_from_slice(&curr);
        Ok(())
    }

    fn step(&mut self, action: &[f32]) -> Result<StepInfo> {
        let action: [f32; 4] = action.try_into().map_err(|_| SimError::Input(format!("{}: action of {} values, expected 4", self.info.name, action.len())))?;
        if self.path_length >= self.info.horizon {
            return Err(SimError::Input(format!("{}: step {} past the horizon {}; reset first", self.info.name, self.path_length, self.info.horizon)));
        }
        self.apply(&action);
        self.path_length += 1;
        let success = self.task.success(&self.core, &self.obs, &action);
        Ok(StepInfo { success, truncated: self.path_length == self.info.horizon, reward: None })
    }

    fn state(&self) -> Vec<f32> {
        self.obs[..4].iter().map(|v| *v as f32).collect()
    }

    fn expert_action(&mut self) -> Result<Vec<f32>> {
        Ok(self.task.policy(&self.obs).to_vec())
    }

    fn physics(&mut self) -> &mut Physics {
        &mut self.core.physics
    }

    fn postprocess_image(&self, image: RgbImage) -> RgbImage {
        rotate_180(&image)
    }
}
