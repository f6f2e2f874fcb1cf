//! ACT's scripted experts for the ALOHA tasks (`scripted_policy.py` of tonyzhaozh/act:
//! `PickAndTransferPolicy`, `InsertionPolicy`) and its recording recipe (`record_sim_episodes.py`).
//!
//! The policy fixes end-effector waypoints for both arms at the first step from the initial
//! object poses and then runs open loop, interpolating position, quaternion (element-wise, as
//! ACT; MuJoCo normalises mocap quaternions) and gripper linearly between waypoints. It drives the
//! mocap welds of the end-effector scene; the joint positions that scene goes through, with each
//! gripper replaced by its commanded (normalised) control, are the joint-position actions that
//! the joint scene then replays. [`plan`] does all of it for one seed.
//!
//! One change to the package's end-effector scene, needed on MuJoCo 3: the mocap welds'
//! impedance is raised from `solimp="0.25 0.25 0.001"` to [`WELD_SOLIMP`]. With the scene's weld
//! the grippers cannot overcome the arms' joint `frictionloss` (30-60), lag 1.5-2 cm behind the
//! mocap targets and push the objects instead of grasping them: the expert then fails on nearly
//! every seed, as reported for ACT on MuJoCo 3 (tonyzhaozh/act issues #37, #45; ACT pins MuJoCo
//! 2.3). The joint-position scene a policy is evaluated in is the package's, unchanged.
//!
//! One option beyond ACT: [`Variation::meet_jitter`] moves the meeting point of both arms by a
//! per-seed offset, so the demonstrations show the receiving arm going to wherever the other arm
//! holds the object rather than to one fixed point. Off (0) by default: ACT's trajectories
//! exactly. (Measured on transfer cube it did not raise a cloned policy's success; the policies'
//! handover failures came from demonstrations cut at the first touch, see `demo`'s full horizon.)

use crate::error::{Result, SimError};
use crate::rng::NumpyRng;
use crate::tasks::aloha::bimanual::{Bimanual, GRIPPER_CLOSE, normalize_gripper, unnormalize_gripper};
use crate::tasks::aloha::task::AlohaTask;

/// The mocap poses `initialize_robots` sets (the gripper links at `START_ARM_POSE`).
const INIT_LEFT_XYZ: [f64; 3] = [-0.31718881, 0.5, 0.29525084];
const INIT_RIGHT_XYZ: [f64; 3] = [0.31718881, 0.49999888, 0.29525084];
const IDENTITY: [f64; 4] = [1.0, 0.0, 0.0, 0.0];
/// Impedance of the mocap welds in the planning scene (dmin, dmax, width, midpoint, power).
pub const WELD_SOLIMP: [f64; 5] = [0.9, 0.95, 0.001, 0.5, 2.0];

/// How the expert departs from ACT's script (the default departs in nothing).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Variation {
    /// Half-width in metres of the uniform per-axis offset added to the meeting point of both
    /// arms, drawn per seed from `default_rng(seed)` (independent of the object poses, which
    /// gym-aloha draws from `RandomState(seed)`).
    pub meet_jitter: f64,
}

impl Variation {
    /// Checks the values: the jitter is finite, non-negative and at most 5 cm (beyond that the
    /// arms leave the region their grasps were scripted for).
    pub fn validated(self) -> Result<Self> {
        if !self.meet_jitter.is_finite() || !(0.0..=0.05).contains(&self.meet_jitter) {
            return Err(SimError::Input(format!("handover jitter {} m: expected a value in [0, 0.05]", self.meet_jitter)));
        }
        Ok(self)
    }

    /// The meeting-point offset for `seed` (zero without jitter).
    pub fn meet_offset(&self, seed: u32) -> [f64; 3] {
        if self.meet_jitter == 0.0 {
            return [0.0; 3];
        }
        let j = self.meet_jitter;
        let v = NumpyRng::new(seed as u64).uniform(&[-j, -j, -j], &[j, j, j]);
        [v[0], v[1], v[2]]
    }
}

/// One expert episode planned for a seed.
#[derive(Debug, Clone)]
pub struct Plan {
    pub seed: u32,
    /// The departure from ACT's script it was planned with.
    pub variation: Variation,
    /// Joint-position action of each step (`horizon + 1` entries: ACT's trajectory includes the
    /// reset state).
    pub joint_actions: Vec<[f64; 14]>,
    /// The end-effector scene's reward after each of its steps.
    pub ee_rewards: Vec<u32>,
}

impl Plan {
    /// Best reward the end-effector rollout reached.
    pub fn ee_max_reward(&self) -> u32 {
        self.ee_rewards.iter().copied().max().unwrap_or(0)
    }
}

/// A waypoint: reached at step `t`.
#[derive(Debug, Clone, Copy)]
struct Waypoint {
    t: usize,
    xyz: [f64; 3],
    quat: [f64; 4],
    gripper: f64,
}

fn wp(t: usize, xyz: [f64; 3], quat: [f64; 4], gripper: f64) -> Waypoint {
    Waypoint { t, xyz, quat, gripper }
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// pyquaternion's `Quaternion(axis=..., degrees=...)` for a unit axis: `[w, x, y, z]`.
fn axis_angle(axis: [f64; 3], degrees: f64) -> [f64; 4] {
    let half = degrees * std::f64::consts::PI / 180.0 / 2.0;
    let s = half.sin();
    [half.cos(), axis[0] * s, axis[1] * s, axis[2] * s]
}

/// Hamilton product `a * b` (pyquaternion's `__mul__`).
fn mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// `BasePolicy.interpolate` between the waypoints around step `t`.
fn interpolate(wps: &[Waypoint], t: usize) -> ([f64; 3], [f64; 4], f64) {
    let i = wps.iter().rposition(|w| w.t <= t).unwrap_or(0).min(wps.len() - 2);
    let (c, n) = (&wps[i], &wps[i + 1]);
    let f = (t as f64 - c.t as f64) / (n.t as f64 - c.t as f64);
    let lerp = |a: f64, b: f64| a + (b - a) * f;
    (
        [lerp(c.xyz[0], n.xyz[0]), lerp(c.xyz[1], n.xyz[1]), lerp(c.xyz[2], n.xyz[2])],
        [lerp(c.quat[0], n.quat[0]), lerp(c.quat[1], n.quat[1]), lerp(c.quat[2], n.quat[2]), lerp(c.quat[3], n.quat[3])],
        lerp(c.gripper, n.gripper),
    )
}

/// `PickAndTransferPolicy.generate_trajectory`: the right arm picks the cube and brings it to the
/// meeting point, the left arm takes it there.
fn transfer_cube(box_xyz: [f64; 3], meet_offset: [f64; 3]) -> (Vec<Waypoint>, Vec<Waypoint>) {
    let pick = mul(IDENTITY, axis_angle([0.0, 1.0, 0.0], -60.0));
    let meet_left = axis_angle([1.0, 0.0, 0.0], 90.0);
    let meet = add([0.0, 0.5, 0.25], meet_offset);
    let left = vec![
        wp(0, INIT_LEFT_XYZ, IDENTITY, 0.0),
        wp(100, add(meet, [-0.1, 0.0, -0.02]), meet_left, 1.0),
        wp(260, add(meet, [0.02, 0.0, -0.02]), meet_left, 1.0),
        wp(310, add(meet, [0.02, 0.0, -0.02]), meet_left, 0.0),
        wp(360, add(meet, [-0.1, 0.0, -0.02]), IDENTITY, 0.0),
        wp(400, add(meet, [-0.1, 0.0, -0.02]), IDENTITY, 0.0),
    ];
    let right = vec![
        wp(0, INIT_RIGHT_XYZ, IDENTITY, 0.0),
        wp(90, add(box_xyz, [0.0, 0.0, 0.08]), pick, 1.0),
        wp(130, add(box_xyz, [0.0, 0.0, -0.015]), pick, 1.0),
        wp(170, add(box_xyz, [0.0, 0.0, -0.015]), pick, 0.0),
        wp(200, add(meet, [0.05, 0.0, 0.0]), pick, 0.0),
        wp(220, meet, pick, 0.0),
        wp(310, meet, pick, 1.0),
        wp(360, add(meet, [0.1, 0.0, 0.0]), pick, 1.0),
        wp(400, add(meet, [0.1, 0.0, 0.0]), pick, 1.0),
    ];
    (left, right)
}

/// `InsertionPolicy.generate_trajectory`: the left arm picks the socket, the right arm the peg,
/// both meet and the peg slides in.
fn insertion(peg_xyz: [f64; 3], socket_xyz: [f64; 3], meet_offset: [f64; 3]) -> (Vec<Waypoint>, Vec<Waypoint>) {
    let pick_right = mul(IDENTITY, axis_angle([0.0, 1.0, 0.0], -60.0));
    let pick_left = mul(IDENTITY, axis_angle([0.0, 1.0, 0.0], 60.0));
    let meet = add([0.0, 0.5, 0.15], meet_offset);
    let lift_right = 0.00715;
    let left = vec![
        wp(0, INIT_LEFT_XYZ, IDENTITY, 0.0),
        wp(120, add(socket_xyz, [0.0, 0.0, 0.08]), pick_left, 1.0),
        wp(170, add(socket_xyz, [0.0, 0.0, -0.03]), pick_left, 1.0),
        wp(220, add(socket_xyz, [0.0, 0.0, -0.03]), pick_left, 0.0),
        wp(285, add(meet, [-0.1, 0.0, 0.0]), pick_left, 0.0),
        wp(340, add(meet, [-0.05, 0.0, 0.0]), pick_left, 0.0),
        wp(400, add(meet, [-0.05, 0.0, 0.0]), pick_left, 0.0),
    ];
    let right = vec![
        wp(0, INIT_RIGHT_XYZ, IDENTITY, 0.0),
        wp(120, add(peg_xyz, [0.0, 0.0, 0.08]), pick_right, 1.0),
        wp(170, add(peg_xyz, [0.0, 0.0, -0.03]), pick_right, 1.0),
        wp(220, add(peg_xyz, [0.0, 0.0, -0.03]), pick_right, 0.0),
        wp(285, add(meet, [0.1, 0.0, lift_right]), pick_right, 0.0),
        wp(340, add(meet, [0.05, 0.0, lift_right]), pick_right, 0.0),
        wp(400, add(meet, [0.05, 0.0, lift_right]), pick_right, 0.0),
    ];
    (left, right)
}

/// The joint-position action ACT records for the end-effector scene's current state: its
/// `agent_pos` with each gripper replaced by the normalised gripper control.
fn joint_action(ee: &Bimanual) -> [f64; 14] {
    let mut a = ee.agent_pos();
    let ctrl = ee.physics.ctrl();
    a[6] = normalize_gripper(ctrl[0]);
    a[13] = normalize_gripper(ctrl[2]);
    a
}

/// Plans the expert episode of `task` for `seed`: resets the end-effector scene `ee` as
/// `initialize_robots` + gym-aloha's sampled object poses, runs the waypoint policy `horizon`
/// steps, and returns the recorded joint trajectory. `variation` departs from ACT's script.
pub fn plan(task: AlohaTask, ee: &mut Bimanual, seed: u32, horizon: usize, variation: Variation) -> Result<Plan> {
    let meet_offset = variation.validated()?.meet_offset(seed);
    let objects = task.sample(seed);
    ee.physics.set_equality_solimp(WELD_SOLIMP);
    let closed = [GRIPPER_CLOSE, -GRIPPER_CLOSE, GRIPPER_CLOSE, -GRIPPER_CLOSE];
    ee.reset(&objects, &closed, |p| {
        p.mocap_pos_mut()[0] = INIT_LEFT_XYZ;
        p.mocap_quat_mut()[0] = IDENTITY;
        p.mocap_pos_mut()[1] = INIT_RIGHT_XYZ;
        p.mocap_quat_mut()[1] = IDENTITY;
    })?;
    // `generate_trajectory(ts_first)` reads the objects from the first observation
    let state = ee.object_qpos().to_vec();
    let (left, right) = match task {
        AlohaTask::TransferCube => transfer_cube([state[0], state[1], state[2]], meet_offset),
        AlohaTask::Insertion => insertion([state[0], state[1], state[2]], [state[7], state[8], state[9]], meet_offset),
    };
    let mut joint_actions = vec![joint_action(ee)];
    let mut ee_rewards = Vec::with_capacity(horizon);
    for t in 0..horizon {
        let (lx, lq, lg) = interpolate(&left, t);
        let (rx, rq, rg) = interpolate(&right, t);
        let p = &mut ee.physics;
        p.mocap_pos_mut()[0] = lx;
        p.mocap_quat_mut()[0] = lq;
        p.mocap_pos_mut()[1] = rx;
        p.mocap_quat_mut()[1] = rq;
        let (gl, gr) = (unnormalize_gripper(lg), unnormalize_gripper(rg));
        p.ctrl_mut().copy_from_slice(&[gl, -gl, gr, -gr]);
        ee.step();
        ee_rewards.push(ee.reward());
        joint_actions.push(joint_action(ee));
    }
    Ok(Plan { seed, variation, joint_actions, ee_rewards })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_hits_waypoints_and_midpoints() {
        let wps = [wp(0, [0.0; 3], IDENTITY, 0.0), wp(10, [1.0, 2.0, 3.0], [0.0, 1.0, 0.0, 0.0], 1.0), wp(20, [1.0, 2.0, 3.0], IDENTITY, 1.0)];
        let (x, q, g) = interpolate(&wps, 5);
        assert_eq!((x, q, g), ([0.5, 1.0, 1.5], [0.5, 0.5, 0.0, 0.0], 0.5));
        assert_eq!(interpolate(&wps, 10).0, [1.0, 2.0, 3.0]);
        assert_eq!(interpolate(&wps, 19).2, 1.0);
    }

    #[test]
    fn meet_jitter_is_per_seed_bounded_and_off_by_default() {
        assert_eq!(Variation::default().meet_offset(3), [0.0; 3]);
        let v = Variation { meet_jitter: 0.02 };
        let (a, b) = (v.meet_offset(3), v.meet_offset(4));
        assert_eq!(a, v.meet_offset(3), "same seed, same offset");
        assert_ne!(a, b);
        assert!(a.iter().chain(&b).all(|x| x.abs() <= 0.02 && *x != 0.0), "{a:?} {b:?}");
        // both arms' meeting waypoints move by the offset
        let (l0, r0) = transfer_cube([0.1, 0.5, 0.02], [0.0; 3]);
        let (l1, r1) = transfer_cube([0.1, 0.5, 0.02], a);
        for (w0, w1) in l0.iter().zip(&l1).skip(1).chain(r0.iter().zip(&r1).skip(4)) {
            for ((x1, x0), ak) in w1.xyz.iter().zip(&w0.xyz).zip(&a) {
                assert!((x1 - x0 - ak).abs() < 1e-15);
            }
        }
        assert!(Variation { meet_jitter: -0.01 }.validated().is_err());
        assert!(Variation { meet_jitter: f64::NAN }.validated().is_err());
        assert!(Variation { meet_jitter: 0.2 }.validated().is_err());
    }

    #[test]
    fn pick_quaternion_is_a_60_degree_turn_about_y() {
        let q = mul(IDENTITY, axis_angle([0.0, 1.0, 0.0], -60.0));
        assert!((q[0] - 0.75f64.sqrt()).abs() < 1e-15 && (q[2] + 0.5).abs() < 1e-15 && q[1] == 0.0 && q[3] == 0.0, "{q:?}");
    }
}
