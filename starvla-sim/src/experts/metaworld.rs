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
    [(p * (to[0] - from[0])) as f32, (p * (to[1] - from[1])) as f32, (p * (to[2] - from[2])) as f32, grab as f32]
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
    let grab = if norm2(pos_curr, puck) > 0.02 || (pos_curr[2] - puck[2]).abs() > 0.10 { 0.0 } else { 0.6 };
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
    let desired = if norm2(pos_curr, pos_button) > 0.04 { add(pos_button, [0.0, 0.0, 0.1]) } else { pos_button };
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
    let grab = if norm2(pos_curr, pos_peg) > 0.04 || (pos_curr[2] - pos_peg[2]).abs() > 0.15 { -1.0 } else { 0.6 };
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

/// `SawyerReachWallV3Policy`: over the wall when the hand is in front of it.
pub fn reach_wall(o: &Obs) -> [f32; 4] {
    let h = hand(o);
    let g = goal(o);
    let to = if (-0.1..=0.3).contains(&h[0]) && (0.60..=0.80).contains(&h[1]) && h[2] < 0.25 { add(g, [0.0, 0.0, 1.0]) } else { g };
    action(h, to, 5.0, 0.0)
}

/// `SawyerPushWallV3Policy`: as push, but around the wall.
pub fn push_wall(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_obj = add(obj(o), [-0.005, 0.0, 0.0]);
    let (x, y) = (pos_obj[0], pos_obj[1]);
    let desired = if norm2(pos_curr, pos_obj) > 0.02 {
        add(pos_obj, [0.0, 0.0, 0.2])
    } else if (pos_curr[2] - pos_obj[2]).abs() > 0.04 {
        add(pos_obj, [0.0, 0.0, 0.03])
    } else if (-0.1..=0.3).contains(&x) && (0.65..=0.75).contains(&y) {
        // the wall is between the puck and the goal
        add(pos_curr, [-1.0, 0.0, 0.0])
    } else if ((-0.15 < x && x < 0.05) || (0.15 < x && x < 0.35)) && (0.695..=0.755).contains(&y) {
        add(pos_curr, [0.0, 1.0, 0.0])
    } else {
        goal(o)
    };
    let o_pos = obj(o);
    let grab = if norm2(pos_curr, o_pos) > 0.02 || (pos_curr[2] - o_pos[2]).abs() > 0.1 { 0.0 } else { 0.6 };
    action(pos_curr, desired, 10.0, grab)
}

/// `SawyerPickPlaceWallV3Policy`: lift above the wall, then to the goal.
pub fn pick_place_wall(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_puck = add(obj(o), [-0.005, 0.0, 0.0]);
    let pos_goal = goal(o);
    let over_wall = (-0.15..=0.35).contains(&pos_curr[0]) && (0.60..=0.80).contains(&pos_curr[1]);
    let desired = if norm2(pos_curr, pos_puck) > 0.015 {
        add(pos_puck, [0.0, 0.0, 0.1])
    } else if (pos_curr[2] - pos_puck[2]).abs() > 0.04 && pos_puck[2] < 0.03 {
        add(pos_puck, [0.0, 0.0, 0.03])
    } else if over_wall && pos_curr[2] < 0.25 {
        add(pos_curr, [0.0, 0.0, 1.0])
    } else if over_wall && pos_curr[2] < 0.35 {
        [pos_goal[0], pos_goal[1], pos_curr[2]]
    } else if (pos_curr[2] - pos_goal[2]).abs() > 0.01 {
        [pos_curr[0], pos_curr[1], pos_goal[2]]
    } else {
        pos_goal
    };
    let puck = obj(o);
    let grab = if norm2(pos_curr, puck) > 0.015 || (pos_curr[2] - puck[2]).abs() > 0.1 { 0.0 } else { 0.9 };
    action(pos_curr, desired, 10.0, grab)
}

/// numpy's `isclose(a, b, atol)` (rtol 1e-5).
fn isclose(a: f64, b: f64, atol: f64) -> bool {
    (a - b).abs() <= atol + 1e-5 * b.abs()
}

/// `SawyerButtonPressV3Policy`: line up in x and z, then push forward in y.
pub fn button_press(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let mut pos_button = add(obj(o), [0.0, 0.0, -0.07]);
    if !(isclose(pos_curr[0], pos_button[0], 0.02) && isclose(pos_curr[2], pos_button[2], 0.02)) {
        pos_button[1] = pos_curr[1] - 0.1;
    } else {
        pos_button[1] += 0.02;
    }
    action(pos_curr, pos_button, 25.0, 0.0)
}

/// `SawyerButtonPressWallV3Policy`: over the wall with the gripper closed, then press with it
/// open.
pub fn button_press_wall(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_button = add(obj(o), [0.0, 0.0, 0.04]);
    let off_x = (pos_curr[0] - pos_button[0]).abs() > 0.02;
    let far_y = pos_button[1] - pos_curr[1] > 0.09;
    let off_z = (pos_curr[2] - pos_button[2]).abs() > 0.02;
    let desired = if off_x {
        [pos_button[0], pos_curr[1], 0.3]
    } else if far_y {
        [pos_button[0], pos_button[1], 0.3]
    } else if off_z {
        add(pos_button, [0.0, -0.05, 0.0])
    } else {
        add(pos_button, [0.0, -0.02, 0.0])
    };
    let grab = if off_x || far_y || off_z { 1.0 } else { -1.0 };
    action(pos_curr, desired, 15.0, grab)
}

/// `SawyerButtonPressTopdownWallV3Policy`.
pub fn button_press_topdown_wall(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_button = add(obj(o), [0.0, -0.06, 0.0]);
    let desired = if norm2(pos_curr, pos_button) > 0.04 { add(pos_button, [0.0, 0.0, 0.1]) } else { pos_button };
    action(pos_curr, desired, 25.0, -1.0)
}

/// `SawyerDoorCloseV3Policy` (like door-open, the Python shifts the observed handle in place).
pub fn door_close(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_door = add(obj(o), [0.05, 0.12, 0.1]);
    let desired = if pos_curr[0] > pos_door[0] {
        if pos_curr[2] < pos_door[2] + 0.2 { [pos_curr[0], pos_curr[1], pos_door[2] + 0.25] } else { [pos_door[0] - 0.02, pos_door[1], pos_curr[2]] }
    } else if (pos_curr[2] - pos_door[2]).abs() > 0.04 {
        add(pos_door, [-0.02, 0.0, 0.0])
    } else {
        goal(o)
    };
    action(pos_curr, desired, 25.0, 1.0)
}

/// `SawyerHandlePressV3Policy` (`offset_y` -0.02) and `SawyerHandlePressSideV3Policy` (0, gripper
/// closed): above the handle, then straight down.
fn handle_press_with(o: &Obs, offset_y: f64, grab: f64) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_button = add(obj(o), [0.0, offset_y, 0.0]);
    let desired = if norm2(pos_curr, pos_button) > 0.02 { add(pos_button, [0.0, 0.0, 0.2]) } else { add(pos_button, [0.0, 0.0, -0.5]) };
    action(pos_curr, desired, 25.0, grab)
}

/// `SawyerHandlePressV3Policy`.
pub fn handle_press(o: &Obs) -> [f32; 4] {
    handle_press_with(o, -0.02, -1.0)
}

/// `SawyerHandlePressSideV3Policy`.
pub fn handle_press_side(o: &Obs) -> [f32; 4] {
    handle_press_with(o, 0.0, 1.0)
}

/// `SawyerHandlePullV3Policy`. Its middle branch returns the scalar `pos_handle[2]`, which numpy
/// broadcasts: all three axes move toward that height value (kept as the package does it).
pub fn handle_pull(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_handle = add(obj(o), [0.0, -0.04, 0.0]);
    let desired = if norm2(pos_curr, pos_handle) > 0.02 {
        pos_handle
    } else if (pos_curr[2] - pos_handle[2]).abs() > 0.02 {
        [pos_handle[2]; 3]
    } else {
        add(pos_handle, [0.0, 0.0, 0.1])
    };
    action(pos_curr, desired, 25.0, 1.0)
}

/// `SawyerHandlePullSideV3Policy`.
pub fn handle_pull_side(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_handle = obj(o);
    let far_xy = norm2(pos_curr, pos_handle) > 0.04;
    let desired = if far_xy {
        add(pos_handle, [0.0, 0.0, 0.1])
    } else if (pos_curr[2] - pos_handle[2]).abs() > 0.03 {
        pos_handle
    } else {
        add(pos_handle, [0.0, 0.0, 1.0])
    };
    let grab = if far_xy || (pos_curr[2] - pos_handle[2]).abs() > 0.04 { 0.0 } else { 0.6 };
    action(pos_curr, desired, 25.0, grab)
}

/// `SawyerPlateSlideV3Policy`: behind the plate, then toward the goal's x at y 0.9.
pub fn plate_slide(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_puck = add(obj(o), [0.0, -0.055, 0.03]);
    let desired = if norm2(pos_curr, pos_puck) > 0.03 {
        add(pos_puck, [0.0, 0.0, 0.1])
    } else if (pos_curr[2] - pos_puck[2]).abs() > 0.04 {
        pos_puck
    } else {
        [o[36], 0.9, pos_puck[2]]
    };
    action(pos_curr, desired, 10.0, -1.0)
}

/// `SawyerPlateSlideSideV3Policy`.
pub fn plate_slide_side(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_puck = add(obj(o), [0.07, 0.0, -0.005]);
    let desired = if norm2(pos_curr, pos_puck) > 0.04 {
        add(pos_puck, [0.0, 0.0, 0.1])
    } else if (pos_curr[2] - pos_puck[2]).abs() > 0.04 {
        pos_puck
    } else if pos_curr[0] > -0.2 {
        [pos_curr[0] - 0.1, 0.6, pos_curr[2]]
    } else {
        add(pos_puck, [-0.1, 0.0, 0.0])
    };
    action(pos_curr, desired, 25.0, 1.0)
}

/// `SawyerPlateSlideBackV3Policy`.
pub fn plate_slide_back(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_puck = add(obj(o), [0.0, -0.065, 0.025]);
    let desired = if norm2(pos_curr, pos_puck) > 0.01 {
        add(pos_puck, [0.0, 0.0, 0.1])
    } else if (pos_curr[2] - pos_puck[2]).abs() > 0.04 {
        pos_puck
    } else if pos_curr[1] > 0.7 {
        add(pos_curr, [0.0, -0.1, 0.0])
    } else if pos_curr[1] > 0.6 {
        [0.15, 0.55, pos_curr[2]]
    } else {
        [pos_curr[0] - 0.1, 0.55, pos_curr[2]]
    };
    action(pos_curr, desired, 10.0, -1.0)
}

/// `SawyerPlateSlideBackSideV3Policy`.
pub fn plate_slide_back_side(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_puck = add(obj(o), [0.023, 0.0, 0.025]);
    let desired = if norm2(pos_curr, pos_puck) > 0.01 {
        add(pos_puck, [0.0, 0.0, 0.07])
    } else if (pos_curr[2] - pos_puck[2]).abs() > 0.04 {
        pos_puck
    } else {
        [pos_curr[0] + 0.1, 0.6, pos_curr[2]]
    };
    action(pos_curr, desired, 10.0, 1.0)
}

/// `SawyerFaucetOpenV3Policy` (`side` +1: push toward +x) and `SawyerFaucetCloseV3Policy`
/// (`side` -1): above the handle end, down onto it, then sweep it round.
fn faucet(o: &Obs, side: f64) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_faucet = add(obj(o), [-0.04 * side, 0.0, 0.03]);
    let desired = if norm2(pos_curr, pos_faucet) > 0.04 {
        add(pos_faucet, [0.0, 0.0, 0.1])
    } else if (pos_curr[2] - pos_faucet[2]).abs() > 0.04 {
        pos_faucet
    } else {
        add(pos_faucet, [0.1 * side, 0.05, 0.0])
    };
    action(pos_curr, desired, 25.0, 1.0)
}

/// `SawyerFaucetOpenV3Policy`.
pub fn faucet_open(o: &Obs) -> [f32; 4] {
    faucet(o, 1.0)
}

/// `SawyerFaucetCloseV3Policy`.
pub fn faucet_close(o: &Obs) -> [f32; 4] {
    faucet(o, -1.0)
}

/// `SawyerCoffeeButtonV3Policy`: line up in x and z, then push forward in y.
pub fn coffee_button(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_button = add(obj(o), [0.0, 0.0, -0.07]);
    let xz = ((pos_curr[0] - pos_button[0]).powi(2) + (pos_curr[2] - pos_button[2]).powi(2)).sqrt();
    let desired = if xz > 0.02 { [pos_button[0], pos_curr[1], pos_button[2]] } else { add(pos_button, [0.0, 0.2, 0.0]) };
    action(pos_curr, desired, 10.0, -1.0)
}

/// `SawyerLeverPullV3Policy`: under the lever end, then lift it.
pub fn lever_pull(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_lever = add(obj(o), [0.0, -0.055, 0.0]);
    let desired = if norm2(pos_curr, pos_lever) > 0.02 {
        add(pos_lever, [0.0, 0.0, -0.1])
    } else if (pos_curr[2] - pos_lever[2]).abs() > 0.02 {
        pos_lever
    } else {
        add(pos_lever, [0.0, 0.08, 0.02])
    };
    action(pos_curr, desired, 25.0, 1.0)
}

/// `SawyerDialTurnV3Policy`.
pub fn dial_turn(o: &Obs) -> [f32; 4] {
    let hand_pos = hand(o);
    let dial_pos = add(obj(o), [0.05, 0.02, 0.09]);
    let desired = if norm2(hand_pos, dial_pos) > 0.02 {
        [dial_pos[0], dial_pos[1], 0.2]
    } else if (hand_pos[2] - dial_pos[2]).abs() > 0.02 {
        dial_pos
    } else {
        add(dial_pos, [-0.05, 0.005, 0.0])
    };
    action(hand_pos, desired, 10.0, 1.0)
}

/// `SawyerPushBackV3Policy`.
pub fn push_back(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_puck = obj(o);
    let desired = if norm2(pos_curr, pos_puck) > 0.04 {
        add(pos_puck, [0.0, 0.0, 0.3])
    } else if (pos_curr[2] - pos_puck[2]).abs() > 0.055 {
        pos_puck
    } else {
        add(goal(o), [0.0, 0.0, pos_curr[2]])
    };
    let grab = if norm2(pos_curr, pos_puck) > 0.04 || (pos_curr[2] - pos_puck[2]).abs() > 0.05 { 0.0 } else { 0.9 };
    action(pos_curr, desired, 10.0, grab)
}

/// `SawyerSweepV3Policy`: grab the cube while left of x 0.2, then carry it past the table edge.
pub fn sweep(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let cube = obj(o);
    let pos_cube = add(cube, [0.0, 0.0, 0.015]);
    let mut desired = add(goal(o), [0.0, 0.0, 0.1]);
    if pos_curr[0] < 0.2 {
        if norm2(pos_curr, pos_cube) > 0.04 {
            desired = add(pos_cube, [0.0, 0.0, 0.3]);
        } else if (pos_curr[2] - pos_cube[2]).abs() > 0.04 {
            desired = pos_cube;
        }
    }
    let grab = if norm2(pos_curr, cube) > 0.04 || (pos_curr[2] - cube[2]).abs() > 0.15 {
        -1.0
    } else if cube[0] < 0.4 {
        0.7
    } else {
        -1.0
    };
    action(pos_curr, desired, 25.0, grab)
}

/// `SawyerSweepIntoV3Policy`.
pub fn sweep_into(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let cube = obj(o);
    let pos_cube = add(cube, [-0.005, 0.0, 0.01]);
    let desired = if norm2(pos_curr, pos_cube) > 0.04 {
        add(pos_cube, [0.0, 0.0, 0.3])
    } else if (pos_curr[2] - pos_cube[2]).abs() > 0.04 {
        pos_cube
    } else {
        goal(o)
    };
    let grab = if norm2(pos_curr, cube) > 0.04 || (pos_curr[2] - cube[2]).abs() > 0.15 { -1.0 } else { 0.7 };
    action(pos_curr, desired, 25.0, grab)
}

/// `SawyerSoccerV3Policy`: push the ball from the side that steers it toward the goal.
pub fn soccer(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_ball = add(obj(o), [0.0, 0.0, 0.03]);
    let pos_goal = goal(o);
    let desired_z = if norm2(pos_curr, pos_ball) < 0.02 { 0.1 } else { 0.03 };
    let offset = 0.03;
    let mut push = if pos_ball[0] - pos_goal[0] < -0.05 {
        add(pos_ball, [-offset, 0.0, 0.0])
    } else if pos_ball[0] - pos_goal[0] > 0.05 {
        add(pos_ball, [offset, 0.0, 0.0])
    } else {
        add(pos_ball, [0.0, -offset, 0.0])
    };
    push[2] = desired_z;
    let desired = if norm3(pos_curr, push) > 0.01 { push } else { pos_ball };
    action(pos_curr, desired, 25.0, 1.0)
}

/// `SawyerDoorLockV3Policy`: back off and up, then down onto the lock and push it round.
pub fn door_lock(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_lock = add(obj(o), [-0.02, -0.02, 0.0]);
    let desired = if norm2(pos_curr, pos_lock) > 0.02 {
        if pos_curr[2] < 0.25 { add(pos_curr, [0.0, -0.1, 0.1]) } else { add(pos_lock, [0.0, 0.0, 0.3]) }
    } else if (pos_curr[2] - pos_lock[2]).abs() > 0.02 {
        pos_lock
    } else {
        add(pos_lock, [-0.1, 0.0, -0.1])
    };
    action(pos_curr, desired, 25.0, -1.0)
}

/// `SawyerDoorUnlockV3Policy`.
pub fn door_unlock(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_lock = add(obj(o), [-0.04, -0.02, -0.03]);
    let desired = if norm2(pos_curr, pos_lock) > 0.02 {
        if pos_curr[2] > 0.15 { add(pos_curr, [0.0, -0.1, -0.1]) } else { pos_lock }
    } else {
        add(pos_lock, [0.1, 0.0, 0.01])
    };
    action(pos_curr, desired, 25.0, 1.0)
}

/// `SawyerHandInsertV3Policy`.
pub fn hand_insert(o: &Obs) -> [f32; 4] {
    let hand_pos = hand(o);
    let obj_pos = obj(o);
    let goal_pos = goal(o);
    let desired = if norm2(hand_pos, obj_pos) > 0.02 {
        add(obj_pos, [0.0, 0.0, 0.1])
    } else if (hand_pos[2] - obj_pos[2]).abs() > 0.05 {
        add(obj_pos, [0.0, 0.0, 0.03])
    } else if norm2(hand_pos, goal_pos) > 0.04 {
        [goal_pos[0], goal_pos[1], hand_pos[2]]
    } else {
        goal_pos
    };
    let grab = if norm2(hand_pos, obj_pos) > 0.02 || (hand_pos[2] - obj_pos[2]).abs() > 0.1 { 0.0 } else { 0.65 };
    action(hand_pos, desired, 10.0, grab)
}

/// `SawyerCoffeePushV3Policy`: grab the mug and carry it to the goal at 10 cm height.
pub fn coffee_push(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_mug = add(obj(o), [0.01, 0.0, 0.05]);
    let desired = if norm2(pos_curr, pos_mug) > 0.06 {
        add(pos_mug, [0.0, 0.0, 0.2])
    } else if (pos_curr[2] - pos_mug[2]).abs() > 0.02 {
        pos_mug
    } else {
        [o[36], o[37], 0.1]
    };
    let grab = if norm2(pos_curr, pos_mug) > 0.06 || (pos_curr[2] - pos_mug[2]).abs() > 0.1 { -1.0 } else { 0.5 };
    action(pos_curr, desired, 10.0, grab)
}

/// `SawyerCoffeePullV3Policy` (its grab test uses a different mug offset than its motion).
pub fn coffee_pull(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_mug = add(obj(o), [-0.005, 0.0, 0.05]);
    let desired = if norm2(pos_curr, pos_mug) > 0.06 {
        add(pos_mug, [0.0, 0.0, 0.15])
    } else if (pos_curr[2] - pos_mug[2]).abs() > 0.02 {
        pos_mug
    } else {
        goal(o)
    };
    let grab_mug = add(obj(o), [0.01, 0.0, 0.05]);
    let grab = if norm2(pos_curr, grab_mug) > 0.06 || (pos_curr[2] - grab_mug[2]).abs() > 0.1 { -1.0 } else { 0.7 };
    action(pos_curr, desired, 10.0, grab)
}

/// `SawyerPickOutOfHoleV3Policy`.
pub fn pick_out_of_hole(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_puck = add(obj(o), [0.0, 0.0, 0.02]);
    let pos_goal = goal(o);
    let desired = if norm2(pos_curr, pos_puck) > 0.02 {
        add(pos_puck, [0.0, 0.0, 0.15])
    } else if (pos_curr[2] - pos_puck[2]).abs() > 0.01 {
        pos_puck
    } else if (pos_curr[2] - pos_goal[2]).abs() > 0.04 {
        [pos_curr[0], pos_curr[1], pos_goal[2]]
    } else {
        pos_goal
    };
    let grab = if norm2(pos_curr, pos_puck) > 0.02 || (pos_curr[2] - pos_puck[2]).abs() > 0.15 { 0.0 } else { 0.1 };
    action(pos_curr, desired, 25.0, grab)
}

/// `SawyerShelfPlaceV3Policy`: grab the block, line up with the shelf in x, lift, push onto it.
pub fn shelf_place(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let block = obj(o);
    let pos_block = add(block, [-0.005, 0.0, 0.015]);
    let shelf_x = o[36];
    let desired = if norm2(pos_curr, pos_block) > 0.04 {
        add(pos_block, [0.0, 0.0, 0.3])
    } else if (pos_curr[2] - pos_block[2]).abs() > 0.04 {
        pos_block
    } else if (pos_curr[0] - shelf_x).abs() > 0.02 {
        [shelf_x, pos_curr[1], 0.3]
    } else if pos_curr[2] < 0.30 {
        add(pos_curr, [0.0, 0.0, 0.30])
    } else {
        add(pos_curr, [0.0, 0.05, 0.0])
    };
    let grab = if norm2(pos_curr, block) > 0.04 || (pos_curr[2] - block[2]).abs() > 0.15 { -1.0 } else { 0.7 };
    action(pos_curr, desired, 25.0, grab)
}

/// `SawyerHammerV3Policy`: grab the handle, then swing the head to a fixed point by the nail.
pub fn hammer(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_puck = add(obj(o), [-0.04, 0.0, -0.01]);
    let pos_goal = add([0.24, 0.71, 0.11], [-0.19, 0.0, 0.05]);
    let xz = ((pos_curr[0] - pos_goal[0]).powi(2) + (pos_curr[2] - pos_goal[2]).powi(2)).sqrt();
    let desired = if norm2(pos_curr, pos_puck) > 0.04 {
        add(pos_puck, [0.0, 0.0, 0.1])
    } else if (pos_curr[2] - pos_puck[2]).abs() > 0.05 && pos_puck[2] < 0.03 {
        add(pos_puck, [0.0, 0.0, 0.03])
    } else if xz > 0.02 {
        [pos_goal[0], pos_curr[1], pos_goal[2]]
    } else {
        pos_goal
    };
    let grab = if norm2(pos_curr, pos_puck) > 0.04 || (pos_curr[2] - pos_puck[2]).abs() > 0.1 { 0.0 } else { 0.8 };
    action(pos_curr, desired, 10.0, grab)
}

/// `SawyerBoxCloseV3Policy`: grab the lid's handle, lift to 15 cm, carry it over the box.
pub fn box_close(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_lid = add(obj(o), [0.0, 0.0, 0.02]);
    let pos_box = add([o[36], o[37], 0.15], [0.0, 0.0, 0.0]);
    let desired = if norm2(pos_curr, pos_lid) > 0.01 {
        [pos_lid[0], pos_lid[1], 0.2]
    } else if (pos_curr[2] - pos_lid[2]).abs() > 0.05 {
        pos_lid
    } else if (pos_curr[2] - pos_box[2]).abs() > 0.04 {
        [pos_curr[0], pos_curr[1], pos_box[2]]
    } else {
        pos_box
    };
    let grab = if norm2(pos_curr, pos_lid) > 0.01 || (pos_curr[2] - pos_lid[2]).abs() > 0.13 { 0.5 } else { 1.0 };
    action(pos_curr, desired, 25.0, grab)
}

/// `SawyerPegUnplugSideV3Policy`: grab the plug at 15 cm height and pull it out in +x.
pub fn peg_unplug_side(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_peg = add(obj(o), [-0.02, 0.0, 0.035]);
    let desired = if norm2(pos_curr, pos_peg) > 0.04 {
        add(pos_peg, [0.0, 0.0, 0.2])
    } else if (pos_curr[2] - 0.15).abs() > 0.02 {
        [pos_peg[0], pos_peg[1], 0.15]
    } else {
        add(pos_curr, [0.01, 0.0, 0.0])
    };
    let grab = if norm2(pos_curr, pos_peg) > 0.04 || (pos_curr[2] - pos_peg[2]).abs() > 0.15 { -1.0 } else { 0.1 };
    action(pos_curr, desired, 25.0, grab)
}

/// `SawyerBinPickingV3Policy`: the cube's y clamped to the bin, grab, lift, over the goal bin.
pub fn bin_picking(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let mut pos_cube = add(obj(o), [0.0, 0.0, 0.03]);
    let pos_bin = [0.12, 0.7, 0.02];
    // Python's max(0.675, min(y, 0.725))
    let y = if pos_cube[1] < 0.725 { pos_cube[1] } else { 0.725 };
    pos_cube[1] = if 0.675 < y { y } else { 0.675 };
    let desired = if norm2(pos_curr, pos_cube) > 0.02 {
        add(pos_cube, [0.0, 0.0, 0.15])
    } else if (pos_curr[2] - pos_cube[2]).abs() > 0.01 {
        pos_cube
    } else if norm2(pos_curr, pos_bin) > 0.02 {
        if pos_curr[2] < 0.15 { add(pos_curr, [0.0, 0.0, 0.1]) } else { [pos_bin[0], pos_bin[1], 0.18] }
    } else {
        pos_bin
    };
    let grab = if norm2(pos_curr, pos_cube) > 0.02 || (pos_curr[2] - pos_cube[2]).abs() > 0.02 { -1.0 } else { 0.6 };
    action(pos_curr, desired, 25.0, grab)
}

/// `SawyerStickPushV3Policy` (`push`) and `SawyerStickPullV3Policy`: grab the stick, bring its
/// end to the thermos, then carry both to the goal. The two differ in offsets and gain.
fn stick(o: &Obs, push: bool) -> [f32; 4] {
    let hand_pos = hand(o);
    let (stick_off, thermos_off, goal_off, p) =
        if push { ([0.015, 0.0, 0.03], [0.0; 3], [0.0, 0.0, 0.132], 10.0) } else { ([-0.015, 0.0, 0.03], [-0.015, 0.0, 0.03], [-0.05, 0.0, 0.0], 25.0) };
    let stick_pos = add(obj(o), stick_off);
    let raw_thermos = [o[11], o[12], o[13]];
    let thermos_pos = if push { raw_thermos } else { add(raw_thermos, thermos_off) };
    let goal_pos = add(goal(o), goal_off);
    let desired = if (stick_pos[0] - thermos_pos[0]).abs() > 0.04 {
        if norm2(hand_pos, stick_pos) > 0.02 {
            add(stick_pos, [0.0, 0.0, 0.1])
        } else if (hand_pos[2] - stick_pos[2]).abs() > 0.02 {
            stick_pos
        } else if (stick_pos[1] - thermos_pos[1]).abs() > 0.02 {
            [stick_pos[0], thermos_pos[1], stick_pos[2]]
        } else if (stick_pos[2] - thermos_pos[2]).abs() > 0.02 {
            [stick_pos[0], thermos_pos[1], thermos_pos[2]]
        } else {
            thermos_pos
        }
    } else {
        goal_pos
    };
    let grab = if norm2(hand_pos, stick_pos) > 0.02 || (hand_pos[2] - stick_pos[2]).abs() > 0.1 { -1.0 } else { 0.7 };
    action(hand_pos, desired, p, grab)
}

/// `SawyerStickPushV3Policy`.
pub fn stick_push(o: &Obs) -> [f32; 4] {
    stick(o, true)
}

/// `SawyerStickPullV3Policy`.
pub fn stick_pull(o: &Obs) -> [f32; 4] {
    stick(o, false)
}

/// `SawyerAssemblyV3Policy`: grab the wrench, carry it over the peg, lower it on.
pub fn assembly(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_wrench = add(obj(o), [-0.02, 0.0, 0.0]);
    let pos_peg = add(goal(o), [0.12, 0.0, 0.14]);
    let desired = if norm2(pos_curr, pos_wrench) > 0.02 {
        add(pos_wrench, [0.0, 0.0, 0.1])
    } else if norm2(pos_curr, pos_peg) <= 0.02 {
        add(pos_peg, [0.0, 0.0, -0.2])
    } else if (pos_curr[2] - pos_wrench[2]).abs() > 0.05 {
        add(pos_wrench, [0.0, 0.0, 0.03])
    } else if (pos_curr[2] - pos_peg[2]).abs() > 0.04 {
        [pos_curr[0], pos_curr[1], pos_peg[2]]
    } else {
        pos_peg
    };
    let grab = if norm2(pos_curr, pos_wrench) > 0.02 || (pos_curr[2] - pos_wrench[2]).abs() > 0.12 { 0.0 } else { 0.6 };
    action(pos_curr, desired, 10.0, grab)
}

/// `SawyerDisassembleV3Policy`: grab the wrench and lift it off the peg.
pub fn disassemble(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let pos_wrench = add(obj(o), [-0.02, 0.0, 0.01]);
    let desired = if norm2(pos_curr, pos_wrench) > 0.02 {
        add(pos_wrench, [0.0, 0.0, 0.1])
    } else if (pos_curr[2] - pos_wrench[2]).abs() > 0.03 {
        pos_wrench
    } else {
        add(pos_curr, [0.0, 0.0, 0.1])
    };
    let grab = if norm2(pos_curr, pos_wrench) > 0.02 || (pos_curr[2] - pos_wrench[2]).abs() > 0.07 { 0.0 } else { 0.8 };
    action(pos_curr, desired, 10.0, grab)
}

/// `SawyerBasketballV3Policy`: grab the ball, lift it to the hoop's height, carry it over the
/// hoop (x from the observed goal; y the middle of the basket's range).
pub fn basketball(o: &Obs) -> [f32; 4] {
    let pos_curr = hand(o);
    let ball = obj(o);
    let pos_ball = add(ball, [0.0, 0.0, 0.01]);
    let pos_hoop = [o[36], 0.875, 0.35];
    let desired = if norm2(pos_curr, pos_ball) > 0.04 {
        add(pos_ball, [0.0, 0.0, 0.3])
    } else if (pos_curr[2] - pos_ball[2]).abs() > 0.025 {
        pos_ball
    } else if (pos_ball[2] - pos_hoop[2]).abs() > 0.025 {
        [pos_curr[0], pos_curr[1], pos_hoop[2]]
    } else {
        pos_hoop
    };
    let grab = if norm2(pos_curr, ball) > 0.04 || (pos_curr[2] - ball[2]).abs() > 0.15 { -1.0 } else { 0.6 };
    action(pos_curr, desired, 25.0, grab)
}
