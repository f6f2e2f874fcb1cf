//! Demonstrations and evaluation end to end (small images, the short `reach-v3` task):
//! - the expert's episodes are written as a LeRobot v3.0 dataset that `starvla-data` reads back
//!   (frames, instruction, state, actions), and replaying the stored actions from the stored
//!   seeds succeeds again;
//! - the evaluation runner, driven by a policy that predicts those stored actions as chunks,
//!   counts every episode a success under chunked execution and under temporal ensembling, and
//!   writes results.json with its protocol and an mp4 of the first episode.

use std::collections::HashMap;

use starvla_data::LeRobotDataset;
use starvla_sim::Result;
use starvla_sim::demo::{DemoConfig, full_horizon_by_default, read_report, record};
use starvla_sim::eval::{EvalConfig, evaluate};
use starvla_sim::policy::{Controller, Observation};
use starvla_sim::tasks;

const TASK: &str = "reach-v3";
const SIZE: usize = 64;

/// Predicts the recorded actions of the episode being evaluated, `horizon` at a time.
struct ReplayPolicy {
    episodes: HashMap<u64, Vec<Vec<f32>>>,
    order: Vec<u64>,
    current: usize,
    step: usize,
    horizon: usize,
    ensemble: bool,
}

impl Controller for ReplayPolicy {
    fn describe(&self) -> serde_json::Value {
        serde_json::json!({"kind": "replay of recorded demonstrations"})
    }
    fn reset(&mut self) {
        if self.step > 0 || self.current > 0 {
            self.current += 1;
        }
        self.step = 0;
    }
    fn predict(&mut self, obs: &Observation) -> Result<Vec<Vec<f32>>> {
        assert_eq!(obs.instruction, "Reach a goal position");
        assert_eq!(obs.image.width(), SIZE);
        assert_eq!(obs.state.len(), 4);
        let actions = &self.episodes[&self.order[self.current]];
        let from = self.step.min(actions.len() - 1);
        let chunk: Vec<Vec<f32>> = (from..from + self.horizon).map(|t| actions[t.min(actions.len() - 1)].clone()).collect();
        self.step += if self.ensemble { 1 } else { self.horizon };
        Ok(chunk)
    }
}

#[test]
fn demonstrations_replay_and_evaluate_to_success() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("demos");
    let report = record(&DemoConfig {
        task: TASK.into(),
        episodes: 2,
        first_seed: 5,
        size: SIZE,
        out: data.clone(),
        codec: starvla_data::lerobot::writer::VideoCodec::Av1,
        max_seconds: None,
        handover_jitter: 0.0,
        full_horizon: Some(false),
    })
    .unwrap();
    assert_eq!(report.seeds, vec![5, 6]);
    assert!(report.failed_seeds.is_empty() && !report.stopped_by_time_limit);

    // Read back through starvla-data.
    let ds = LeRobotDataset::open(&data).unwrap();
    assert_eq!(ds.episodes().len(), 2);
    assert_eq!(ds.len(), report.frames);
    assert_eq!(ds.fps(), 80.0);
    let stored = read_report(&data).unwrap();
    let seeds: Vec<u64> = stored["seeds"].as_array().unwrap().iter().map(|s| s.as_u64().unwrap()).collect();
    assert_eq!(seeds, report.seeds);

    let mut env = tasks::make(TASK).unwrap();
    let mut episodes = HashMap::new();
    for (ep, seed) in ds.episodes().iter().zip(&seeds) {
        assert_eq!(ep.tasks, vec!["Reach a goal position".to_string()]);
        let actions: Vec<Vec<f32>> = (ep.from_index..ep.to_index).map(|i| ds.action_chunk(i, 1, true).unwrap().row(0).to_vec()).collect();
        let first_state = ds.state(ep.from_index).unwrap().unwrap();
        let image = &ds.images(ep.from_index).unwrap()[0];
        assert_eq!((image.width(), image.height()), (SIZE, SIZE));
        // Replay from the same seed: the same start state, success at the last frame.
        env.reset(*seed).unwrap();
        let s0 = env.state();
        for (a, b) in s0.iter().zip(first_state.row(0)) {
            assert!((a - b).abs() < 1e-6, "episode {}: state {s0:?} vs stored {:?}", ep.episode_index, first_state.row(0));
        }
        let mut succeeded_at = None;
        for (k, a) in actions.iter().enumerate() {
            if env.step(a).unwrap().success {
                succeeded_at = Some(k + 1);
                break;
            }
        }
        assert_eq!(succeeded_at, Some(actions.len()), "episode {} (seed {seed}) does not replay to success", ep.episode_index);
        episodes.insert(*seed, actions);
    }

    for (ensemble, episodes_n) in [(false, 2usize), (true, 1)] {
        let out = dir.path().join(if ensemble { "eval-ensemble" } else { "eval-chunked" });
        let mut policy = ReplayPolicy { episodes: episodes.clone(), order: seeds.clone(), current: 0, step: 0, horizon: 4, ensemble };
        let cfg = EvalConfig {
            task: TASK.into(),
            episodes: episodes_n,
            first_seed: 5,
            size: SIZE,
            videos: 1,
            ensemble,
            execute: None,
            out: out.clone(),
            checkpoint: None,
            max_steps: None,
        };
        let r = evaluate(&cfg, &mut policy).unwrap();
        assert_eq!(r.successes, episodes_n, "ensemble={ensemble}: {:?}", r.episodes);
        assert_eq!(r.success_rate, 1.0);
        assert!(r.ci95[0] > 0.15 && r.ci95[1] > 0.999, "{:?}", r.ci95);
        let queries: usize = r.episodes.iter().map(|e| e.policy_queries).sum();
        let steps: usize = r.episodes.iter().map(|e| e.steps).sum();
        if ensemble {
            assert_eq!(queries, steps);
        } else {
            assert_eq!(queries, r.episodes.iter().map(|e| e.steps.div_ceil(4)).sum::<usize>());
        }
        let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
        assert_eq!(json["protocol"]["task"], TASK);
        assert_eq!(json["complete"], true);
        assert_eq!(json["protocol"]["horizon"], 500);
        assert_eq!(json["protocol"]["seeds"].as_array().unwrap().len(), episodes_n);
        assert!(json["protocol"]["commit"].as_str().unwrap().len() >= 7);
        // MetaWorld's shaped reward is not computed here, so no reward is reported for it.
        assert!(json.get("avg_max_reward").is_none() && json["episodes"][0].get("max_reward").is_none(), "{json}");
        let video = &r.videos[0];
        assert!(std::fs::metadata(video).unwrap().len() > 1000, "{}", video.display());
    }

    // An episode cap below the horizon ends the episode there (a failure) and is in the protocol.
    let out = dir.path().join("eval-capped");
    let mut policy = ReplayPolicy { episodes, order: seeds, current: 0, step: 0, horizon: 4, ensemble: false };
    let cfg = EvalConfig {
        task: TASK.into(),
        episodes: 1,
        first_seed: 5,
        size: SIZE,
        videos: 0,
        ensemble: false,
        execute: None,
        out: out.clone(),
        checkpoint: None,
        max_steps: Some(3),
    };
    let r = evaluate(&cfg, &mut policy).unwrap();
    assert_eq!((r.successes, r.episodes[0].steps), (0, 3));
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!((json["protocol"]["horizon"].as_u64(), json["protocol"]["task_horizon"].as_u64()), (Some(3), Some(500)));
}

/// Holds still; fails at the first query of episode `fail_at` (counted from 0).
struct FailingPolicy {
    episode: Option<usize>,
    fail_at: usize,
}

impl Controller for FailingPolicy {
    fn describe(&self) -> serde_json::Value {
        serde_json::json!({"kind": "fails on a later episode"})
    }
    fn reset(&mut self) {
        self.episode = Some(self.episode.map_or(0, |e| e + 1));
    }
    fn predict(&mut self, _obs: &Observation) -> Result<Vec<Vec<f32>>> {
        if self.episode == Some(self.fail_at) {
            return Err(starvla_sim::SimError::Policy("the server went away".into()));
        }
        Ok(vec![vec![0.0; 4]; 2])
    }
}

/// A run cut short (here by a policy error in episode 3) keeps results.json with the episodes
/// that finished, marked incomplete, and the planned protocol.
#[test]
fn an_evaluation_cut_short_keeps_the_finished_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("eval");
    let cfg = EvalConfig {
        task: TASK.into(),
        episodes: 4,
        first_seed: 20,
        size: 32,
        videos: 0,
        ensemble: false,
        execute: None,
        out: out.clone(),
        checkpoint: None,
        max_steps: Some(3),
    };
    let err = evaluate(&cfg, &mut FailingPolicy { episode: None, fail_at: 2 }).unwrap_err();
    assert!(err.to_string().contains("the server went away"), "{err}");
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(json["complete"], false);
    let seeds: Vec<u64> = json["episodes"].as_array().unwrap().iter().map(|e| e["seed"].as_u64().unwrap()).collect();
    assert_eq!(seeds, vec![20, 21]);
    assert_eq!(json["protocol"]["seeds"], serde_json::json!([20, 21, 22, 23]));
    assert_eq!(json["successes"], 0);
    // chunks of 2 over 3 steps: 2 queries per episode
    assert!(json["episodes"].as_array().unwrap().iter().all(|e| e["policy_queries"] == 2 && e["steps"] == 3));
}

#[test]
fn a_time_limit_keeps_the_episodes_recorded_so_far() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("demos");
    let codec = starvla_data::lerobot::writer::VideoCodec::Png;
    // A zero budget still records one episode, then stops and writes a readable dataset.
    let report = record(&DemoConfig {
        task: TASK.into(),
        episodes: 3,
        first_seed: 5,
        size: 32,
        out: data.clone(),
        codec,
        max_seconds: Some(0.0),
        handover_jitter: 0.0,
        full_horizon: Some(false),
    })
    .unwrap();
    assert_eq!(report.seeds, vec![5]);
    assert!(report.stopped_by_time_limit);
    let ds = LeRobotDataset::open(&data).unwrap();
    assert_eq!((ds.episodes().len(), ds.len()), (1, report.frames));
    assert_eq!(read_report(&data).unwrap()["stopped_by_time_limit"], serde_json::json!(true));
}

#[test]
fn full_horizon_records_past_the_first_success() {
    let dir = tempfile::tempdir().unwrap();
    let codec = starvla_data::lerobot::writer::VideoCodec::Png;
    let cfg = |out, full_horizon| DemoConfig {
        task: TASK.into(),
        episodes: 1,
        first_seed: 5,
        size: 16,
        out,
        codec,
        max_seconds: None,
        handover_jitter: 0.0,
        full_horizon: Some(full_horizon),
    };
    let short = record(&cfg(dir.path().join("short"), false)).unwrap();
    let full = record(&cfg(dir.path().join("full"), true)).unwrap();
    let horizon = tasks::make(TASK).unwrap().info().horizon;
    assert!(short.frames < horizon, "the expert succeeds before the horizon ({} frames)", short.frames);
    assert_eq!((full.seeds.clone(), full.frames), (vec![5], horizon));
    assert!(full.full_horizon && !short.full_horizon);
    // MetaWorld's default is the first success; ALOHA's the horizon.
    let default = record(&DemoConfig { full_horizon: None, ..cfg(dir.path().join("default"), true) }).unwrap();
    assert_eq!((default.full_horizon, default.frames), (false, short.frames));
    assert!(!full_horizon_by_default(TASK));
    for aloha in ["AlohaTransferCube-v0", "gym_aloha/AlohaInsertion-v0", "insertion"] {
        assert!(full_horizon_by_default(aloha), "{aloha}");
    }
    let ds = LeRobotDataset::open(dir.path().join("full")).unwrap();
    assert_eq!(ds.len(), horizon);
    // the first frames are the same episode
    let (a, b) = (LeRobotDataset::open(dir.path().join("short")).unwrap(), ds);
    for i in [0, short.frames - 1] {
        assert_eq!(a.action_chunk(i, 1, true).unwrap().row(0).to_vec(), b.action_chunk(i, 1, true).unwrap().row(0).to_vec());
    }
}
