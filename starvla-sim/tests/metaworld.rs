//! MetaWorld against the Python `metaworld` 3.1.1 package, fixtures written by
//! `fixtures/metaworld/python_reference.py` twice:
//! - `mujoco3.17.0`: the package's code on our MuJoCo (its weld reset patched to 3.17's layout):
//!   the port must agree exactly: reset observations, and after replaying the Python policy's
//!   float32 actions every success flag and every state (1e-9);
//! - `mujoco3.3.0`: the package as published on its pinned MuJoCo: drawn positions exact, states
//!   close, success flags on (nearly) every step the same; and where the package itself, replaying
//!   those 3.3.0 actions on MuJoCo 3.17.0 (`replay_of_published`), drifts from them after the first
//!   success (door-open, peg-insert-side: contact after the goal), our flags and states equal that
//!   replay exactly.
//!
//! And our ported scripted policy succeeds as often as the Python one over 50 seeds (2 points).

use starvla_sim::tasks::Env;
use starvla_sim::tasks::metaworld::SawyerEnv;

const SAME: &str = "3.17.0";
const PUBLISHED: &str = "3.3.0";

fn fixture(task: &str, mujoco: &str) -> serde_json::Value {
    let path = format!("{}/../fixtures/metaworld/python_{task}_mujoco{mujoco}.json", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"))).unwrap()
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn max_abs(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// Tasks whose observed object is not the drawn position but a part found by physics (the door's
/// handle geom on its hinge; the peg's grasp site, turned by the hand reset's contacts): only
/// the goal is compared as drawn.
/// Likewise door-close (the handle on the hinge), door-lock (the lock after the free settling
/// steps of its reset), box-close (the lid link, turned by the lid's settled orientation),
/// disassemble (the nut's handle site, likewise).
const OBJECT_FROM_PHYSICS: &[&str] = &["door-open-v3", "peg-insert-side-v3", "door-close-v3", "door-lock-v3", "box-close-v3", "disassemble-v3"];

/// How far the whole reset observation may be from the published package's (MuJoCo 3.3.0) where
/// objects settle during the 50-step hand reset (or the reset's own free steps) and so differ
/// with the MuJoCo version (measured, then rounded up; on 3.17.0 every task is exact): the mug's
/// orientation (coffee), the door and its lock, the handle box, the lid, the nut.
/// Every other task: 1e-3.
const PUBLISHED_RESET_TOL: &[(&str, f64)] = &[
    ("coffee-push-v3", 5e-2),
    ("coffee-pull-v3", 5e-2),
    ("door-close-v3", 3e-3),
    ("door-lock-v3", 3e-2),
    ("door-unlock-v3", 3e-2),
    ("handle-press-v3", 1e-2),
    ("handle-pull-v3", 1e-2),
    ("box-close-v3", 1e-2),
    ("disassemble-v3", 1e-1),
];

fn published_reset_tol(task: &str) -> f64 {
    PUBLISHED_RESET_TOL.iter().find(|(t, _)| *t == task).map_or(1e-3, |(_, tol)| *tol)
}

/// Resets: object xy and goal drawn exactly as Python's; the whole observation (hand and object
/// heights come from the 50-step hand reset, i.e. from physics) within `tol`.
fn check_resets(task: &str, mujoco: &str, tol: f64) {
    let fx = fixture(task, mujoco);
    let mut env = SawyerEnv::new(task).unwrap();
    let mut worst_drawn = 0.0f64;
    let mut worst_all = 0.0f64;
    for rec in fx["seeds"].as_array().unwrap() {
        let seed = rec["seed"].as_u64().unwrap();
        env.reset(seed).unwrap();
        let want = floats(&rec["reset_obs"]);
        let got = env.observation();
        // goal xy and puck xy come straight from the generator
        worst_drawn = worst_drawn.max(max_abs(&got[36..38], &want[36..38]));
        if !OBJECT_FROM_PHYSICS.contains(&task) {
            worst_drawn = worst_drawn.max(max_abs(&got[4..6], &want[4..6]));
        }
        worst_all = worst_all.max(max_abs(&got[..], &want[..]));
        // the drawn vector lies in the package's reset space
        let def = env.task().def();
        for (i, v) in env.core().last_rand_vec.iter().enumerate() {
            assert!(*v >= def.reset_low[i] && *v <= def.reset_high[i], "{task} seed {seed}: rand_vec[{i}] = {v}");
        }
    }
    println!("{task} vs mujoco {mujoco}: resets: drawn positions differ by {worst_drawn:e}, whole observation by {worst_all:e}");
    assert!(worst_drawn <= 1e-12, "{task}: drawn positions differ by {worst_drawn:e}");
    assert!(worst_all <= tol, "{task}: reset observations differ by {worst_all:e}");
}

/// Replays Python's actions. `exact`: every flag equal and the whole observation within 1e-9;
/// otherwise flags equal on 99% of the steps and hand, gripper and object positions within 0.2
/// (open loop, so contact-rich tasks drift with the MuJoCo version) unless the package itself on
/// MuJoCo 3.17.0 leaves that band around its 3.3.0 run replaying the same actions; and in
/// every case our flags equal that replay of the package on every step, our states within 1e-9.
fn check_replay(task: &str, mujoco: &str, exact: bool) {
    let fx = fixture(task, mujoco);
    let same = fixture(task, SAME);
    let mut env = SawyerEnv::new(task).unwrap();
    for (t, traj) in fx["trajectories"].as_array().unwrap().iter().enumerate() {
        let seed = traj["seed"].as_u64().unwrap();
        env.reset(seed).unwrap();
        let every = traj["obs_every"].as_u64().unwrap() as usize;
        let bools = |v: &serde_json::Value| -> Vec<bool> { v.as_array().unwrap().iter().map(|b| b.as_bool().unwrap()).collect() };
        let flags = bools(&traj["success"]);
        // The package's own replay of these actions on our MuJoCo (published fixtures only).
        let python_replay = (!exact).then(|| &same["replay_of_published"][t]);
        if let Some(r) = python_replay {
            assert_eq!(r["seed"].as_u64(), Some(seed), "{task}: replay_of_published is missing or out of order (regenerate the fixtures)");
        }
        let replay_flags = python_replay.map(|r| bools(&r["success"]));
        // Does the package itself, on our MuJoCo, leave the 1% / 0.2 band around its 3.3.0 run?
        let python_drifts = python_replay.is_some_and(|r| {
            let rf = replay_flags.as_ref().expect("with python_replay");
            let flips = rf.iter().zip(&flags).filter(|(a, b)| a != b).count();
            let states = r["obs"].as_array().unwrap().iter().zip(traj["obs"].as_array().unwrap());
            let drift = states.map(|(a, b)| max_abs(&floats(a)[..7], &floats(b)[..7])).fold(0.0, f64::max);
            flips * 100 > flags.len() || drift > 0.2
        });
        let (mut disagree, mut worst) = (0usize, 0.0f64);
        let (mut disagree_replay, mut worst_replay) = (0usize, 0.0f64);
        let mut first_ours = None;
        for (k, a) in traj["actions"].as_array().unwrap().iter().enumerate() {
            let a: Vec<f32> = floats(a).iter().map(|v| *v as f32).collect();
            let info = env.step(&a).unwrap();
            if info.success && first_ours.is_none() {
                first_ours = Some(k + 1);
            }
            if info.success != flags[k] {
                disagree += 1;
            }
            if let Some(rf) = &replay_flags {
                disagree_replay += (info.success != rf[k]) as usize;
            }
            if k % every == 0 {
                let want = floats(&traj["obs"][k / every]);
                let n = if exact { 39 } else { 7 };
                worst = worst.max(max_abs(&env.observation()[..n], &want[..n]));
                if let Some(r) = python_replay {
                    worst_replay = worst_replay.max(max_abs(&env.observation()[..], &floats(&r["obs"][k / every])));
                }
            }
        }
        let first_py = flags.iter().position(|f| *f).map(|k| k + 1);
        println!(
            "{task} seed {seed} vs mujoco {mujoco}: first success step ours {first_ours:?} python {first_py:?}; flags disagree on {disagree}/{} steps; largest state difference {worst:.2e}{}",
            flags.len(),
            if python_replay.is_some() {
                format!("; vs the package replaying these actions on 3.17.0: flags disagree on {disagree_replay}, states differ by {worst_replay:.2e}")
            } else {
                String::new()
            }
        );
        if exact || !python_drifts {
            assert_eq!(first_ours.is_some(), first_py.is_some(), "{task} seed {seed}");
        }
        if exact {
            assert_eq!(disagree, 0, "{task} seed {seed}: success flags disagree on {disagree} steps");
            assert!(worst <= 1e-9, "{task} seed {seed}: states differ by {worst:e}");
        } else {
            // The port replays exactly what the package replays on the same MuJoCo.
            assert_eq!(disagree_replay, 0, "{task} seed {seed}: success flags disagree with the package's own replay on {disagree_replay} steps");
            assert!(worst_replay <= 1e-9, "{task} seed {seed}: states differ from the package's own replay by {worst_replay:e}");
            if !python_drifts {
                assert!(disagree * 100 <= flags.len(), "{task} seed {seed}: success flags disagree on {disagree} steps");
                assert!(worst <= 0.2, "{task} seed {seed}: states differ by {worst:e}");
            }
        }
    }
}

/// Tasks whose Python policy succeeds on a different number of seeds on the published MuJoCo 3.3.0
/// than on 3.17.0 (the same package code; contact-rich, so open-loop physics differences flip
/// episodes): `(task, Python 3.3.0 rate - Python 3.17.0 rate)`. For these the port is held to
/// the 3.17.0 run (every seed), and the published rate only through this recorded gap.
const PUBLISHED_GAP: &[(&str, f64)] = &[
    ("peg-insert-side-v3", 0.10),
    ("push-back-v3", -0.06),
    ("hand-insert-v3", 0.08),
    ("shelf-place-v3", 0.14),
    ("box-close-v3", -0.10),
    ("peg-unplug-side-v3", -0.04),
    ("stick-pull-v3", -0.04),
];

/// Our ported policy over the 50 fixture seeds against the Python policy: on the same MuJoCo the
/// very same episodes succeed at the very same step; against the published package the rate is
/// within 2 points (or the recorded MuJoCo-version gap).
fn check_policy(task: &str) {
    let fx = fixture(task, PUBLISHED);
    let same = fixture(task, SAME);
    let mut env = SawyerEnv::new(task).unwrap();
    let seeds = same["seeds"].as_array().unwrap();
    let mut ok = 0;
    let mut steps = Vec::new();
    for rec in seeds {
        let seed = rec["seed"].as_u64().unwrap();
        env.reset(seed).unwrap();
        let mut first = None;
        for k in 0..env.info().horizon {
            let a = env.expert_action().unwrap();
            if env.step(&a).unwrap().success {
                first = Some(k as u64 + 1);
                break;
            }
        }
        assert_eq!(first, rec["success_step"].as_u64(), "{task} seed {seed}: first success step ours vs Python on MuJoCo 3.17.0");
        if let Some(k) = first {
            ok += 1;
            steps.push(k);
        }
    }
    let ours = ok as f64 / seeds.len() as f64;
    let python = fx["policy_success_rate"].as_f64().unwrap();
    let python_same = same["policy_success_rate"].as_f64().unwrap();
    let mean_steps = steps.iter().sum::<u64>() as f64 / steps.len().max(1) as f64;
    println!(
        "{task}: scripted policy success ours {ours:.2}, python {python:.2} (mujoco 3.3.0) / {python_same:.2} (3.17.0) over {} seeds (mean {mean_steps:.0} steps)",
        seeds.len()
    );
    for (rec, s) in seeds.iter().zip(fx["seeds"].as_array().unwrap()) {
        assert_eq!(rec["seed"], s["seed"]);
    }
    assert!((ours - python_same).abs() <= 0.02 + 1e-12, "{task}: policy success {ours} vs Python on MuJoCo 3.17.0 {python_same}");
    match PUBLISHED_GAP.iter().find(|(t, _)| *t == task) {
        Some((_, gap)) => assert!(
            (python - python_same - gap).abs() < 1e-9,
            "{task}: Python's rates on MuJoCo 3.3.0 / 3.17.0 ({python} / {python_same}) no longer differ by the recorded {gap}"
        ),
        None => assert!((ours - python).abs() <= 0.02 + 1e-12, "{task}: policy success {ours} vs published Python {python}"),
    }
}

macro_rules! task_tests {
    ($($module:ident => $task:literal),* $(,)?) => {$(
        mod $module {
            #[test]
            fn reset_equals_python_on_same_mujoco() { super::check_resets($task, super::SAME, 1e-12) }
            #[test]
            fn reset_matches_published_python() { super::check_resets($task, super::PUBLISHED, super::published_reset_tol($task)) }
            #[test]
            fn replay_equals_python_on_same_mujoco() { super::check_replay($task, super::SAME, true) }
            #[test]
            fn replay_matches_published_python() { super::check_replay($task, super::PUBLISHED, false) }
            #[test]
            fn scripted_policy_matches_python() { super::check_policy($task) }
        }
    )*};
}

task_tests! {
    reach => "reach-v3",
    push => "push-v3",
    pick_place => "pick-place-v3",
    door_open => "door-open-v3",
    drawer_open => "drawer-open-v3",
    drawer_close => "drawer-close-v3",
    button_press_topdown => "button-press-topdown-v3",
    peg_insert_side => "peg-insert-side-v3",
    window_open => "window-open-v3",
    window_close => "window-close-v3",
    // MT50 beyond MT10
    reach_wall => "reach-wall-v3",
    push_wall => "push-wall-v3",
    pick_place_wall => "pick-place-wall-v3",
    button_press => "button-press-v3",
    button_press_wall => "button-press-wall-v3",
    button_press_topdown_wall => "button-press-topdown-wall-v3",
    door_close => "door-close-v3",
    handle_press => "handle-press-v3",
    handle_press_side => "handle-press-side-v3",
    handle_pull => "handle-pull-v3",
    handle_pull_side => "handle-pull-side-v3",
    plate_slide => "plate-slide-v3",
    plate_slide_side => "plate-slide-side-v3",
    plate_slide_back => "plate-slide-back-v3",
    plate_slide_back_side => "plate-slide-back-side-v3",
    faucet_open => "faucet-open-v3",
    faucet_close => "faucet-close-v3",
    coffee_button => "coffee-button-v3",
    lever_pull => "lever-pull-v3",
    dial_turn => "dial-turn-v3",
    push_back => "push-back-v3",
    sweep => "sweep-v3",
    sweep_into => "sweep-into-v3",
    soccer => "soccer-v3",
    door_lock => "door-lock-v3",
    door_unlock => "door-unlock-v3",
    hand_insert => "hand-insert-v3",
    coffee_push => "coffee-push-v3",
    coffee_pull => "coffee-pull-v3",
    pick_out_of_hole => "pick-out-of-hole-v3",
    shelf_place => "shelf-place-v3",
    hammer => "hammer-v3",
    box_close => "box-close-v3",
    peg_unplug_side => "peg-unplug-side-v3",
    bin_picking => "bin-picking-v3",
    stick_push => "stick-push-v3",
    stick_pull => "stick-pull-v3",
    assembly => "assembly-v3",
    disassemble => "disassemble-v3",
    basketball => "basketball-v3",
}
