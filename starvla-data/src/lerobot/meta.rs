//! `meta/info.json` and the episode index shared by every LeRobot version.
//!
//! The readers of each layout ([`super::v2`], [`super::v3`]) turn their files into one
//! [`DatasetMeta`]: the schema, the tasks, and per episode where its frames and videos are.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use indexmap::IndexMap;
use serde::Deserialize;
use starvla_core::{Error, Result};

/// The layout versions we read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Version {
    /// v2.0 and v2.1: one parquet and one mp4 per episode, jsonl metadata.
    V2,
    /// v3.0: many episodes per file, parquet metadata.
    V3,
}

/// One feature of `info.json`.
#[derive(Debug, Clone, Deserialize)]
pub struct Feature {
    pub dtype: String,
    #[serde(default)]
    pub shape: Vec<usize>,
    #[serde(default)]
    pub names: serde_json::Value,
    #[serde(default)]
    pub info: Option<serde_json::Value>,
}

impl Feature {
    /// Number of scalars per frame (product of the shape; 1 for `[]` or `[1]`).
    pub fn numel(&self) -> usize {
        self.shape.iter().product::<usize>().max(1)
    }

    pub fn is_video(&self) -> bool {
        self.dtype == "video"
    }

    pub fn is_image(&self) -> bool {
        self.dtype == "image"
    }

    /// `(height, width)` of an image/video feature (shape `[H, W, C]`, or `[C, H, W]` when its
    /// names say so).
    pub fn image_hw(&self) -> Option<(usize, usize)> {
        if self.shape.len() != 3 {
            return None;
        }
        let first = self.names.get(0).and_then(|v| v.as_str());
        if first == Some("channels") || first == Some("channel") { Some((self.shape[1], self.shape[2])) } else { Some((self.shape[0], self.shape[1])) }
    }

    /// Whether the feature is a numeric column of the data parquet.
    pub fn is_numeric(&self) -> bool {
        matches!(self.dtype.as_str(), "float32" | "float64" | "float16" | "int64" | "int32" | "int16" | "int8" | "uint8" | "bool")
    }
}

/// `meta/info.json` (the keys we use; the file may carry more).
#[derive(Debug, Clone, Deserialize)]
pub struct Info {
    pub codebase_version: String,
    pub fps: f64,
    #[serde(default)]
    pub robot_type: Option<String>,
    #[serde(default)]
    pub total_episodes: usize,
    #[serde(default)]
    pub total_frames: usize,
    #[serde(default)]
    pub total_tasks: usize,
    #[serde(default = "default_chunks_size")]
    pub chunks_size: usize,
    pub data_path: String,
    #[serde(default)]
    pub video_path: Option<String>,
    pub features: IndexMap<String, Feature>,
}

fn default_chunks_size() -> usize {
    1000
}

impl Info {
    /// Reads `<root>/meta/info.json`.
    pub fn load(root: &Path) -> Result<Self> {
        let path = root.join("meta/info.json");
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let de = &mut serde_json::Deserializer::from_str(&text);
        serde_path_to_error::deserialize(de)
            .map_err(|e| Error::Parse { file: path.display().to_string(), message: format!("at `{}`: {}", e.path(), e.inner()) })
    }

    /// `v2.0`/`v2.1` -> V2, `v3.0` -> V3; anything else is an error naming the file.
    pub fn version(&self, root: &Path) -> Result<Version> {
        match self.codebase_version.as_str() {
            "v2.0" | "v2.1" => Ok(Version::V2),
            "v3.0" => Ok(Version::V3),
            other => Err(Error::Parse {
                file: root.join("meta/info.json").display().to_string(),
                message: format!("codebase_version `{other}` is not supported (v2.0, v2.1, v3.0 are)"),
            }),
        }
    }

    /// Video features in `info.json` order.
    pub fn video_keys(&self) -> Vec<String> {
        self.features.iter().filter(|(_, f)| f.is_video()).map(|(k, _)| k.clone()).collect()
    }

    pub fn feature(&self, key: &str, root: &Path) -> Result<&Feature> {
        self.features.get(key).ok_or_else(|| Error::Unknown {
            kind: "feature",
            name: format!("{key} (in {})", root.join("meta/info.json").display()),
            known: self.features.keys().cloned().collect::<Vec<_>>().join(", "),
        })
    }
}

/// Fills a LeRobot path template (`{episode_chunk:03d}`, `{chunk_index:03d}`, `{video_key}` ...).
pub fn fill_template(template: &str, values: &BTreeMap<&str, String>) -> Result<String> {
    let mut out = String::new();
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        let close = rest[open..].find('}').ok_or_else(|| Error::Input(format!("unclosed `{{` in path template `{template}`")))? + open;
        let field = &rest[open + 1..close];
        let (name, spec) = field.split_once(':').unwrap_or((field, ""));
        let value = values.get(name).ok_or_else(|| Error::Input(format!("path template `{template}` uses unknown field `{name}`")))?;
        let width: usize = spec.trim_start_matches('0').trim_end_matches('d').parse().unwrap_or(0);
        if spec.starts_with('0') && value.parse::<i64>().is_ok() {
            out.push_str(&format!("{:0>width$}", value, width = width));
        } else {
            out.push_str(value);
        }
        rest = &rest[close + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

/// Where one camera of one episode is.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeVideo {
    pub path: PathBuf,
    /// Offset of the episode's first frame in the (possibly concatenated) mp4, seconds.
    pub from_timestamp: f64,
}

/// One episode: its frames in the global index and where its files are.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    pub episode_index: i64,
    pub length: usize,
    pub tasks: Vec<String>,
    /// The parquet file holding its frames.
    pub data_path: PathBuf,
    /// Global frame index range `[from, to)` (the `index` column).
    pub from_index: usize,
    pub to_index: usize,
    /// Per video key.
    pub videos: IndexMap<String, EpisodeVideo>,
}

/// Everything the metadata says, whatever the version.
#[derive(Debug, Clone)]
pub struct DatasetMeta {
    pub root: PathBuf,
    pub version: Version,
    pub info: Info,
    /// `task_index` -> task string.
    pub tasks: BTreeMap<i64, String>,
    /// Sorted by `from_index`.
    pub episodes: Vec<Episode>,
}

impl DatasetMeta {
    /// Total frames over the episodes.
    pub fn num_frames(&self) -> usize {
        self.episodes.last().map_or(0, |e| e.to_index)
    }

    /// The episode holding global frame `index` (binary search).
    pub fn episode_of(&self, index: usize) -> Result<&Episode> {
        let pos = self.episodes.partition_point(|e| e.to_index <= index);
        match self.episodes.get(pos) {
            Some(e) if e.from_index <= index => Ok(e),
            _ => Err(Error::Input(format!("{}: frame index {index} is out of range (0..{})", self.root.display(), self.num_frames()))),
        }
    }

    /// The task string of `task_index`, or an error naming the tasks file.
    pub fn task(&self, task_index: i64, episode: i64) -> Result<&str> {
        self.tasks.get(&task_index).map(|s| s.as_str()).ok_or_else(|| Error::Parse {
            file: self.root.join("meta").display().to_string(),
            message: format!("episode {episode}: task_index {task_index} is not in the tasks table"),
        })
    }

    /// Checks that episodes are contiguous and their lengths add up to the global index.
    pub fn check_contiguous(&self) -> Result<()> {
        let mut next = 0;
        for e in &self.episodes {
            if e.from_index != next || e.to_index != e.from_index + e.length {
                return Err(Error::Parse {
                    file: self.root.join("meta").display().to_string(),
                    message: format!(
                        "episode {}: frames [{}, {}) with length {} do not follow the previous episode (expected start {next})",
                        e.episode_index, e.from_index, e.to_index, e.length
                    ),
                });
            }
            next = e.to_index;
        }
        Ok(())
    }
}
