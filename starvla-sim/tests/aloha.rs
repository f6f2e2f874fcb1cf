//! ALOHA (gym-aloha 0.1.5) against the Python package, fixtures written by
//! `fixtures/aloha/gym_aloha_reference.py` (gym-aloha on dm_control and its pinned MuJoCo 3.8.1):
//! - seeded object poses equal `sample_box_pose` / `sample_insertion_pose` bit for bit (numpy's
//!   `RandomState`), and a reset puts the scene in exactly gym-aloha's reset qpos;
//! - on every recorded state of gym-aloha's episodes (the ACT expert's joint replays, and a
//!   variant that puts the cube back on the table) our contact reward equals gym-aloha's
//!   `get_reward`, and the states cover every reward level 0..=4 of both tasks;
//! - replaying gym-aloha's recorded joint actions reaches reward 4 here too, and our expert's own
//!   joint trajectory stays close to the Python reference's;
//! - our expert succeeds on a few seeds (the full count is measured with
//!   `starvla-sim expert-check`, see the crate docs).

use starvla_sim::rng::RandomState;
use starvla_sim::tasks::Env;
use starvla_sim::tasks::aloha::{AlohaEnv, AlohaTask, MAX_REWARD, sampling};

fn fixture() -> serde_json::Value {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/aloha/gym_aloha_reference.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"))).unwrap()
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn env_name(task: &str) -> &'static str {
    match task {
        "transfer_cube" => "AlohaTransferCube-v0",
        "insertion" => "AlohaInsertion-v0",
        other => panic!("fixture task {other}"),
    }
}

#[test]
fn seeded_poses_match_numpy_random_state() {
    let fx = fixture();
    for case in fx["sampling"].as_array().unwrap() {
        let seed = case["seed"].as_u64().unwrap() as u32;
        let mut rng = RandomState::new(seed);
        let got: Vec<f64> = (0..5).map(|_| rng.next_f64()).collect();
        assert_eq!(got, floats(&case["random_sample"]), "random_sample, seed {seed}");
        assert_eq!(sampling::sample_box_pose(seed).to_vec(), floats(&case["box"]), "box, seed {seed}");
        let (peg, socket) = sampling::sample_insertion_pose(seed);
        assert_eq!(peg.to_vec(), floats(&case["peg"]), "peg, seed {seed}");
        assert_eq!(socket.to_vec(), floats(&case["socket"]), "socket, seed {seed}");
        for (p, (lo, hi)) in sampling::BOX_LOW.iter().zip(sampling::BOX_HIGH).enumerate() {
            let v = sampling::sample_box_pose(seed)[p];
            assert!(v >= *lo && v <= hi, "box[{p}] = {v} outside [{lo}, {hi}]");
        }
    }
}

#[test]
fn reset_equals_gym_aloha_reset() {
    let fx = fixture();
    for ep in fx["episodes"].as_array().unwrap() {
        let (task, seed) = (ep["task"].as_str().unwrap(), ep["seed"].as_u64().unwrap());
        let mut env = AlohaEnv::new(env_name(task)).unwrap();
        env.reset(seed).unwrap();
        assert_eq!(env.physics().qpos().to_vec(), floats(&ep["reset_qpos"]), "{task} seed {seed}");
        assert_eq!(env.reward(), 0);
    }
}

#[test]
fn reward_agrees_with_gym_aloha_on_recorded_states() {
    let fx = fixture();
    let mut levels = [[false; 5]; 2];
    let (mut agree, mut total) = (0, 0);
    let mut mismatches = Vec::new();
    for ep in fx["episodes"].as_array().unwrap() {
        let task = ep["task"].as_str().unwrap();
        let mut env = AlohaEnv::new(env_name(task)).unwrap();
        let k = (env.def().task == AlohaTask::Insertion) as usize;
        for st in ep["states"].as_array().unwrap() {
            let want = st["reward"].as_u64().unwrap() as u32;
            env.physics().set_state(&floats(&st["qpos"]), &floats(&st["qvel"])).unwrap();
            let got = env.reward_of_current_state();
            levels[k][want as usize] = true;
            total += 1;
            if got == want {
                agree += 1;
            } else {
                mismatches.push(format!("{task} {} seed {} t {}: {got} vs {want}", ep["variant"], ep["seed"], st["t"]));
            }
        }
    }
    println!("reward agreement: {agree} / {total} recorded states");
    assert_eq!(levels, [[true; 5]; 2], "the fixture's states reach every reward level of both tasks");
    assert!(mismatches.is_empty(), "{} of {total} differ: {mismatches:?}", mismatches.len());
}

#[test]
fn replaying_gym_aloha_actions_succeeds_and_our_expert_plans_the_same_trajectory() {
    let fx = fixture();
    for ep in fx["episodes"].as_array().unwrap() {
        if ep["variant"] != "expert" {
            continue;
        }
        let (task, seed) = (ep["task"].as_str().unwrap(), ep["seed"].as_u64().unwrap());
        let python_max = *ep["rewards"].as_array().unwrap().iter().map(|r| r.as_u64().unwrap()).collect::<Vec<_>>().iter().max().unwrap();
        let actions: Vec<Vec<f64>> = ep["actions"].as_array().unwrap().iter().map(floats).collect();
        let mut env = AlohaEnv::new(env_name(task)).unwrap();
        env.reset(seed).unwrap();
        let mut best = 0;
        for a in &actions {
            let a: Vec<f32> = a.iter().map(|v| *v as f32).collect();
            let info = env.step(&a).unwrap();
            // The step reports gym-aloha's staged reward (an evaluation's `max_reward`).
            assert_eq!(info.reward, Some(env.reward() as f64));
            best = best.max(env.reward());
        }
        assert_eq!(python_max, MAX_REWARD as u64, "{task} seed {seed}: the Python reference expert succeeds");
        assert_eq!(best, MAX_REWARD, "{task} seed {seed}: gym-aloha's joint actions replayed here");
        // our plan (MuJoCo 3.17) against the Python reference's (MuJoCo 3.8.1)
        let plan = env.expert_plan().unwrap();
        let worst =
            plan.joint_actions[..actions.len()].iter().zip(&actions).flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs())).fold(0.0f64, f64::max);
        println!("{task} seed {seed}: expert joint trajectory max |ours - python| = {worst:.2e}");
        assert!(worst < 0.05, "{task} seed {seed}: expert trajectories differ by {worst}");
    }
}

/// One expert episode without rendering: success and the step it came at.
fn expert_episode(env: &mut AlohaEnv, seed: u64) -> Option<usize> {
    env.reset(seed).unwrap();
    for t in 0..env.info().horizon {
        let a = env.expert_action().unwrap();
        if env.step(&a).unwrap().success {
            return Some(t + 1);
        }
    }
    None
}

#[test]
fn expert_succeeds_on_the_first_seeds() {
    for name in ["AlohaTransferCube-v0", "AlohaInsertion-v0"] {
        let mut env = AlohaEnv::new(name).unwrap();
        for seed in 0..3 {
            let step = expert_episode(&mut env, seed);
            println!("{name} seed {seed}: success at {step:?}");
            assert!(step.is_some(), "{name} seed {seed}: the expert did not reach reward 4");
        }
    }
}

/// With the meeting point jittered the expert still succeeds, its joint trajectory differs from
/// the unjittered one after the pick, and a task without a handover refuses the option.
#[test]
fn jittered_handover_still_succeeds() {
    use starvla_sim::tasks::Env;
    let mut env = AlohaEnv::new("AlohaTransferCube-v0").unwrap();
    env.reset(0).unwrap();
    let plain = env.expert_plan().unwrap().joint_actions.clone();
    env.set_handover_jitter(0.02).unwrap();
    let jittered = env.expert_plan().unwrap().joint_actions.clone();
    let differs = |t: usize| plain[t].iter().zip(&jittered[t]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(differs(60) > 1e-3, "the left arm heads for the moved meeting point from the start");
    assert!(differs(250) > 1e-3, "both arms meet elsewhere");
    for seed in 0..3 {
        let step = expert_episode(&mut env, seed);
        assert!(step.is_some(), "seed {seed}: the jittered expert did not reach reward 4");
    }
    assert!(env.set_handover_jitter(0.5).is_err());
    let mut reach = starvla_sim::tasks::make("reach-v3").unwrap();
    assert!(reach.set_handover_jitter(0.0).is_ok());
    let err = reach.set_handover_jitter(0.02).unwrap_err().to_string();
    assert!(err.contains("reach-v3") && err.contains("handover"), "{err}");
}

#[test]
fn bad_inputs_are_named() {
    let mut env = AlohaEnv::new("insertion").unwrap();
    let err = env.reset(1 << 40).unwrap_err().to_string();
    assert!(err.contains("RandomState"), "{err}");
    env.reset(0).unwrap();
    let err = env.step(&[0.0; 7]).unwrap_err().to_string();
    assert!(err.contains("expected 14"), "{err}");
    let mut a = [0.0f32; 14];
    a[3] = f32::NAN;
    assert!(env.step(&a).unwrap_err().to_string().contains("action[3]"));
    assert!(starvla_sim::tasks::make("gym_aloha/AlohaTransferCube-v0").is_ok());
    assert!(starvla_sim::tasks::make("AlohaCube-v0").is_err());
}

/// Plays a fixed list of joint targets as one chunk per episode (the expert's plan, or the
/// initial pose held still).
struct FixedChunk(Vec<Vec<f32>>);

impl starvla_sim::policy::Controller for FixedChunk {
    fn describe(&self) -> serde_json::Value {
        serde_json::json!({"kind": "fixed chunk"})
    }
    fn reset(&mut self) {}
    fn predict(&mut self, _obs: &starvla_sim::policy::Observation) -> starvla_sim::Result<Vec<Vec<f32>>> {
        Ok(self.0.clone())
    }
}

/// An ALOHA evaluation reports how far each episode got (gym-aloha's staged reward, LeRobot's
/// `max_rewards` / `avg_max_reward`): the expert's plan reaches 4, holding the reset pose 0.
#[test]
fn an_aloha_evaluation_reports_each_episodes_max_reward() {
    let dir = tempfile::tempdir().unwrap();
    let name = "AlohaTransferCube-v0";
    let mut env = AlohaEnv::new(name).unwrap();
    env.reset(3).unwrap();
    let hold = env.state();
    let plan: Vec<Vec<f32>> = env.expert_plan().unwrap().joint_actions.iter().map(|a| a.iter().map(|v| *v as f32).collect()).collect();
    for (policy, want, steps) in [(FixedChunk(plan), 4.0, None), (FixedChunk(vec![hold; 8]), 0.0, Some(16))] {
        let out = dir.path().join(format!("eval-{want}"));
        let cfg = starvla_sim::eval::EvalConfig {
            task: name.into(),
            episodes: 1,
            first_seed: 3,
            size: 32,
            videos: 0,
            ensemble: false,
            execute: None,
            out: out.clone(),
            checkpoint: None,
            max_steps: steps,
        };
        let mut policy = policy;
        let r = starvla_sim::eval::evaluate(&cfg, &mut policy).unwrap();
        assert_eq!(r.successes, usize::from(want == 4.0), "{:?}", r.episodes);
        let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
        assert_eq!(json["episodes"][0]["max_reward"].as_f64(), Some(want), "{json}");
        assert_eq!(json["avg_max_reward"].as_f64(), Some(want), "{json}");
    }
}
