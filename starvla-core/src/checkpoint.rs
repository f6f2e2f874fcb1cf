//! StarVLA's run layout, plus what a full resume needs:
//!
//! ```text
//! <run>/config.yaml                              resolved config (every key in effect)
//! <run>/config.full.yaml                         the merged input (file + overrides)
//! <run>/dataset_statistics.json                  per embodiment tag
//! <run>/checkpoints/steps_<N>_model.safetensors  weights, PyTorch/HF names and layout
//! <run>/checkpoints/steps_<N>_train_state.safetensors  optimizer moments (resume)
//! <run>/checkpoints/steps_<N>_train_state.json   step, scheduler, data cursor, RNG (resume)
//! <run>/summary.jsonl                            {"steps": N} per completed save
//! ```
//!
//! Every file is written atomically, and `summary.jsonl` is written last: a checkpoint exists
//! once its line is there. A save interrupted at any point leaves the previous checkpoint (the
//! last line) complete and loadable.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::atomic::write_atomic;
use crate::config::TrainConfig;
use crate::error::{Error, Result};
use crate::statistics::DatasetStatistics;
use crate::tensor_io::{HostTensor, TensorSource, to_safetensors_bytes};

/// Resume state besides the weights: the optimizer's tensors plus JSON metadata the trainer
/// defines (step, scheduler position, data cursor, RNG state).
#[derive(Debug, Clone, Default)]
pub struct TrainState {
    pub tensors: BTreeMap<String, HostTensor>,
    pub meta: serde_json::Value,
}

/// One line of `summary.jsonl`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SummaryLine {
    pub steps: u64,
}

/// A run directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// Opens (and creates) the run directory.
    pub fn create(root: impl Into<PathBuf>) -> Result<Self> {
        let root = root.into();
        let ckpt = root.join("checkpoints");
        std::fs::create_dir_all(&ckpt).map_err(|e| Error::io(&ckpt, e))?;
        Ok(Self { root })
    }

    /// Opens an existing run directory (it must hold `summary.jsonl` or `checkpoints/`).
    pub fn open(root: impl Into<PathBuf>) -> Result<Self> {
        let root = root.into();
        if !root.join("checkpoints").is_dir() {
            return Err(Error::Checkpoint { file: root.display().to_string(), message: "not a starvla run directory (no checkpoints/)".into() });
        }
        Ok(Self { root })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn model_path(&self, step: u64) -> PathBuf {
        self.root.join("checkpoints").join(format!("steps_{step}_model.safetensors"))
    }

    pub fn state_tensors_path(&self, step: u64) -> PathBuf {
        self.root.join("checkpoints").join(format!("steps_{step}_train_state.safetensors"))
    }

    pub fn state_meta_path(&self, step: u64) -> PathBuf {
        self.root.join("checkpoints").join(format!("steps_{step}_train_state.json"))
    }

    pub fn summary_path(&self) -> PathBuf {
        self.root.join("summary.jsonl")
    }

    pub fn statistics_path(&self) -> PathBuf {
        self.root.join("dataset_statistics.json")
    }

    /// Writes `config.yaml` (resolved) and `config.full.yaml` (merged input).
    pub fn write_config(&self, cfg: &TrainConfig) -> Result<()> {
        write_atomic(&self.root.join("config.yaml"), cfg.to_yaml().as_bytes())?;
        write_atomic(&self.root.join("config.full.yaml"), cfg.full_yaml().as_bytes())
    }

    /// Reads back `config.yaml`.
    pub fn read_config(&self) -> Result<TrainConfig> {
        TrainConfig::load(&self.root.join("config.yaml"), &[])
    }

    pub fn write_statistics(&self, stats: &DatasetStatistics) -> Result<()> {
        stats.save(&self.statistics_path())
    }

    pub fn read_statistics(&self) -> Result<DatasetStatistics> {
        DatasetStatistics::load(&self.statistics_path())
    }

    /// Saves the checkpoint of `step`: weights, then resume state, then the summary line.
    pub fn save_checkpoint(&self, step: u64, model: &BTreeMap<String, HostTensor>, state: Option<&TrainState>) -> Result<()> {
        let meta = std::collections::HashMap::from([("format".to_string(), "pt".to_string()), ("starvla_step".to_string(), step.to_string())]);
        write_atomic(&self.model_path(step), &to_safetensors_bytes(model, Some(meta))?)?;
        if let Some(state) = state {
            write_atomic(&self.state_tensors_path(step), &to_safetensors_bytes(&state.tensors, None)?)?;
            let json = serde_json::to_vec_pretty(&state.meta).expect("json");
            write_atomic(&self.state_meta_path(step), &json)?;
        }
        let mut lines = self.summary()?;
        lines.retain(|l| l.steps != step);
        lines.push(SummaryLine { steps: step });
        let text: String = lines.iter().map(|l| serde_json::to_string(l).expect("json") + "\n").collect();
        write_atomic(&self.summary_path(), text.as_bytes())
    }

    /// The lines of `summary.jsonl` (empty when there is none yet).
    pub fn summary(&self) -> Result<Vec<SummaryLine>> {
        let path = self.summary_path();
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(Error::io(&path, e)),
        };
        text.lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .map(|(i, l)| serde_json::from_str(l).map_err(|e| Error::Parse { file: format!("{}:{}", path.display(), i + 1), message: e.to_string() }))
            .collect()
    }

    /// The newest completed checkpoint step whose weights exist.
    pub fn latest_step(&self) -> Result<Option<u64>> {
        Ok(self.summary()?.iter().map(|l| l.steps).filter(|&s| self.model_path(s).is_file()).max())
    }

    /// The weights of `step`.
    pub fn load_model(&self, step: u64) -> Result<TensorSource> {
        TensorSource::from_file(&self.model_path(step))
    }

    /// The resume state of `step`.
    pub fn load_train_state(&self, step: u64) -> Result<TrainState> {
        let tensors_path = self.state_tensors_path(step);
        let meta_path = self.state_meta_path(step);
        let src = TensorSource::from_file(&tensors_path)?;
        let tensors = src.names().map(|n| (n.to_string(), src.get(n).unwrap().clone())).collect();
        let text = std::fs::read(&meta_path).map_err(|e| Error::io(&meta_path, e))?;
        let meta = serde_json::from_slice(&text).map_err(|e| Error::Parse { file: meta_path.display().to_string(), message: e.to_string() })?;
        Ok(TrainState { tensors, meta })
    }
}

/// Finds the weights file of a checkpoint given as a file, a `checkpoints/` folder or a run
/// directory (then the latest step).
pub fn resolve_weights(path: &Path) -> Result<PathBuf> {
    if path.is_file() {
        return Ok(path.to_path_buf());
    }
    let run = if path.file_name().is_some_and(|n| n == "checkpoints") { path.parent().unwrap_or(path).to_path_buf() } else { path.to_path_buf() };
    let dir = RunDir::open(&run)?;
    let step = dir
        .latest_step()?
        .ok_or_else(|| Error::Checkpoint { file: run.display().to_string(), message: "the run has no completed checkpoint (summary.jsonl is empty)".into() })?;
    Ok(dir.model_path(step))
}
