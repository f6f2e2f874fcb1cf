//! StarVLA's `dataset_statistics.json`: per embodiment tag, statistics of `action` and `state`.
//!
//! ```json
//! {"franka": {"action": {"mean": [...], "std": [...], "max": [...], "min": [...],
//!                        "q01": [...], "q99": [...], "mask": [true, ...]},
//!             "state":  {"mean": [...], "std": [...], "max": [...], "min": [...], "q01": [...], "q99": [...]},
//!             "num_transitions": 123456, "num_trajectories": 1693}}
//! ```
//! Fields are written in that order; fields we do not know are kept and written back, so a file
//! read and saved again loses nothing.

use indexmap::IndexMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::atomic::write_atomic;
use crate::error::{Error, Result};

/// Statistics of one key (`action` or `state`), one value per dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyStats {
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    pub max: Vec<f64>,
    pub min: Vec<f64>,
    pub q01: Vec<f64>,
    pub q99: Vec<f64>,
    /// `false` for dimensions that are not normalised (StarVLA: binary gripper dims).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask: Option<Vec<bool>>,
    /// Anything else the file carried (kept for a lossless round trip).
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

impl KeyStats {
    /// Number of dimensions.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Checks that every vector has the same length; `what` names the key in errors.
    pub fn validate(&self, what: &str) -> Result<()> {
        let d = self.dim();
        let fields: [(&str, usize); 5] =
            [("std", self.std.len()), ("max", self.max.len()), ("min", self.min.len()), ("q01", self.q01.len()), ("q99", self.q99.len())];
        for (name, len) in fields {
            if len != d {
                return Err(Error::Statistics(format!("{what}.{name} has {len} values, {what}.mean has {d}")));
            }
        }
        if let Some(m) = &self.mask
            && m.len() != d
        {
            return Err(Error::Statistics(format!("{what}.mask has {} values, {what}.mean has {d}", m.len())));
        }
        Ok(())
    }

    /// The mask, all `true` when absent.
    pub fn mask_or_all(&self) -> Vec<bool> {
        self.mask.clone().unwrap_or_else(|| vec![true; self.dim()])
    }
}

/// Statistics of one embodiment tag.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EmbodimentStats {
    pub action: KeyStats,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state: Option<KeyStats>,
    pub num_transitions: u64,
    pub num_trajectories: u64,
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// The whole file: embodiment tag -> statistics, in the file's order.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct DatasetStatistics {
    pub tags: IndexMap<String, EmbodimentStats>,
}

impl DatasetStatistics {
    /// Parses the JSON text of a statistics file; `file` names it in errors.
    pub fn from_json_str(text: &str, file: &str) -> Result<Self> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let stats: Self =
            serde_path_to_error::deserialize(de).map_err(|e| Error::Parse { file: file.to_string(), message: format!("at `{}`: {}", e.path(), e.inner()) })?;
        for (tag, s) in &stats.tags {
            s.action.validate(&format!("{tag}.action")).map_err(|e| Error::Parse { file: file.to_string(), message: e.to_string() })?;
            if let Some(st) = &s.state {
                st.validate(&format!("{tag}.state")).map_err(|e| Error::Parse { file: file.to_string(), message: e.to_string() })?;
            }
        }
        Ok(stats)
    }

    /// Reads a `dataset_statistics.json`.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_json_str(&text, &path.display().to_string())
    }

    /// JSON text, indented like StarVLA's `json.dump(..., indent=2)`.
    pub fn to_json_string(&self) -> String {
        serde_json::to_string_pretty(self).expect("statistics serialise")
    }

    /// Writes the file atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        write_atomic(path, self.to_json_string().as_bytes())
    }

    /// The statistics of `tag`, or an error listing the tags there are.
    pub fn get(&self, tag: &str) -> Result<&EmbodimentStats> {
        self.tags.get(tag).ok_or_else(|| Error::Unknown {
            kind: "embodiment tag (unnorm_key)",
            name: tag.to_string(),
            known: self.tags.keys().cloned().collect::<Vec<_>>().join(", "),
        })
    }

    /// The only tag, when there is exactly one (StarVLA's default `unnorm_key`).
    pub fn single_tag(&self) -> Option<&str> {
        (self.tags.len() == 1).then(|| self.tags.keys().next().unwrap().as_str())
    }
}

/// Merges the statistics of several datasets of one embodiment: min/max/q01/q99 take the
/// extremes (q01 = min of q01s, q99 = max of q99s), mean is weighted by transitions and std is
/// the pooled standard deviation (within- plus between-dataset variance).
pub fn merge_key_stats(parts: &[(&KeyStats, u64)]) -> Result<KeyStats> {
    let Some((first, _)) = parts.first() else {
        return Err(Error::Statistics("nothing to merge".into()));
    };
    let d = first.dim();
    for (i, (p, _)) in parts.iter().enumerate() {
        if p.dim() != d {
            return Err(Error::Statistics(format!("dataset {i} has {} dims, dataset 0 has {d}", p.dim())));
        }
        if p.mask_or_all() != first.mask_or_all() {
            return Err(Error::Statistics(format!("dataset {i} masks different dimensions than dataset 0")));
        }
    }
    let total: f64 = parts.iter().map(|(_, n)| *n as f64).sum();
    let weight = |n: u64| {
        if total > 0.0 { n as f64 / total } else { 1.0 / parts.len() as f64 }
    };
    let fold = |pick: fn(&KeyStats) -> &Vec<f64>, f: fn(f64, f64) -> f64| -> Vec<f64> {
        (0..d).map(|j| parts.iter().map(|(p, _)| pick(p)[j]).reduce(f).unwrap()).collect()
    };
    let mean: Vec<f64> = (0..d).map(|j| parts.iter().map(|(p, n)| weight(*n) * p.mean[j]).sum()).collect();
    let std: Vec<f64> =
        (0..d).map(|j| parts.iter().map(|(p, n)| weight(*n) * (p.std[j].powi(2) + (p.mean[j] - mean[j]).powi(2))).sum::<f64>().sqrt()).collect();
    Ok(KeyStats {
        mean,
        std,
        max: fold(|s| &s.max, f64::max),
        min: fold(|s| &s.min, f64::min),
        q01: fold(|s| &s.q01, f64::min),
        q99: fold(|s| &s.q99, f64::max),
        mask: first.mask.clone(),
        extra: Default::default(),
    })
}

/// Merges several embodiments' statistics of one tag (see [`merge_key_stats`]).
pub fn merge_embodiment_stats(parts: &[&EmbodimentStats]) -> Result<EmbodimentStats> {
    let actions: Vec<_> = parts.iter().map(|p| (&p.action, p.num_transitions)).collect();
    let states: Vec<_> = parts.iter().filter_map(|p| p.state.as_ref().map(|s| (s, p.num_transitions))).collect();
    if !states.is_empty() && states.len() != parts.len() {
        return Err(Error::Statistics("some datasets of the tag have state statistics and some do not".into()));
    }
    Ok(EmbodimentStats {
        action: merge_key_stats(&actions)?,
        state: if states.is_empty() { None } else { Some(merge_key_stats(&states)?) },
        num_transitions: parts.iter().map(|p| p.num_transitions).sum(),
        num_trajectories: parts.iter().map(|p| p.num_trajectories).sum(),
        extra: Default::default(),
    })
}
