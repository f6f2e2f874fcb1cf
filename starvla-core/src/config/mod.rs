//! StarVLA's training YAML as typed structs.
//!
//! Loading runs in five steps, so that a file and a command-line override are checked alike:
//! YAML -> tree, `--a.b value` overrides applied to the tree, StarVLA keys that have no effect set
//! aside (each one reported in [`TrainConfig::ignored`]), typed deserialisation in which any other
//! unknown key is an error naming its full dotted path, then `framework.action_model`: the keys
//! every head shares and the section of the head `framework.name` uses ([`action_model`]).

pub mod action_model;
pub mod datasets;
pub mod framework;
pub mod lenient;
pub mod lora;
pub mod overrides;
pub mod trainer;

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::Value;

pub use action_model::{
    ActionModelConfig, AttentionMode, DiffusionModelConfig, FastConfig, FlowConfig, HeadConfig, HeadFamily, OftConfig, PrefixSchedule, RtcMode, RtcOptions,
};
pub use datasets::{DatasetsConfig, VlaDataConfig, VlmDataConfig};
pub use framework::{FrameworkConfig, QwenVlConfig, VitConfig};
pub use lora::{LoraConfig, LoraSave};
pub use overrides::{Override, apply_override, parse_override_args};
pub use trainer::{LossScale, OptimizerConfig, Schedule, SchedulerKwargs, SchedulerType, SimEvalConfig, TrainerConfig};

use crate::error::{Error, Result};

/// Keys StarVLA configs and launchers carry that change nothing here, with the reason. They are
/// accepted (real configs must load) and listed back to the user; every other key is typed.
pub const IGNORED_KEYS: &[(&str, &str)] = &[
    ("wandb_entity", "experiment tracking: starvla writes metrics.jsonl"),
    ("wandb_project", "experiment tracking: starvla writes metrics.jsonl"),
    ("trackers", "experiment tracking: starvla writes metrics.jsonl"),
    ("is_debug", "debugger attach is Python-only"),
    ("version_id", "StarVLA config-compat stamp"),
    ("output_dir", "derived: run_root_dir/run_id"),
    ("config_yaml", "derived at run time"),
    ("framework.dino", "used only by StarVLA's InternVLA-M1/QwenDual frameworks"),
    ("framework.reduce_in_full_precision", "read by nothing in StarVLA"),
    ("trainer.weight_decay", "read by nothing in StarVLA; trainer.optimizer.weight_decay is used"),
    ("trainer.gradient_checkpointing", "read by nothing in StarVLA"),
    ("trainer.epochs", "read by nothing in StarVLA; training runs max_train_steps"),
    ("trainer.warmup_ratio", "read by nothing in StarVLA; num_warmup_steps is used"),
    ("trainer.resume_epoch", "read by nothing in StarVLA"),
    ("trainer.resume_step", "read by nothing in StarVLA; is_resume restores the step"),
    ("trainer.enable_gradient_checkpointing", "read by nothing in StarVLA"),
    ("trainer.enable_mixed_precision_training", "read by nothing in StarVLA"),
    ("trainer.vla_data", "a typo in StarVLA launch scripts (trainer.vla_data.video_backend)"),
    ("datasets.vla_data.action_type", "read by nothing in StarVLA training"),
    ("datasets.vla_data.CoT_answer", "read by none of the frameworks built here (StarVLA's grounding answers)"),
    ("datasets.vla_data.load_all_data_for_training", "read by nothing in StarVLA"),
    ("datasets.vla_data.sequential_step_sampling", "read by nothing in StarVLA"),
    ("datasets.vla_data.default_prompt", "read by nothing in StarVLA"),
    ("datasets.vla_data.obs", "read by nothing in StarVLA"),
    ("datasets.vla_data.image_size", "read by nothing in StarVLA; obs_image_size is used"),
    ("datasets.vla_data.video_backend", "starvla has one video decoder"),
    ("datasets.vla_data.persistent_workers", "PyTorch DataLoader option"),
    ("datasets.vla_data.pin_memory", "PyTorch DataLoader option"),
    ("datasets.vlm_data.eval_dataset", "read by nothing in StarVLA"),
    ("datasets.vlm_data.base_interval", "used only by StarVLA's VLN trainer"),
    ("datasets.vlm_data.data_packing", "sequence packing is not implemented"),
];

/// The whole training config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub framework: FrameworkConfig,
    #[serde(default)]
    pub datasets: DatasetsConfig,
    #[serde(default)]
    pub trainer: TrainerConfig,
    /// Low-rank adapters (absent: full fine-tuning).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lora: Option<LoraConfig>,
    #[serde(default = "d_seed")]
    pub seed: u64,
    #[serde(default = "d_root")]
    pub run_root_dir: String,
    #[serde(default = "d_run_id")]
    pub run_id: String,
    /// Keys that were present but have no effect here (dotted path, reason).
    #[serde(skip)]
    pub ignored: Vec<(String, String)>,
    /// The merged tree (file + overrides), as written to `config.full.yaml`.
    #[serde(skip)]
    pub full_tree: Value,
    /// The file it was read from, for errors found later (building the model names it too).
    #[serde(skip)]
    pub source: String,
}

fn d_seed() -> u64 {
    42
}
fn d_root() -> String {
    "runs".into()
}
fn d_run_id() -> String {
    "starvla".into()
}

/// Parses YAML text into a JSON-like tree; `file` names it in errors.
pub fn yaml_to_tree(text: &str, file: &str) -> Result<Value> {
    let tree: Value = serde_saphyr::from_str(text).map_err(|e| Error::Parse { file: file.to_string(), message: e.to_string() })?;
    Ok(if tree.is_null() { Value::Object(Default::default()) } else { tree })
}

/// Types `tree`, the value at the dotted path `at` (`""`: the root) of `file`; an error names the
/// full path of the offending key, an unknown field included.
pub(crate) fn typed<T: DeserializeOwned>(tree: Value, at: &str, file: &str) -> Result<T> {
    serde_path_to_error::deserialize(tree).map_err(|e| {
        // serde reports an unknown field at its parent's path: put the field on the path.
        let path = e.path().to_string();
        let inner = e.inner().to_string();
        let key = match (at, path.as_str()) {
            ("", ".") => "<root>".to_string(),
            (at, ".") => at.to_string(),
            ("", path) => path.to_string(),
            (at, path) => format!("{at}.{path}"),
        };
        let message = if inner.starts_with("unknown field") { format!("unknown key ({inner})") } else { inner };
        Error::config(file, key, message)
    })
}

/// Removes `dotted` from the tree, returning whether it was there.
fn take_path(tree: &mut Value, dotted: &str) -> bool {
    let mut parts: Vec<&str> = dotted.split('.').collect();
    let last = parts.pop().unwrap();
    let mut node = tree;
    for p in parts {
        match node.get_mut(p) {
            Some(n) => node = n,
            None => return false,
        }
    }
    node.as_object_mut().is_some_and(|m| m.remove(last).is_some())
}

impl TrainConfig {
    /// From YAML text; `file` names the source in errors.
    pub fn from_yaml_str(text: &str, file: &str) -> Result<Self> {
        Self::from_yaml_with_overrides(text, file, &[])
    }

    /// Reads a YAML file.
    pub fn load(path: &Path, overrides: &[Override]) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_yaml_with_overrides(&text, &path.display().to_string(), overrides)
    }

    /// From YAML text with overrides applied before typing.
    pub fn from_yaml_with_overrides(text: &str, file: &str, overrides: &[Override]) -> Result<Self> {
        let mut tree = yaml_to_tree(text, file)?;
        for ov in overrides {
            apply_override(&mut tree, ov)?;
        }
        Self::from_tree(tree, file)
    }

    /// Types a tree; unknown keys are errors naming their full dotted path.
    pub fn from_tree(tree: Value, file: &str) -> Result<Self> {
        if !tree.is_object() {
            return Err(Error::config(file, "<root>", "the config must be a map"));
        }
        // The framework first: its name decides which keys its head has.
        let family = match tree.get("framework").map(|f| f.get("name")) {
            Some(Some(Value::String(name))) => Some(framework::check_framework_name(name).map_err(|m| Error::config(file, "framework.name", m))?),
            Some(Some(other)) => return Err(Error::config(file, "framework.name", format!("must be a framework's name, got {other}"))),
            Some(None) => return Err(Error::config(file, "framework.name", "is missing: it names the framework to build")),
            None => None, // reported as missing by the typed pass
        };
        let full_tree = tree.clone();
        let mut typed_tree = tree;
        let mut ignored = Vec::new();
        for (key, why) in IGNORED_KEYS {
            if take_path(&mut typed_tree, key) {
                ignored.push((key.to_string(), why.to_string()));
            }
        }
        let action_model = typed_tree.get_mut("framework").and_then(|f| f.as_object_mut()).and_then(|f| f.remove("action_model")).unwrap_or(Value::Null);
        let mut cfg: TrainConfig = typed(typed_tree, "", file)?;
        if let Some(family) = family {
            cfg.framework.action_model = ActionModelConfig::from_tree(action_model, &cfg.framework.name, family, file, &mut ignored)?;
        }
        cfg.ignored = ignored;
        cfg.full_tree = full_tree;
        cfg.source = file.to_string();
        cfg.validate(file)?;
        Ok(cfg)
    }

    fn validate(&self, file: &str) -> Result<()> {
        self.trainer.validate().map_err(|e| match e {
            Error::Config { key, message, .. } => Error::config(file, key, message),
            other => other,
        })?;
        let am = &self.framework.action_model;
        if am.action_dim == 0 {
            return Err(Error::config(file, "framework.action_model.action_dim", "must be at least 1"));
        }
        if let Some(m) = am.max_action_dim
            && m < am.action_dim
        {
            return Err(Error::config(file, "framework.action_model.max_action_dim", format!("{m} is smaller than action_dim {}", am.action_dim)));
        }
        Ok(())
    }

    /// `run_root_dir/run_id`.
    pub fn run_dir(&self) -> std::path::PathBuf {
        Path::new(&self.run_root_dir).join(&self.run_id)
    }

    /// The resolved config (every key with its value in effect) as YAML: `config.yaml`.
    pub fn to_yaml(&self) -> String {
        serde_saphyr::to_string(self).expect("config serialises")
    }

    /// The merged input tree as YAML: `config.full.yaml`.
    pub fn full_yaml(&self) -> String {
        serde_saphyr::to_string(&self.full_tree).expect("tree serialises")
    }

    /// One line per ignored key, for the log.
    pub fn ignored_report(&self) -> Vec<String> {
        self.ignored.iter().map(|(k, why)| format!("config key `{k}` has no effect here: {why}")).collect()
    }
}
