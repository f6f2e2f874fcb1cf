//! `framework:` — which composition (`name`), its backbone (`qwenvl`, `vit`) and its action head
//! (`action_model`, [`super::action_model`]). Field names are StarVLA's; defaults that depend on
//! the head are resolved by the head, not here.

use serde::{Deserialize, Serialize};

use super::action_model::{ActionModelConfig, HeadFamily};

/// The `framework.name`s built here, aliases included, with the section of `action_model` their
/// head reads; `starvla_models::frameworks::registry` registers exactly these names, with heads of
/// these families (a test there holds the two equal). A config naming any other framework is
/// refused on its name, before the keys of its head are read: judged by a head it does not use,
/// they would give a misleading "unknown key".
pub const BUILT_FRAMEWORKS: &[(&str, HeadFamily)] = &[
    ("QwenFM", HeadFamily::Flow),
    ("QwenFast", HeadFamily::Fast),
    ("QwenGR00T", HeadFamily::Flow),
    ("QwenOFT", HeadFamily::Oft),
    ("QwenPI", HeadFamily::Flow),
    ("QwenPI_v3", HeadFamily::Flow),
    ("VitFM", HeadFamily::Flow),
    ("VitGR00T", HeadFamily::Flow),
    ("VitOFT", HeadFamily::Oft),
    ("VitPI", HeadFamily::Flow),
    ("VitPI_v3", HeadFamily::Flow),
];

/// StarVLA frameworks that are not built here, with what they are, so the refusal says so.
const STARVLA_NOT_BUILT: &[(&str, &str)] = &[
    ("CosmoPredict2GR00T", "the Cosmos-Predict2 world model with the GR00T head"),
    ("CosmoPredict2OFT", "the Cosmos-Predict2 world model with the OFT head"),
    ("CosmoPredict2PI", "the Cosmos-Predict2 world model with the PI head"),
    ("WanGR00T", "the Wan2.2 world model with the GR00T head"),
    ("WanOFT", "the Wan2.2 world model with the OFT head"),
    ("WanPI", "the Wan2.2 world model with the PI head"),
    ("ACT", "the vision-only ACT policy"),
    ("DiffusionPolicy", "the vision-only Diffusion Policy"),
    ("QwenMIP", "Qwen with the two-stage MIP action head"),
];

/// The head family of a built `framework.name`; refuses one that is not built here.
pub fn check_framework_name(name: &str) -> Result<HeadFamily, String> {
    if let Some(&(_, family)) = BUILT_FRAMEWORKS.iter().find(|(n, _)| *n == name) {
        return Ok(family);
    }
    let built = BUILT_FRAMEWORKS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ");
    Err(match STARVLA_NOT_BUILT.iter().find(|(n, _)| *n == name) {
        Some((_, what)) => format!("`{name}` ({what}) is a StarVLA framework that starvla does not build yet; built: {built}"),
        None => format!("unknown framework `{name}`; built: {built}"),
    })
}

/// `framework:`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameworkConfig {
    /// Registry name (`starvla_models::frameworks::registry`, one of [`BUILT_FRAMEWORKS`]): `VitOFT`, `VitGR00T`, `VitPI`
    /// (alias `VitFM`), `VitPI_v3` on the small ViT; `QwenOFT`, `QwenFast`, `QwenGR00T`, `QwenPI`
    /// (alias `QwenFM`), `QwenPI_v3` on Qwen3-VL.
    pub name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub qwenvl: Option<QwenVlConfig>,
    /// Typed by [`ActionModelConfig::from_tree`] (serde alone cannot know which head's keys it
    /// holds); `TrainConfig::from_tree` does so after the rest of the file.
    #[serde(skip_deserializing, default = "untyped_action_model")]
    pub action_model: ActionModelConfig,
    /// starvla's small ViT + byte-text backbone (the `Vit*` frameworks; not a StarVLA key).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vit: Option<VitConfig>,
}

/// `action_model` before [`ActionModelConfig::from_tree`] has typed it.
fn untyped_action_model() -> ActionModelConfig {
    ActionModelConfig::new(super::action_model::HeadConfig::empty(HeadFamily::Oft))
}

/// `framework.vit:` — sizes of the small ViT backbone; absent fields take its presets.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VitConfig {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image_size: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub patch_size: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num_cameras: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hidden_size: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num_layers: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num_heads: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intermediate_size: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_text_len: Option<usize>,
}

/// `framework.qwenvl:` — the vision-language backbone.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QwenVlConfig {
    /// Directory of an HF snapshot (`config.json`, safetensors, `tokenizer.json`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_vlm: Option<String>,
    /// `sdpa` / `flash_attention_2` / `eager`: all run as burn's fused attention here.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attn_implementation: Option<String>,
    /// Hidden size of the LLM (read from the snapshot when absent; must agree when given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vl_hidden_dim: Option<usize>,
    /// Number of LLM layers (read from the snapshot when absent; must agree when given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num_vl_layers: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub use_bf16: Option<bool>,
    /// Activation checkpointing (HF's `gradient_checkpointing`): training keeps only the states
    /// between the backbone's layers and recomputes each layer in the backward pass
    /// (`starvla_core::recompute`; QwenOFT, QwenGR00T, QwenPI; QwenFast keeps every activation).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub enable_gradient_checkpointing: Option<bool>,
    /// Not a StarVLA key: build the model from `base_vlm`'s `config.json`, tokenizer and processor
    /// settings with random weights instead of loading its safetensors (tests, from-scratch runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub random_init: Option<bool>,
}
