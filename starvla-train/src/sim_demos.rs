//! Training data from the simulator (`starvla-train --make-demos N`, and the default job): the
//! scripted expert of `trainer.sim_eval.task` records N successful episodes as a LeRobot v3.0
//! dataset (PNG cameras, so no FFmpeg is needed) under `datasets.vla_data.data_root_dir`, plus a
//! few held-out episodes from other seeds for the action error, and the mixture
//! `datasets.vla_data.data_mix` is pointed at them in `<data_root_dir>/mixtures.json`.
//!
//! A later run with the same task, image size and count reuses the recordings (the folder names
//! say what they hold). Recording goes to a temporary folder renamed into place at the end, so
//! an interrupted run leaves no half dataset; a folder this module did not write is never
//! touched.

use std::path::{Path, PathBuf};
use std::time::Instant;

use starvla_core::config::TrainConfig;
use starvla_core::{Error, Result};
use starvla_data::lerobot::writer::VideoCodec;
use starvla_sim::demo::{DemoConfig, full_horizon_by_default, read_report, record};

/// Seeds of the training episodes start here (and go up past expert failures).
pub const TRAIN_FIRST_SEED: u64 = 0;
/// Seeds of the held-out episodes: apart from training seeds and from `trainer.sim_eval`'s (1000 up).
pub const HELDOUT_FIRST_SEED: u64 = 100_000;

/// How many episodes to record.
#[derive(Debug, Clone, Copy)]
pub struct DemoRequest {
    pub episodes: usize,
    /// Held-out episodes for the action error (0: none).
    pub heldout: usize,
}

/// The datasets a run trains and measures on.
#[derive(Debug, Clone)]
pub struct PreparedDemos {
    pub train: PathBuf,
    pub heldout: Option<PathBuf>,
    /// Frames recorded now (0 when everything came from the cache).
    pub recorded_frames: usize,
}

fn sim_error(e: starvla_sim::SimError) -> Error {
    Error::Input(format!("recording demonstrations: {e}"))
}

/// The dataset `root/name` with `n` expert episodes from `first_seed`, recorded unless an earlier
/// run left exactly that.
fn ensure(root: &Path, name: &str, task: &str, n: usize, first_seed: u64, size: usize, progress: bool) -> Result<(PathBuf, usize)> {
    let dir = root.join(name);
    if dir.join("meta/starvla_sim.json").is_file() {
        let r = read_report(&dir).map_err(sim_error)?;
        let seeds = r["seeds"].as_array().map_or(0, Vec::len);
        let first = r["seeds"].get(0).and_then(|s| s.as_u64());
        // Recordings from before the field existed ended at the first success.
        let full = r["full_horizon"].as_bool().unwrap_or(false);
        let wanted_full = full_horizon_by_default(task);
        if seeds == n
            && r["image_size"].as_u64() == Some(size as u64)
            && r["task"].as_str() == Some(task)
            && first.is_some_and(|s| s >= first_seed)
            && full == wanted_full
        {
            if progress {
                eprintln!("reusing {n} demonstrations of {task} in {}", dir.display());
            }
            return Ok((dir, 0));
        }
        return Err(Error::Input(format!(
            "{}: holds other demonstrations ({} episodes of {} at {}px, {}) than this run needs ({n} of {task} at {size}px, {}); remove it or set another datasets.vla_data.data_root_dir",
            dir.display(),
            seeds,
            r["task"].as_str().unwrap_or("?"),
            r["image_size"],
            episode_end(full),
            episode_end(wanted_full)
        )));
    }
    if dir.exists() {
        return Err(Error::Input(format!("{}: exists but is not a starvla-sim recording (no meta/starvla_sim.json); not overwriting it", dir.display())));
    }
    std::fs::create_dir_all(root).map_err(|e| Error::io(root, e))?;
    let tmp = root.join(format!(".{name}.partial-{}", std::process::id()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
    }
    let started = Instant::now();
    if progress {
        eprintln!("recording {n} expert demonstrations of {task} ({size}x{size}, PNG) into {} ...", dir.display());
    }
    let report = record(&DemoConfig {
        task: task.to_string(),
        episodes: n,
        first_seed,
        size,
        out: tmp.clone(),
        codec: VideoCodec::Png,
        max_seconds: None,
        handover_jitter: 0.0,
        // The task's default: ALOHA to the horizon, MetaWorld to the first success.
        full_horizon: None,
    })
    .map_err(sim_error)?;
    std::fs::rename(&tmp, &dir).map_err(|e| Error::io(&dir, e))?;
    if progress {
        eprintln!("  {} frames in {:.0} s ({} expert failures skipped)", report.frames, started.elapsed().as_secs_f64(), report.failed_seeds.len());
    }
    Ok((dir, report.frames))
}

fn episode_end(full_horizon: bool) -> &'static str {
    if full_horizon { "episodes to the horizon" } else { "episodes ending at the first success" }
}

/// Sets mixture `name` to `entries` in `root/mixtures.json`, keeping the file's other mixtures.
fn register(root: &Path, name: &str, entries: serde_json::Value) -> Result<()> {
    let path = root.join("mixtures.json");
    let mut all = if path.is_file() {
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        match serde_json::from_str::<serde_json::Value>(&text) {
            Ok(serde_json::Value::Object(m)) => m,
            _ => {
                return Err(Error::Parse { file: path.display().to_string(), message: "expected {name: [[dataset, weight, robot_type], ...]}".into() });
            }
        }
    } else {
        serde_json::Map::new()
    };
    if all.get(name) == Some(&entries) {
        return Ok(());
    }
    all.insert(name.to_string(), entries);
    let text = serde_json::to_string_pretty(&serde_json::Value::Object(all)).expect("json");
    starvla_core::atomic::write_atomic(&path, text.as_bytes())
}

/// Records (or reuses) the demonstrations `cfg` trains on and points `data_mix` at them.
pub fn prepare(cfg: &TrainConfig, request: DemoRequest, progress: bool) -> Result<PreparedDemos> {
    let sim = cfg
        .trainer
        .sim_eval
        .as_ref()
        .ok_or_else(|| Error::config("config", "trainer.sim_eval", "demonstrations are recorded for `trainer.sim_eval.task`; set it"))?;
    let vla = cfg.datasets.vla_data.as_ref().ok_or_else(|| Error::config("config", "datasets.vla_data", "missing: it says where the demonstrations go"))?;
    if request.episodes == 0 {
        return Err(Error::Input("--make-demos: at least one episode".into()));
    }
    let size = crate::sim_eval::camera_size(cfg);
    if let Some([h, w]) = vla.obs_image_size
        && h != w
    {
        return Err(Error::config("config", "datasets.vla_data.obs_image_size", format!("[{h}, {w}]: the simulator's cameras are square")));
    }
    let env = starvla_sim::tasks::make(&sim.task).map_err(|e| Error::config("config", "trainer.sim_eval.task", e.to_string()))?;
    let (task, robot_tag) = (env.info().name.to_string(), env.info().robot_tag.to_string());
    drop(env);
    let root = PathBuf::from(&vla.data_root_dir);
    let train_name = format!("{task}_{size}px_{}eps", request.episodes);
    let (train, mut frames) = ensure(&root, &train_name, &task, request.episodes, TRAIN_FIRST_SEED, size, progress)?;
    let heldout = if request.heldout > 0 {
        let (dir, f) = ensure(&root, &format!("{task}_{size}px_heldout{}", request.heldout), &task, request.heldout, HELDOUT_FIRST_SEED, size, progress)?;
        frames += f;
        Some(dir)
    } else {
        None
    };
    register(&root, &vla.data_mix, serde_json::json!([[train_name, 1.0, robot_tag]]))?;
    Ok(PreparedDemos { train, heldout, recorded_frames: frames })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A folder that looks like an earlier recording (only its report; `ensure` reads no frames
    /// when it reuses or rejects one).
    fn fake_recording(root: &Path, name: &str, report: serde_json::Value) {
        let meta = root.join(name).join("meta");
        std::fs::create_dir_all(&meta).unwrap();
        std::fs::write(meta.join("starvla_sim.json"), report.to_string()).unwrap();
    }

    #[test]
    fn aloha_recordings_cut_at_the_first_success_are_not_reused() {
        let dir = tempfile::tempdir().unwrap();
        let task = "AlohaTransferCube-v0";
        // Written before `full_horizon` was recorded: those episodes ended at the first success.
        fake_recording(dir.path(), "old", serde_json::json!({"task": task, "seeds": [0, 1], "image_size": 32}));
        let err = ensure(dir.path(), "old", task, 2, 0, 32, false).unwrap_err().to_string();
        assert!(err.contains("episodes ending at the first success") && err.contains("episodes to the horizon"), "{err}");
        fake_recording(dir.path(), "new", serde_json::json!({"task": task, "seeds": [0, 1], "image_size": 32, "full_horizon": true}));
        assert_eq!(ensure(dir.path(), "new", task, 2, 0, 32, false).unwrap(), (dir.path().join("new"), 0));
    }

    #[test]
    fn metaworld_recordings_end_at_the_first_success() {
        let dir = tempfile::tempdir().unwrap();
        let task = "reach-v3";
        fake_recording(dir.path(), "old", serde_json::json!({"task": task, "seeds": [0], "image_size": 32}));
        assert_eq!(ensure(dir.path(), "old", task, 1, 0, 32, false).unwrap().1, 0);
        fake_recording(dir.path(), "full", serde_json::json!({"task": task, "seeds": [0], "image_size": 32, "full_horizon": true}));
        assert!(ensure(dir.path(), "full", task, 1, 0, 32, false).is_err());
    }
}
