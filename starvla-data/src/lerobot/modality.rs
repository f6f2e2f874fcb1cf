//! Which columns make the state, the action and the cameras of a sample.
//!
//! GR00T-style `meta/modality.json` (what StarVLA's recipes ship) when present:
//! ```json
//! {"state":  {"x": {"start": 0, "end": 1}, "gripper": {"start": 6, "end": 8}},
//!  "action": {"xyz": {"start": 0, "end": 3, "absolute": false}},
//!  "video":  {"primary_image": {"original_key": "observation.images.image"}},
//!  "annotation": {"human.task_description": {"original_key": "task_index"}}}
//! ```
//! Slices are concatenated in file order; `original_key` defaults to `observation.state`,
//! `action` and `observation.images.<name>`. Without the file the keys come from `info.json`:
//! `observation.state` (when present), `action`, and every video feature in order.

use std::path::Path;

use indexmap::IndexMap;
use serde::Deserialize;
use starvla_core::{Error, Result};

use super::meta::Info;

/// Columns `[start, end)` of the parquet column `key`.
#[derive(Debug, Clone, PartialEq)]
pub struct Slice {
    pub name: String,
    pub key: String,
    pub start: usize,
    pub end: usize,
    /// modality.json's `absolute` of an action slice: `false` pads the chunk with zeros past the
    /// episode end, `true` with the last value; `None` follows the sample's action mode.
    pub absolute: Option<bool>,
}

/// The sample layout of one dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct KeySpec {
    pub state: Vec<Slice>,
    pub action: Vec<Slice>,
    /// Video (or image) feature keys, in camera order.
    pub cameras: Vec<String>,
    /// Whether the file came from `meta/modality.json`.
    pub from_modality_json: bool,
    /// The integer column that indexes the tasks table for the instruction: the first
    /// modality.json `annotation` entry's `original_key` (GR00T style), else `task_index`.
    pub instruction_key: String,
}

impl KeySpec {
    pub fn state_dim(&self) -> usize {
        self.state.iter().map(|s| s.end - s.start).sum()
    }

    pub fn action_dim(&self) -> usize {
        self.action.iter().map(|s| s.end - s.start).sum()
    }

    /// From `meta/modality.json` when it exists, else from the features of `info`. Cameras whose
    /// key contains `wrist` go last (stable), as StarVLA orders images: `[primary..., wrist...]`.
    pub fn load(root: &Path, info: &Info) -> Result<Self> {
        let mut spec = Self::load_unordered(root, info)?;
        spec.cameras.sort_by_key(|k| k.contains("wrist"));
        Ok(spec)
    }

    fn load_unordered(root: &Path, info: &Info) -> Result<Self> {
        let path = root.join("meta/modality.json");
        if path.exists() {
            return Self::from_modality(&path, info);
        }
        let whole = |key: &str| -> Vec<Slice> {
            info.features.get(key).map_or(Vec::new(), |f| vec![Slice { name: key.to_string(), key: key.to_string(), start: 0, end: f.numel(), absolute: None }])
        };
        let action = whole("action");
        if action.is_empty() {
            return Err(Error::Parse {
                file: root.join("meta/info.json").display().to_string(),
                message: "has no `action` feature and there is no meta/modality.json naming one".into(),
            });
        }
        // Image features (frames stored in the parquet) are cameras too; reading them is refused
        // with a clear error at sample time rather than dropping the camera silently.
        let cameras = info.features.iter().filter(|(_, f)| f.is_video() || f.is_image()).map(|(k, _)| k.clone()).collect();
        Ok(Self { state: whole("observation.state"), action, cameras, from_modality_json: false, instruction_key: "task_index".into() })
    }

    fn from_modality(path: &Path, info: &Info) -> Result<Self> {
        #[derive(Deserialize)]
        struct Entry {
            #[serde(default)]
            start: Option<usize>,
            #[serde(default)]
            end: Option<usize>,
            #[serde(default)]
            original_key: Option<String>,
            #[serde(default)]
            absolute: Option<bool>,
        }
        #[derive(Deserialize)]
        struct File {
            #[serde(default)]
            state: IndexMap<String, Entry>,
            #[serde(default)]
            action: IndexMap<String, Entry>,
            #[serde(default)]
            video: IndexMap<String, Entry>,
            #[serde(default)]
            annotation: IndexMap<String, Entry>,
        }
        let perr = |m: String| Error::Parse { file: path.display().to_string(), message: m };
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let file: File = serde_json::from_str(&text).map_err(|e| perr(e.to_string()))?;
        let slices = |group: &str, entries: &IndexMap<String, Entry>, default_key: &str| -> Result<Vec<Slice>> {
            entries
                .iter()
                .map(|(name, e)| {
                    let key = e.original_key.clone().unwrap_or_else(|| default_key.to_string());
                    let feat = info.features.get(&key).ok_or_else(|| perr(format!("{group}.{name}: column `{key}` is not a feature of info.json")))?;
                    let (start, end) = (e.start.unwrap_or(0), e.end.unwrap_or(feat.numel()));
                    if start >= end || end > feat.numel() {
                        return Err(perr(format!("{group}.{name}: slice [{start}, {end}) does not fit `{key}` of {} values", feat.numel())));
                    }
                    Ok(Slice { name: name.clone(), key, start, end, absolute: e.absolute })
                })
                .collect()
        };
        let state = slices("state", &file.state, "observation.state")?;
        let action = slices("action", &file.action, "action")?;
        if action.is_empty() {
            return Err(perr("names no `action` slices".into()));
        }
        let mut cameras = Vec::new();
        for (name, e) in &file.video {
            let key = e.original_key.clone().unwrap_or_else(|| format!("observation.images.{name}"));
            if !info.features.get(&key).is_some_and(|f| f.is_video() || f.is_image()) {
                return Err(perr(format!("video.{name}: `{key}` is not a video or image feature of info.json")));
            }
            cameras.push(key);
        }
        let instruction_key = match file.annotation.iter().next() {
            None => "task_index".to_string(),
            Some((name, e)) => {
                let key = e.original_key.clone().unwrap_or_else(|| format!("annotation.{name}"));
                if key != "task_index" && !info.features.get(&key).is_some_and(|f| f.is_numeric()) {
                    return Err(perr(format!("annotation.{name}: `{key}` is not an integer feature of info.json")));
                }
                key
            }
        };
        Ok(Self { state, action, cameras, from_modality_json: true, instruction_key })
    }
}
