//! `verify`: reads every data file and decodes every frame of every video, checks index,
//! frame_index, episode_index and timestamp consistency, and lists every problem with its file and
//! episode (it does not stop at the first).

use std::collections::HashMap;
use std::path::PathBuf;

use serde::Serialize;

use crate::lerobot::dataset::FrameTable;
use crate::lerobot::{Episode, LeRobotDataset};
use crate::video::VideoReader;

/// One problem found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Problem {
    pub file: String,
    pub episode: Option<i64>,
    pub message: String,
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.episode {
            Some(e) => write!(f, "{}: episode {e}: {}", self.file, self.message),
            None => write!(f, "{}: {}", self.file, self.message),
        }
    }
}

/// What `verify` saw.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Report {
    pub episodes: usize,
    pub frames: usize,
    pub decoded_frames: usize,
    pub problems: Vec<Problem>,
}

/// Checks the whole dataset; problems are collected, never fatal.
pub fn verify(ds: &LeRobotDataset) -> Report {
    let mut rep = Report { episodes: ds.episodes().len(), frames: ds.len(), ..Default::default() };
    check_totals(ds, &mut rep);
    // Video timestamps per file, decoded once (an mp4 holds many episodes).
    let mut decoded: HashMap<PathBuf, Result<Vec<f64>, String>> = HashMap::new();
    for ep in ds.episodes() {
        let mut problems = Problems { rep: &mut rep, episode: ep.episode_index };
        let table = match ds.table(ep) {
            Ok(t) => t,
            Err(err) => {
                problems.add(&ep.data_path, strip(&err.to_string(), &ep.data_path));
                continue;
            }
        };
        let rows: Vec<usize> = (ep.from_index..ep.to_index).filter_map(|i| table.row_of(i).ok()).collect();
        let timestamps = check_rows(ds, ep, &table, &rows, &mut problems);
        check_parquet_images(ds, ep, &table, &rows, &mut problems);
        check_videos(ds, ep, &timestamps, &mut decoded, &mut problems);
    }
    rep.decoded_frames += decoded.values().filter_map(|r| r.as_ref().ok()).map(|v| v.len()).sum::<usize>();
    rep
}

/// The problems of one episode, added to the report.
struct Problems<'a> {
    rep: &'a mut Report,
    episode: i64,
}

impl Problems<'_> {
    fn add(&mut self, file: &std::path::Path, message: String) {
        self.rep.problems.push(Problem { file: file.display().to_string(), episode: Some(self.episode), message });
    }
}

/// `meta/info.json`'s totals against the episode metadata.
fn check_totals(ds: &LeRobotDataset, rep: &mut Report) {
    let info_file = ds.root().join("meta/info.json").display().to_string();
    let i = &ds.meta.info;
    for (what, said, seen) in [("total_episodes", i.total_episodes, rep.episodes), ("total_frames", i.total_frames, rep.frames)] {
        if said != seen {
            rep.problems.push(Problem { file: info_file.clone(), episode: None, message: format!("{what} is {said}, the episode metadata lists {seen}") });
        }
    }
}

/// The episode's rows: count, `episode_index`, `frame_index`, timestamps on the fps grid and
/// known tasks. Returns the rows' timestamps.
fn check_rows(ds: &LeRobotDataset, ep: &Episode, table: &FrameTable, rows: &[usize], problems: &mut Problems) -> Vec<f64> {
    let fps = ds.fps();
    let tol = ds.tolerance_s.max(1e-4);
    if rows.len() != ep.length {
        problems.add(&ep.data_path, format!("metadata says {} frames (index {}..{}), the file has {}", ep.length, ep.from_index, ep.to_index, rows.len()));
    }
    let mut timestamps = Vec::with_capacity(rows.len());
    for (k, &r) in rows.iter().enumerate() {
        if table.episode_index[r] != ep.episode_index {
            problems.add(&ep.data_path, format!("row {r}: episode_index {} (expected {})", table.episode_index[r], ep.episode_index));
        }
        if table.frame_index[r] != k as i64 {
            problems.add(&ep.data_path, format!("row {r}: frame_index {} (expected {k})", table.frame_index[r]));
        }
        let t = table.timestamp[r];
        let want = k as f64 / fps;
        if (t - want).abs() > tol {
            problems.add(&ep.data_path, format!("row {r}: timestamp {t:.6} is not frame_index/fps = {want:.6}"));
        }
        if let Some(ti) = &table.task_index
            && !ds.meta.tasks.contains_key(&ti[r])
        {
            problems.add(&ep.data_path, format!("row {r}: task_index {} is not in the tasks table", ti[r]));
        }
        timestamps.push(t);
    }
    timestamps
}

/// Every frame of the `image` (PNG in the parquet) cameras decodes.
fn check_parquet_images(ds: &LeRobotDataset, ep: &Episode, table: &FrameTable, rows: &[usize], problems: &mut Problems) {
    for cam in ds.keys.cameras.iter().filter(|c| ds.meta.info.features[*c].is_image()) {
        let bad: Vec<String> = rows.iter().filter_map(|&r| ds.parquet_image(ep, table, r, cam).err()).map(|e| strip(&e.to_string(), &ep.data_path)).collect();
        problems.rep.decoded_frames += rows.len() - bad.len();
        if let Some(first) = bad.first() {
            problems.add(&ep.data_path, format!("camera `{cam}`: {} frames do not decode; first: {first}", bad.len()));
        }
    }
}

/// Every video camera has a decodable frame at each row's timestamp (files decoded once, into
/// `decoded`), at the size `meta/info.json` gives.
fn check_videos(ds: &LeRobotDataset, ep: &Episode, timestamps: &[f64], decoded: &mut HashMap<PathBuf, Result<Vec<f64>, String>>, problems: &mut Problems) {
    let tol = ds.tolerance_s.max(1e-4);
    for (cam, v) in &ep.videos {
        let want_hw = ds.meta.info.features.get(cam).and_then(|f| f.image_hw());
        let got = decoded.entry(v.path.clone()).or_insert_with(|| {
            let mut r = VideoReader::open(&v.path).map_err(|e| strip(&e.to_string(), &v.path))?;
            let (w, h) = r.size();
            if let Some(hw) = want_hw
                && hw != (h, w)
            {
                return Err(format!("frames are {h}x{w} (HxW), meta/info.json says {}x{}", hw.0, hw.1));
            }
            r.decode_all_timestamps().map_err(|e| strip(&e.to_string(), &v.path))
        });
        match got {
            Err(m) => problems.add(&v.path, format!("camera `{cam}`: {m}")),
            Ok(frames) => {
                let missing: Vec<f64> = timestamps
                    .iter()
                    .map(|t| t + v.from_timestamp)
                    .filter(|q| {
                        let i = frames.partition_point(|f| *f < *q - tol);
                        !frames.get(i).is_some_and(|f| (f - q).abs() < tol)
                    })
                    .collect();
                if !missing.is_empty() {
                    problems.add(
                        &v.path,
                        format!(
                            "camera `{cam}`: {} of {} frames have no video frame at their timestamp (first at {:.4}s)",
                            missing.len(),
                            timestamps.len(),
                            missing[0]
                        ),
                    );
                }
            }
        }
    }
}

/// Drops a leading "<file>: " and "episode N: " (the problem names both already).
fn strip(message: &str, file: &std::path::Path) -> String {
    let prefix = format!("{}: ", file.display());
    let m = message.strip_prefix(&prefix).unwrap_or(message);
    if let Some(rest) = m.strip_prefix("episode ")
        && let Some((n, tail)) = rest.split_once(": ")
        && n.parse::<i64>().is_ok()
    {
        return tail.to_string();
    }
    m.to_string()
}
