//! LeRobot v2.0/v2.1 metadata: `meta/episodes.jsonl`, `meta/tasks.jsonl`; one parquet per
//! episode (`data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet`) and one mp4 per
//! episode and camera. Frames are numbered globally in episode order.

use std::collections::BTreeMap;
use std::path::Path;

use indexmap::IndexMap;
use serde::Deserialize;
use starvla_core::{Error, Result};

use super::meta::{DatasetMeta, Episode, EpisodeVideo, Info, Version, fill_template};

#[derive(Deserialize)]
struct EpisodeLine {
    episode_index: i64,
    #[serde(default)]
    tasks: Vec<String>,
    length: usize,
}

#[derive(Deserialize)]
struct TaskLine {
    task_index: i64,
    task: String,
}

/// Parses a jsonl file line by line; errors name the file and line.
pub fn read_jsonl<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<Vec<T>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| serde_json::from_str(l).map_err(|e| Error::Parse { file: path.display().to_string(), message: format!("line {}: {e}", i + 1) }))
        .collect()
}

/// Reads the v2.x metadata of `root`.
pub fn load(root: &Path, info: Info) -> Result<DatasetMeta> {
    let tasks: BTreeMap<i64, String> = read_jsonl::<TaskLine>(&root.join("meta/tasks.jsonl"))?.into_iter().map(|t| (t.task_index, t.task)).collect();
    let mut lines = read_jsonl::<EpisodeLine>(&root.join("meta/episodes.jsonl"))?;
    lines.sort_by_key(|e| e.episode_index);
    let video_keys = info.video_keys();
    let mut episodes = Vec::with_capacity(lines.len());
    let mut next = 0;
    for e in lines {
        let chunk = (e.episode_index as usize / info.chunks_size.max(1)).to_string();
        let mut values = BTreeMap::new();
        values.insert("episode_chunk", chunk.clone());
        values.insert("episode_index", e.episode_index.to_string());
        let data_path = root.join(fill_template(&info.data_path, &values)?);
        let mut videos = IndexMap::new();
        for key in &video_keys {
            let template = info.video_path.as_deref().ok_or_else(|| Error::Parse {
                file: root.join("meta/info.json").display().to_string(),
                message: format!("feature `{key}` is a video but `video_path` is null"),
            })?;
            let mut v = values.clone();
            v.insert("video_key", key.clone());
            videos.insert(key.clone(), EpisodeVideo { path: root.join(fill_template(template, &v)?), from_timestamp: 0.0 });
        }
        episodes.push(Episode {
            episode_index: e.episode_index,
            length: e.length,
            tasks: e.tasks,
            data_path,
            from_index: next,
            to_index: next + e.length,
            videos,
        });
        next += e.length;
    }
    Ok(DatasetMeta { root: root.to_path_buf(), version: Version::V2, info, tasks, episodes })
}
