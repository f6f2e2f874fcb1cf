//! MetaWorld against the Python `metaworld` 3.1.1 package, fixtures written by
//! `fixtures/metaworld/python_reference.py` twice:
//! - `mujoco3.17.0`: the package's code on our MuJoCo (its weld reset patched to 3.17's layout):
//!   the port must agree exactly: reset observations, and after replaying the Python policy's
//!   float32 actions every success flag and every state (1e-9);
//! - `mujoco3.3.0`: the package as published on its pinned MuJoCo: drawn positions exact, states
//!   close, success flags on (nearly) every step the same.
//! And our ported scripted policy succeeds as often as the Python one over 50 seeds (2 points).

use starvla_sim::tasks::metaworld::SawyerEnv;
use starvla_sim::tasks::Env;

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
        worst_drawn = worst_drawn.max(max_abs(&got[4..6], &want[4..6]));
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
/// (open loop, so contact-rich tasks drift with the MuJoCo version).
fn check_replay(task: &str, mujoco: &str, exact: bool) {
    let fx = fixture(task, mujoco);
    let mut env = SawyerEnv::new(task).unwrap();
    for traj in fx["trajectories"].as_array().unwrap() {
        let seed = traj["seed"].as_u64().unwrap();
        env.reset(seed).unwrap();
        let every = traj["obs_every"].as_u64().unwrap() as usize;
        let flags: Vec<bool> = traj["success"].as_array().unwrap().iter().map(|b| b.as_bool().unwrap()).collect();
        let (mut disagree, mut worst) = (0usize, 0.0f64);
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
            if k % every == 0 {
                let want = floats(&traj["obs"][k / every]);
                let n = if exact { 39 } else { 7 };
                worst = worst.max(max_abs(&env.observation()[..n], &want[..n]));
            }
        }
        let first_py = flags.iter().position(|f| *f).map(|k| k + 1);
        println!(
            "{task} seed {seed} vs mujoco {mujoco}: first success step ours {first_ours:?} python {first_py:?}; flags disagree on {disagree}/{} steps; largest state difference {worst:.2e}",
            flags.len()
        );
        assert_eq!(first_ours.is_some(), first_py.is_some(), "{task} seed {seed}");
        if exact {
            assert_eq!(disagree, 0, "{task} seed {seed}: success flags disagree on {disagree} steps");
            assert!(worst <= 1e-9, "{task} seed {seed}: states differ by {worst:e}");
        } else {
            assert!(disagree * 100 <= flags.len(), "{task} seed {seed}: success flags disagree on {disagree} steps");
            assert!(worst <= 0.2, "{task} seed {seed}: states differ by {worst:e}");
        }
    }
}

/// Our ported policy over the 50 fixture seeds against the Python policy's rate.
fn check_policy(task: &str) {
    let fx = fixture(task, PUBLISHED);
    let same = fixture(task, SAME);
    let mut env = SawyerEnv::new(task).unwrap();
    let seeds = fx["seeds"].as_array().unwrap();
    let mut ok = 0;
    let mut steps = Vec::new();
    for rec in seeds {
        env.reset(rec["seed"].as_u64().unwrap()).unwrap();
        for k in 0..env.info().horizon {
            let a = env.expert_action().unwrap();
            if env.step(&a).unwrap().success {
                ok += 1;
                steps.push(k + 1);
                break;
            }
        }
    }
    let ours = ok as f64 / seeds.len() as f64;
    let python = fx["policy_success_rate"].as_f64().unwrap();
    let python_same = same["policy_success_rate"].as_f64().unwrap();
    let mean_steps = steps.iter().sum::<usize>() as f64 / steps.len().max(1) as f64;
    println!(
        "{task}: scripted policy success ours {ours:.2}, python {python:.2} (mujoco 3.3.0) / {python_same:.2} (3.17.0) over {} seeds (mean {mean_steps:.0} steps)",
        seeds.len()
    );
    assert!((ours - python).abs() <= 0.02 + 1e-12, "{task}: policy success {ours} vs Python {python}");
    // Same physics: the very same episodes succeed.
    for (rec, s) in seeds.iter().zip(same["seeds"].as_array().unwrap()) {
        assert_eq!(rec["seed"], s["seed"]);
    }
    assert_eq!(ours, python_same, "{task}: policy success {ours} vs Python on MuJoCo 3.17.0 {python_same}");
}

macro_rules! task_tests {
    ($($module:ident => $task:literal),* $(,)?) => {$(
        mod $module {
            #[test]
            fn reset_equals_python_on_same_mujoco() { super::check_resets($task, super::SAME, 1e-12) }
            #[test]
            fn reset_matches_published_python() { super::check_resets($task, super::PUBLISHED, 1e-3) }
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
    drawer_close => "drawer-close-v3",
    button_press_topdown => "button-press-topdown-v3",
}
