//! LeRobot v3.0 metadata: `meta/tasks.parquet` and `meta/episodes/chunk-*/file-*.parquet`.
//!
//! Many episodes share one data parquet and one mp4 per camera; an episode's frames are the rows
//! `dataset_from_index..dataset_to_index` and its video starts at `videos/<key>/from_timestamp`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use indexmap::IndexMap;
use starvla_core::{Error, Result};

use super::meta::{DatasetMeta, Episode, EpisodeVideo, Info, Version, fill_template};
use super::table::{Column, Table};

/// One camera's per-episode columns: `(key, chunk index, file index, from timestamp)`.
type VideoColumns = (String, Vec<i64>, Vec<i64>, Vec<f64>);

/// Reads the v3.0 metadata of `root`.
pub fn load(root: &Path, info: Info) -> Result<DatasetMeta> {
    let tasks = load_tasks(root)?;
    let mut files: Vec<PathBuf> = Vec::new();
    let ep_dir = root.join("meta/episodes");
    let chunks = read_dir_sorted(&ep_dir)?;
    for chunk in chunks {
        if chunk.is_dir() {
            files.extend(read_dir_sorted(&chunk)?.into_iter().filter(|p| p.extension().is_some_and(|e| e == "parquet")));
        }
    }
    if files.is_empty() {
        return Err(Error::Parse { file: ep_dir.display().to_string(), message: "no episodes parquet files (meta/episodes/chunk-*/file-*.parquet)".into() });
    }
    let video_keys = info.video_keys();
    let video_template = info.video_path.clone();
    let mut episodes = Vec::new();
    for file in &files {
        let t = Table::read(file, None)?;
        let idx = t.ints("episode_index", file)?;
        let len = t.ints("length", file)?;
        let dchunk = t.ints("data/chunk_index", file)?;
        let dfile = t.ints("data/file_index", file)?;
        let from = t.ints("dataset_from_index", file)?;
        let to = t.ints("dataset_to_index", file)?;
        let ep_tasks = match t.columns.get("tasks") {
            Some(Column::StrList(v)) => v.clone(),
            Some(Column::Str(v)) => v.iter().map(|s| vec![s.clone()]).collect(),
            _ => vec![Vec::new(); t.num_rows],
        };
        let mut vids: Vec<VideoColumns> = Vec::new();
        for key in &video_keys {
            let c = t.ints(&format!("videos/{key}/chunk_index"), file)?;
            let f = t.ints(&format!("videos/{key}/file_index"), file)?;
            let (_, ts) = t.num(&format!("videos/{key}/from_timestamp"), file)?;
            vids.push((key.clone(), c, f, ts.to_vec()));
        }
        for r in 0..t.num_rows {
            let mut values = BTreeMap::new();
            values.insert("chunk_index", dchunk[r].to_string());
            values.insert("file_index", dfile[r].to_string());
            let data_path = root.join(fill_template(&info.data_path, &values)?);
            let mut videos = IndexMap::new();
            for (key, c, f, ts) in &vids {
                let template = video_template.as_deref().ok_or_else(|| Error::Parse {
                    file: root.join("meta/info.json").display().to_string(),
                    message: format!("feature `{key}` is a video but `video_path` is null"),
                })?;
                let mut v = BTreeMap::new();
                v.insert("video_key", key.clone());
                v.insert("chunk_index", c[r].to_string());
                v.insert("file_index", f[r].to_string());
                videos.insert(key.clone(), EpisodeVideo { path: root.join(fill_template(template, &v)?), from_timestamp: ts[r] });
            }
            if to[r] < from[r] || (to[r] - from[r]) != len[r] {
                return Err(Error::Parse {
                    file: file.display().to_string(),
                    message: format!("episode {}: dataset_from_index {} .. dataset_to_index {} disagree with length {}", idx[r], from[r], to[r], len[r]),
                });
            }
            episodes.push(Episode {
                episode_index: idx[r],
                length: len[r] as usize,
                tasks: ep_tasks[r].clone(),
                data_path,
                from_index: from[r] as usize,
                to_index: to[r] as usize,
                videos,
            });
        }
    }
    episodes.sort_by_key(|e| e.from_index);
    let meta = DatasetMeta { root: root.to_path_buf(), version: Version::V3, info, tasks, episodes };
    meta.check_contiguous()?;
    Ok(meta)
}

fn read_dir_sorted(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?.filter_map(|e| e.ok().map(|e| e.path())).collect();
    v.sort();
    Ok(v)
}

/// `meta/tasks.parquet`: the task string is pandas' index column `task` (or `__index_level_0__`).
fn load_tasks(root: &Path) -> Result<BTreeMap<i64, String>> {
    let path = root.join("meta/tasks.parquet");
    let t = Table::read(&path, None)?;
    let idx = t.ints("task_index", &path)?;
    let names = ["task", "__index_level_0__"];
    let text = names
        .iter()
        .find_map(|n| match t.columns.get(*n) {
            Some(Column::Str(s)) => Some(s.clone()),
            _ => None,
        })
        .ok_or_else(|| Error::Parse { file: path.display().to_string(), message: format!("has no string column `task` (columns: {})", t.names.join(", ")) })?;
    Ok(idx.into_iter().zip(text).collect())
}
