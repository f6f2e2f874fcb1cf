//! Closed-loop evaluation: N seeded episodes of a task driven by a [`Controller`], chunked
//! execution (a new chunk every `execute` steps, open loop in between) or ACT's temporal
//! ensembling (a chunk every step, the actions predicted for a step averaged with weights
//! `exp(-0.01 i)`, oldest first), success rate with a 95% Wilson interval, and one JSON file
//! with the protocol (task, seeds, episodes, horizon, policy/checkpoint, commit) and every
//! episode's outcome. The first K episodes are also written as mp4 videos.

use std::path::PathBuf;
use std::time::Instant;

use serde::Serialize;
use starvla_core::RgbImage;
use starvla_data::lerobot::writer::{LeRobotWriter, VideoCodec, WriterConfig};

use crate::error::{Result, SimError};
use crate::policy::{Controller, Observation};
use crate::tasks::{self, Env};

/// ACT's ensembling weight decay.
const ENSEMBLE_M: f64 = 0.01;

/// How to evaluate.
#[derive(Debug, Clone)]
pub struct EvalConfig {
    pub task: String,
    pub episodes: usize,
    /// Episode `i` resets with seed `first_seed + i`.
    pub first_seed: u64,
    /// Square image size of the policy camera.
    pub size: usize,
    /// Episodes written as mp4 (the first ones).
    pub videos: usize,
    /// Temporal ensembling (query every step).
    pub ensemble: bool,
    /// Actions executed per chunk without ensembling (default: the whole chunk).
    pub execute: Option<usize>,
    pub out: PathBuf,
    /// The checkpoint evaluated (for the protocol).
    pub checkpoint: Option<PathBuf>,
    /// Episode length cap below the task's horizon (recorded in the protocol); `None`: the horizon.
    pub max_steps: Option<usize>,
}

impl EvalConfig {
    /// The steps an episode may take: the task's horizon, or less if `max_steps` says so.
    pub fn episode_length(&self, horizon: usize) -> usize {
        self.max_steps.map_or(horizon, |m| m.min(horizon))
    }
}

/// One episode's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct EpisodeResult {
    pub seed: u64,
    pub success: bool,
    /// Steps taken (the success step, or the horizon).
    pub steps: usize,
    pub policy_queries: usize,
    /// The highest step reward of the episode (LeRobot's `max_rewards`), where the task has a
    /// reward: for ALOHA it says how far a failure got (1 touched, 2 lifted, 3 both grippers on
    /// the cube, 4 transferred).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_reward: Option<f64>,
}

/// Everything the evaluation wrote to `results.json`.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    pub protocol: serde_json::Value,
    /// Every planned episode ran (`false` in the file while the evaluation is under way, or
    /// after it was cut short: the episodes listed are the ones that finished).
    pub complete: bool,
    pub success_rate: f64,
    /// 95% Wilson score interval of the success rate.
    pub ci95: [f64; 2],
    pub successes: usize,
    /// The mean of the episodes' `max_reward` (LeRobot's `avg_max_reward`), for tasks with a reward.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub avg_max_reward: Option<f64>,
    pub episodes: Vec<EpisodeResult>,
    pub videos: Vec<PathBuf>,
    pub wall_s: f64,
}

/// The 95% Wilson score interval of `k` successes in `n` trials.
pub fn wilson95(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let z = 1.959963984540054f64;
    let (n, p) = (n as f64, k as f64 / n as f64);
    let denom = 1.0 + z * z / n;
    let center = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    [(center - half).max(0.0), (center + half).min(1.0)]
}

/// The commit of the working tree (`STARVLA_COMMIT` overrides; `unknown` without git).
fn commit() -> String {
    if let Ok(c) = std::env::var("STARVLA_COMMIT") {
        return c;
    }
    std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}

/// Chooses the action of the current step from the stored chunks (ensembling) or the queue.
struct Executor {
    ensemble: bool,
    execute: Option<usize>,
    /// Ensembling: (step the chunk was predicted at, chunk).
    chunks: Vec<(usize, Vec<Vec<f32>>)>,
    /// Chunked execution: actions still to run.
    queue: std::collections::VecDeque<Vec<f32>>,
}

impl Executor {
    fn needs_query(&self) -> bool {
        self.ensemble || self.queue.is_empty()
    }

    fn push(&mut self, step: usize, chunk: Vec<Vec<f32>>) -> Result<()> {
        if chunk.is_empty() {
            return Err(SimError::Policy("the policy returned an empty chunk".into()));
        }
        if self.ensemble {
            self.chunks.push((step, chunk));
        } else {
            let n = self.execute.unwrap_or(chunk.len()).clamp(1, chunk.len());
            self.queue.extend(chunk.into_iter().take(n));
        }
        Ok(())
    }

    fn action(&mut self, step: usize) -> Vec<f32> {
        if !self.ensemble {
            return self.queue.pop_front().expect("queried before");
        }
        self.chunks.retain(|(t0, c)| step < t0 + c.len());
        let dim = self.chunks[0].1[0].len();
        let (mut acc, mut total) = (vec![0.0f64; dim], 0.0f64);
        // oldest first: weight exp(-m * i)
        for (i, (t0, c)) in self.chunks.iter().enumerate() {
            let w = (-ENSEMBLE_M * i as f64).exp();
            for (a, v) in acc.iter_mut().zip(&c[step - t0]) {
                *a += w * *v as f64;
            }
            total += w;
        }
        acc.into_iter().map(|a| (a / total) as f32).collect()
    }
}

/// Runs one episode; `frames` collects the policy images when given (for a video).
fn episode(
    env: &mut dyn Env,
    cam: &mut crate::render::Renderer,
    policy: &mut dyn Controller,
    cfg: &EvalConfig,
    seed: u64,
    mut frames: Option<&mut Vec<RgbImage>>,
) -> Result<EpisodeResult> {
    env.reset(seed)?;
    policy.reset();
    let info = env.info().clone();
    let mut exec = Executor { ensemble: cfg.ensemble, execute: cfg.execute, chunks: Vec::new(), queue: Default::default() };
    let mut queries = 0;
    let mut max_reward: Option<f64> = None;
    let length = cfg.episode_length(info.horizon);
    for step in 0..length {
        // Rendering dominates an episode's cost: between queries of a chunk nothing looks at the
        // camera, so it renders only for a query or a video frame.
        let query = exec.needs_query();
        let image = if query || frames.is_some() { Some(tasks::observe(env, cam)?) } else { None };
        if let (true, Some(image)) = (query, &image) {
            let state = env.state();
            let chunk = policy.predict(&Observation { image, state: &state, instruction: info.instruction, robot_tag: info.robot_tag })?;
            queries += 1;
            if let Some(bad) = chunk.iter().find(|a| a.len() != info.action_dim) {
                return Err(SimError::Policy(format!("{}: the policy predicts {}-D actions, the task takes {}", info.name, bad.len(), info.action_dim)));
            }
            exec.push(step, chunk)?;
        }
        if let (Some(f), Some(image)) = (frames.as_deref_mut(), image) {
            f.push(image);
        }
        let action = exec.action(step);
        let stepped = env.step(&action)?;
        if let Some(r) = stepped.reward {
            max_reward = Some(max_reward.map_or(r, |m| m.max(r)));
        }
        if stepped.success {
            return Ok(EpisodeResult { seed, success: true, steps: step + 1, policy_queries: queries, max_reward });
        }
    }
    Ok(EpisodeResult { seed, success: false, steps: length, policy_queries: queries, max_reward })
}

/// Writes `frames` as `path` (H.264 mp4) through the data crate's encoder.
fn write_video(frames: &[RgbImage], fps: u32, action_dim: usize, path: &PathBuf) -> Result<()> {
    let first = frames.first().ok_or_else(|| SimError::Input("no frames for a video".into()))?;
    let tmp = path.with_extension("tmp");
    let _ = std::fs::remove_dir_all(&tmp);
    let derr = |e: starvla_core::Error| SimError::Data(e.to_string());
    let mut w = LeRobotWriter::create(
        &tmp,
        WriterConfig {
            fps,
            robot_type: None,
            cameras: vec![("video".into(), first.height(), first.width())],
            state_dim: None,
            action_dim,
            codec: VideoCodec::H264,
            crf: 23,
        },
    )
    .map_err(derr)?;
    let zeros = vec![0.0f32; action_dim];
    for f in frames {
        w.add_frame(std::slice::from_ref(f), None, &zeros, "rollout").map_err(derr)?;
    }
    w.save_episode().map_err(derr)?;
    w.finalize().map_err(derr)?;
    let mp4 = tmp.join("videos/video/chunk-000/file-000.mp4");
    std::fs::rename(&mp4, path).map_err(|e| SimError::io(&mp4, e))?;
    std::fs::remove_dir_all(&tmp).map_err(|e| SimError::io(&tmp, e))?;
    Ok(())
}

/// Errors for options this build cannot honour (rollout videos need the `video` feature).
pub fn check_options(cfg: &EvalConfig) -> Result<()> {
    if cfg.videos > 0 && !cfg!(feature = "video") {
        return Err(SimError::Input("--videos: rollout videos are mp4 (FFmpeg), and this build has none (starvla-sim without its `video` feature)".into()));
    }
    Ok(())
}

/// Evaluates `policy` on `cfg.task`; writes `cfg.out/results.json` and the videos.
pub fn evaluate(cfg: &EvalConfig, policy: &mut dyn Controller) -> Result<EvalReport> {
    if cfg.episodes == 0 {
        return Err(SimError::Input("--episodes must be at least 1".into()));
    }
    if cfg.max_steps == Some(0) {
        return Err(SimError::Input("--max-steps must be at least 1".into()));
    }
    check_options(cfg)?;
    let start = Instant::now();
    let mut env = tasks::make(&cfg.task)?;
    let info = env.info().clone();
    std::fs::create_dir_all(&cfg.out).map_err(|e| SimError::io(&cfg.out, e))?;
    let mut cam = tasks::camera(env.as_mut(), cfg.size, cfg.size)?;
    let seeds: Vec<u64> = (0..cfg.episodes as u64).map(|i| cfg.first_seed + i).collect();
    let protocol = serde_json::json!({
        "suite": info.suite,
        "task": info.name,
        "instruction": info.instruction,
        "episodes": cfg.episodes,
        "seeds": seeds,
        "horizon": cfg.episode_length(info.horizon),
        "task_horizon": info.horizon,
        "image_size": [cfg.size, cfg.size],
        "camera": info.camera,
        "execution": if cfg.ensemble { serde_json::json!({"temporal_ensembling": true, "m": ENSEMBLE_M}) }
                     else { serde_json::json!({"chunked": true, "execute": cfg.execute}) },
        "success": "first step whose task success function is true, within the horizon",
        "policy": policy.describe(),
        "checkpoint": cfg.checkpoint.as_ref().map(|p| p.display().to_string()),
        "commit": commit(),
        "starvla_sim": env!("CARGO_PKG_VERSION"),
        "mujoco": "3.17.0",
    });
    let mut report = EvalReport {
        protocol,
        complete: false,
        success_rate: 0.0,
        ci95: wilson95(0, 0),
        successes: 0,
        avg_max_reward: None,
        episodes: Vec::new(),
        videos: Vec::new(),
        wall_s: 0.0,
    };
    for (i, &seed) in seeds.iter().enumerate() {
        let mut frames = Vec::new();
        let record = i < cfg.videos;
        let r = episode(env.as_mut(), &mut cam, policy, cfg, seed, record.then_some(&mut frames))?;
        if record {
            let path = cfg.out.join(format!("episode_{i:03}_seed{seed}.mp4"));
            write_video(&frames, info.fps.round() as u32, info.action_dim, &path)?;
            report.videos.push(path);
        }
        report.successes += usize::from(r.success);
        report.episodes.push(r);
        let rewards: Vec<f64> = report.episodes.iter().filter_map(|e| e.max_reward).collect();
        report.avg_max_reward = (!rewards.is_empty()).then(|| rewards.iter().sum::<f64>() / rewards.len() as f64);
        report.success_rate = report.successes as f64 / report.episodes.len() as f64;
        report.ci95 = wilson95(report.successes, report.episodes.len());
        report.complete = report.episodes.len() == seeds.len();
        report.wall_s = start.elapsed().as_secs_f64();
        // After every episode: a run cut short (a time limit, a crash) keeps what it finished.
        write_report(&cfg.out, &report)?;
    }
    Ok(report)
}

/// Writes `out/results.json` atomically (a temporary file renamed over it).
fn write_report(out: &std::path::Path, report: &EvalReport) -> Result<()> {
    let path = out.join("results.json");
    let tmp = out.join("results.json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(report).expect("json")).map_err(|e| SimError::io(&tmp, e))?;
    std::fs::rename(&tmp, &path).map_err(|e| SimError::io(&path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_reference_values() {
        // statsmodels proportion_confint(k, n, method="wilson")
        let [lo, hi] = wilson95(45, 50);
        assert!((lo - 0.7864).abs() < 1e-4 && (hi - 0.9565).abs() < 1e-4, "{lo} {hi}");
        let [lo, hi] = wilson95(0, 10);
        assert!(lo.abs() < 1e-12 && (hi - 0.2775).abs() < 1e-4, "{lo} {hi}");
        let [lo, hi] = wilson95(10, 10);
        assert!((lo - 0.7225).abs() < 1e-4 && (hi - 1.0).abs() < 1e-12, "{lo} {hi}");
    }

    #[test]
    fn ensembling_weights_oldest_chunk_most() {
        let mut e = Executor { ensemble: true, execute: None, chunks: Vec::new(), queue: Default::default() };
        e.push(0, vec![vec![0.0], vec![0.0]]).unwrap();
        e.push(1, vec![vec![1.0], vec![1.0]]).unwrap();
        let a = e.action(1)[0] as f64;
        let w1 = (-0.01f64).exp();
        assert!((a - w1 / (1.0 + w1)).abs() < 1e-6, "{a}");
        // step 2: only the second chunk still covers it
        assert_eq!(e.action(2), vec![1.0]);
    }

    #[test]
    fn chunked_execution_runs_execute_actions_per_query() {
        let mut e = Executor { ensemble: false, execute: Some(2), chunks: Vec::new(), queue: Default::default() };
        assert!(e.needs_query());
        e.push(0, vec![vec![1.0], vec![2.0], vec![3.0]]).unwrap();
        assert_eq!(e.action(0), vec![1.0]);
        assert!(!e.needs_query());
        assert_eq!(e.action(1), vec![2.0]);
        assert!(e.needs_query());
    }
}
