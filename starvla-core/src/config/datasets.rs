//! `datasets:` — the VLA (LeRobot mixture) and VLM (LLaVA json) data sources.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::lenient::bool_lenient;
use crate::normalize::NormMode;

/// `datasets:`
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetsConfig {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vla_data: Option<VlaDataConfig>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vlm_data: Option<VlmDataConfig>,
}

/// `datasets.vla_data:`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VlaDataConfig {
    /// StarVLA's loader module name; only `lerobot_datasets` exists.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dataset_py: Option<String>,
    /// Root under which the mixture's dataset directories live.
    #[serde(default)]
    pub data_root_dir: String,
    /// Name of a mixture (registry file or built-in).
    #[serde(default)]
    pub data_mix: String,
    #[serde(default = "default_vla_batch")]
    pub per_device_batch_size: usize,
    /// Prompt template with `{instruction}`; the bare instruction when absent.
    #[serde(default, rename = "CoT_prompt", skip_serializing_if = "Option::is_none")]
    pub cot_prompt: Option<String>,
    #[serde(default, deserialize_with = "bool_lenient")]
    pub include_state: bool,
    /// Resize camera images to `[H, W]` before the processor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obs_image_size: Option<[usize; 2]>,
    /// `abs` (pad past the episode end with the last action) or `delta` (pad with zeros).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_mode: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_mode_apply_keys: Option<Vec<String>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_mode_state_map: Option<BTreeMap<String, String>>,
    /// Normalisation of actions (default `q99`) and states (default `min_max`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_norm: Option<NormMode>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state_norm: Option<NormMode>,
    /// Drop frames where the robot does not move.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delete_pause_frame: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num_workers: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prefetch_factor: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub balance_dataset_weights: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub balance_trajectory_weights: Option<bool>,
    /// `v2.0`, `v2.1` or `v3.0`; detected from `meta/info.json` when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lerobot_version: Option<String>,
    /// `[C, H, W]` the deployment side resizes to.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub default_image_resolution: Option<Vec<usize>>,
}

fn default_vla_batch() -> usize {
    16
}

/// The camera size the data pipeline resizes to when `obs_image_size` is absent (StarVLA resizes
/// every image to 224x224).
pub const DEFAULT_OBS_IMAGE_SIZE: [usize; 2] = [224, 224];

impl VlaDataConfig {
    /// The one place the default normalisation modes are decided: `action_norm` (default `q99`)
    /// and `state_norm` (default `min_max`), for training, serving and evaluation alike.
    pub fn norm_modes(&self) -> (NormMode, NormMode) {
        (self.action_norm.unwrap_or(NormMode::Q99), self.state_norm.unwrap_or(NormMode::MinMax))
    }

    /// `[H, W]` the camera images are resized to: `obs_image_size`, else [`DEFAULT_OBS_IMAGE_SIZE`].
    pub fn image_size(&self) -> [usize; 2] {
        self.obs_image_size.unwrap_or(DEFAULT_OBS_IMAGE_SIZE)
    }
}

/// `datasets.vlm_data:`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VlmDataConfig {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dataset_py: Option<String>,
    /// Only `llava_json`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dataformat: Option<String>,
    /// Comma-separated dataset names.
    #[serde(default)]
    pub dataset_use: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data_root_dir: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data_flatten: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_pixels: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_pixels: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_max_length: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_type: Option<String>,
    #[serde(default = "default_vlm_batch")]
    pub per_device_batch_size: usize,
}

fn default_vlm_batch() -> usize {
    4
}
