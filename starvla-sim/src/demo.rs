//! Scripted-expert demonstrations recorded as a LeRobot v3.0 dataset through `starvla-data`'s
//! writer: per frame the policy camera (`observation.image`, as LeRobot's MetaWorld features
//! name it), the proprioceptive state (`observation.state`), the expert's action (`action`) and
//! the task's instruction. How long an episode runs is [`DemoConfig::full_horizon`]; by default
//! ([`full_horizon_by_default`]) ALOHA episodes run to the horizon, as ACT's
//! `record_sim_episodes.py` and LeRobot's `aloha_sim_*` datasets record (400 frames: what the
//! arms do after the handover is in the data), and MetaWorld episodes end at the first success
//! (LeRobot's MetaWorld env terminates there). A policy trained on ALOHA episodes cut at the
//! first touch learns to hold still at that moment and freezes just short of the cube (75-77/100
//! against 100/100 with full-horizon episodes, `benches/results/2026-12-14-aloha-full-horizon.txt`).
//! Only successful episodes are kept, and the seed of each kept episode is written to
//! `meta/starvla_sim.json` so it can be replayed.

use std::path::PathBuf;

use serde::Serialize;
use starvla_data::lerobot::writer::{LeRobotWriter, VideoCodec, WriterConfig};

use crate::error::{Result, SimError};
use crate::tasks::{self, Env};

/// What to record.
#[derive(Debug, Clone)]
pub struct DemoConfig {
    pub task: String,
    /// Successful episodes wanted.
    pub episodes: usize,
    /// Seeds are tried from here upwards.
    pub first_seed: u64,
    /// Square image size.
    pub size: usize,
    pub out: PathBuf,
    /// How camera frames are stored: mp4 (AV1, H.264; needs the `video` feature) or PNG.
    pub codec: VideoCodec,
    /// Wall-clock budget: no new episode starts after it, and what is recorded is kept (at least
    /// one episode). `None`: until `episodes` are recorded.
    pub max_seconds: Option<f64>,
    /// The ALOHA experts' per-seed handover-point jitter in metres (0: ACT's script).
    pub handover_jitter: f64,
    /// `Some(true)`: record every episode to the task's horizon (kept if it succeeded at some
    /// step); `Some(false)`: end it at the first success; `None`: the task's default
    /// ([`full_horizon_by_default`]).
    pub full_horizon: Option<bool>,
}

/// Whether `task`'s demonstrations run to the horizon unless asked otherwise: ALOHA's do (as ACT
/// and LeRobot record them), MetaWorld's end at the first success.
pub fn full_horizon_by_default(task: &str) -> bool {
    tasks::aloha::find(task).is_some()
}

/// What was recorded.
#[derive(Debug, Clone, Serialize)]
pub struct DemoReport {
    pub task: String,
    pub instruction: String,
    pub dataset: PathBuf,
    /// Seed of each kept episode, in episode order.
    pub seeds: Vec<u64>,
    /// Seeds whose expert episode did not succeed (not recorded).
    pub failed_seeds: Vec<u64>,
    pub frames: usize,
    pub fps: u32,
    pub image_size: usize,
    /// Fewer episodes than asked because `max_seconds` ran out.
    pub stopped_by_time_limit: bool,
    /// The handover jitter the expert ran with (m).
    pub handover_jitter: f64,
    /// Episodes ran to the horizon rather than to the first success.
    pub full_horizon: bool,
}

fn data_err(e: starvla_core::Error) -> SimError {
    SimError::Data(e.to_string())
}

/// One recorded step: the camera image, the state and the action taken.
type Frame = (starvla_core::RgbImage, Vec<f32>, Vec<f32>);

/// One expert episode from `seed`: frames (image, state, action) and whether it succeeded.
/// With `full_horizon` it runs to the horizon and succeeded if any step did.
fn expert_episode(env: &mut dyn Env, cam: &mut crate::render::Renderer, seed: u64, full_horizon: bool) -> Result<(Vec<Frame>, bool)> {
    env.reset(seed)?;
    let mut frames = Vec::new();
    let mut succeeded = false;
    for _ in 0..env.info().horizon {
        let image = tasks::observe(env, cam)?;
        let state = env.state();
        let action = env.expert_action()?;
        let info = env.step(&action)?;
        frames.push((image, state, action));
        succeeded |= info.success;
        if succeeded && !full_horizon {
            break;
        }
    }
    Ok((frames, succeeded))
}

/// Records `cfg.episodes` successful expert episodes.
pub fn record(cfg: &DemoConfig) -> Result<DemoReport> {
    if cfg.episodes == 0 {
        return Err(SimError::Input("--episodes must be at least 1".into()));
    }
    let mut env = tasks::make(&cfg.task)?;
    env.set_handover_jitter(cfg.handover_jitter)?;
    let full_horizon = cfg.full_horizon.unwrap_or_else(|| full_horizon_by_default(&cfg.task));
    let info = env.info().clone();
    let fps = info.fps.round() as u32;
    let mut writer = LeRobotWriter::create(
        &cfg.out,
        WriterConfig {
            fps,
            robot_type: Some(info.robot_tag.to_string()),
            cameras: vec![("observation.image".to_string(), cfg.size, cfg.size)],
            state_dim: Some(info.state_dim),
            action_dim: info.action_dim,
            codec: cfg.codec,
            crf: 30,
        },
    )
    .map_err(data_err)?;
    let mut cam = tasks::camera(env.as_mut(), cfg.size, cfg.size)?;
    let mut report = DemoReport {
        task: info.name.to_string(),
        instruction: info.instruction.to_string(),
        dataset: cfg.out.clone(),
        seeds: Vec::new(),
        failed_seeds: Vec::new(),
        frames: 0,
        fps,
        image_size: cfg.size,
        stopped_by_time_limit: false,
        handover_jitter: cfg.handover_jitter,
        full_horizon,
    };
    let started = std::time::Instant::now();
    let mut seed = cfg.first_seed;
    // A broken expert must not loop for ever: give up after 10x the wanted episodes.
    let max_tries = cfg.episodes * 10;
    let mut tries = 0;
    while report.seeds.len() < cfg.episodes {
        if let Some(limit) = cfg.max_seconds
            && !report.seeds.is_empty()
            && started.elapsed().as_secs_f64() >= limit
        {
            report.stopped_by_time_limit = true;
            break;
        }
        if tries == max_tries {
            return Err(SimError::Input(format!(
                "{}: the expert succeeded on {} of {tries} seeds; stopped before {} episodes",
                info.name,
                report.seeds.len(),
                cfg.episodes
            )));
        }
        tries += 1;
        let (frames, success) = expert_episode(env.as_mut(), &mut cam, seed, full_horizon)?;
        if success {
            for (image, state, action) in &frames {
                writer.add_frame(std::slice::from_ref(image), Some(state), action, info.instruction).map_err(data_err)?;
            }
            writer.save_episode().map_err(data_err)?;
            report.frames += frames.len();
            report.seeds.push(seed);
        } else {
            report.failed_seeds.push(seed);
        }
        seed += 1;
    }
    writer.finalize().map_err(data_err)?;
    let meta = cfg.out.join("meta/starvla_sim.json");
    std::fs::write(&meta, serde_json::to_string_pretty(&report).expect("json")).map_err(|e| SimError::io(&meta, e))?;
    Ok(report)
}

/// The report a recording left in `meta/starvla_sim.json`.
pub fn read_report(dataset: &std::path::Path) -> Result<serde_json::Value> {
    let path = dataset.join("meta/starvla_sim.json");
    let text = std::fs::read_to_string(&path).map_err(|e| SimError::io(&path, e))?;
    serde_json::from_str(&text).map_err(|e| SimError::Input(format!("{}: {e}", path.display())))
}
