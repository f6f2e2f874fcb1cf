//! MetaWorld's scripted policies (`metaworld/policies/sawyer_*_v3_policy.py`), line for line:
//! each reads the flat 39-D observation and returns `[dx, dy, dz, grab]` as float32 (`Action`
//! stores a float32 array).

use crate::tasks::metaworld::OBS_DIM;

type Obs = [f64; OBS_DIM];
type V3 = [f64; 3];

fn hand(o: &Obs) -> V3 {
    [o[0], o[1], o[2]]
}
fn obj(o: &Obs) -> V3 {
    [o[4], o[5], o[6]]
}
fn goal(o: &Obs) -> V3 {
    [o[36], o[37], o[38]]
}
fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn norm2(a: V3, b: V3) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}
fn norm3(a: V3, b: V3) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// `policy.move(from, to, p)` and the float32 action array.
fn action(from: V3, to: V3, p: f64, grab: f64) -> [f32; 4] {
    [
        (p * (to[0] - from[0])) as f32,
        (p * (to[1] - from[1])) as f32,
        (p * (to[2] - from[2])) as f32,
        grab as f32,
    ]
}

/// `SawyerReachV3Policy`.
pub fn reach(o: &Obs) -> [f32; 4] {
    action(hand(o), goal(o), 5.0, 0.0)
}

/// `SawyerPushV3Policy`.
pub fn push(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_puck = add(obj(o), [-0.005, 0.0, 0.0]);
    let desired = if norm2(pos_curr, pos_puck) > 0.02 {
        add(pos_puck, [0.0, 0.0, 0.2])
    } else if (pos_curr[2] - pos_puck[2]).abs() > 0.04 {
        add(pos_puck, [0.0, 0.0, 0.03])
    } else {
        goal(o)
    };
    let puck = obj(o);
    let grab = if norm2(pos_curr, puck) > 0.02 || (pos_curr[2] - puck[2]).abs() > 0.10 {
        0.0
    } else {
        0.6
    };
    action(pos_curr, desired, 10.0, grab)
}

/// `SawyerPickPlaceV3Policy`.
pub fn pick_place(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_puck = add(obj(o), [-0.005, 0.0, 0.0]);
    let gripper_separation = o[3];
    let desired = if norm2(pos_curr, pos_puck) > 0.02 {
        add(pos_puck, [0.0, 0.0, 0.1])
    } else if (pos_curr[2] - pos_puck[2]).abs() > 0.05 && pos_puck[2] < 0.04 {
        add(pos_puck, [0.0, 0.0, 0.03])
    } else if gripper_separation > 0.73 {
        pos_curr
    } else {
        goal(o)
    };
    let grab = if norm3(pos_curr, obj(o)) < 0.07 { 1.0 } else { 0.0 };
    action(pos_curr, desired, 10.0, grab)
}

/// `SawyerDrawerCloseV3Policy`.
pub fn drawer_close(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_drwr = add(obj(o), [0.0, 0.0, -0.02]);
    let desired = if pos_curr[1] > pos_drwr[1] {
        if pos_curr[2] < pos_drwr[2] + 0.23 {
            // rise up quickly
            [pos_curr[0], pos_curr[1], pos_drwr[2] + 0.5]
        } else {
            // front edge of the handle, staying high
            add(pos_drwr, [0.0, -0.075, 0.23])
        }
    } else if (pos_curr[2] - pos_drwr[2]).abs() > 0.04 {
        add(pos_drwr, [0.0, -0.075, 0.0])
    } else {
        pos_drwr
    };
    action(pos_curr, desired, 25.0, 1.0)
}

/// `SawyerButtonPressTopdownV3Policy`.
pub fn button_press_topdown(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_button = obj(o);
    let desired = if norm2(pos_curr, pos_button) > 0.04 {
        add(pos_button, [0.0, 0.0, 0.1])
    } else {
        pos_button
    };
    action(pos_curr, desired, 25.0, 1.0)
}

/// `SawyerDoorOpenV3Policy` (the Python policy shifts the observed handle x by -5 cm in place).
pub fn door_open(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let mut pos_door = obj(o);
    pos_door[0] -= 0.05;
    let desired = if norm2(pos_curr, pos_door) > 0.12 {
        // align the end effector's z axis with the handle's
        add(pos_door, [0.06, 0.02, 0.2])
    } else if (pos_curr[2] - pos_door[2]).abs() > 0.04 {
        // drop down on the front edge of the handle
        add(pos_door, [0.06, 0.02, 0.0])
    } else {
        // push from the front edge toward the handle's centroid
        pos_door
    };
    action(pos_curr, desired, 25.0, 1.0)
}

/// `SawyerDrawerOpenV3Policy` (its gain changes once the handle is hooked).
pub fn drawer_open(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_drwr = add(obj(o), [0.0, 0.0, -0.02]);
    let (to, p) = if norm2(pos_curr, pos_drwr) > 0.06 {
        (add(pos_drwr, [0.0, 0.0, 0.3]), 4.0)
    } else if (pos_curr[2] - pos_drwr[2]).abs() > 0.04 {
        (pos_drwr, 4.0)
    } else {
        // pull toward a point just behind the handle, harder
        (add(pos_drwr, [0.0, -0.06, 0.0]), 50.0)
    };
    // gripper kept open
    action(pos_curr, to, p, -1.0)
}

/// `SawyerPegInsertionSideV3Policy`.
pub fn peg_insert_side(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_peg = obj(o);
    // lowest hole x is -0.35 (overshooting does not matter), y from the goal, z fixed
    let pos_hole = [-0.35, goal(o)[1], 0.16];
    let yz = |a: V3, b: V3| ((a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
    let desired = if norm2(pos_curr, pos_peg) > 0.04 {
        add(pos_peg, [0.0, 0.0, 0.3])
    } else if (pos_curr[2] - pos_peg[2]).abs() > 0.025 {
        pos_peg
    } else if yz(pos_peg, pos_hole) > 0.03 {
        add(pos_hole, [0.4, 0.0, 0.0])
    } else {
        pos_hole
    };
    let grab = if norm2(pos_curr, pos_peg) > 0.04 || (pos_curr[2] - pos_peg[2]).abs() > 0.15 {
        -1.0
    } else {
        0.6
    };
    action(pos_curr, desired, 25.0, grab)
}

/// `SawyerWindowOpenV3Policy`.
pub fn window_open(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_wndw = add(obj(o), [-0.03, -0.03, -0.08]);
    let desired = if norm2(pos_curr, pos_wndw) > 0.04 {
        add(pos_wndw, [0.0, 0.0, 0.3])
    } else if (pos_curr[2] - pos_wndw[2]).abs() > 0.02 {
        pos_wndw
    } else {
        add(pos_wndw, [0.1, 0.0, 0.0])
    };
    action(pos_curr, desired, 25.0, 1.0)
}

/// `SawyerWindowCloseV3Policy`.
pub fn window_close(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_wndw = add(obj(o), [0.03, -0.03, -0.08]);
    let desired = if norm2(pos_curr, pos_wndw) > 0.04 {
        add(pos_wndw, [0.0, 0.0, 0.25])
    } else if (pos_curr[2] - pos_wndw[2]).abs() > 0.02 {
        pos_wndw
    } else {
        add(pos_wndw, [-0.1, 0.0, 0.0])
    };
    action(pos_curr, desired, 25.0, 1.0)
}
