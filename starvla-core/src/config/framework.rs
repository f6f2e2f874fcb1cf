//! `framework:` — which composition (`name`), its backbone (`qwenvl`) and its action head
//! (`action_model`). Field names are StarVLA's; defaults that depend on the head are resolved by
//! the head, not here.

use serde::{Deserialize, Serialize};

use super::lenient::opt_f64_lenient;

/// The `framework.name`s built here, aliases included; `starvla_models::frameworks::registry`
/// registers exactly these (a test there holds the two equal). A config naming any other framework
/// is refused on its name, before the keys of its head are read: judged by a head it does not use,
/// they would give a misleading "unknown key".
pub const BUILT_FRAMEWORKS: &[&str] =
    &["QwenFM", "QwenFast", "QwenGR00T", "QwenOFT", "QwenPI", "QwenPI_v3", "VitFM", "VitGR00T", "VitOFT", "VitPI", "VitPI_v3"];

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

/// Refuses a `framework.name` that is not built here; `Ok` for a built one.
pub fn check_framework_name(name: &str) -> Result<(), String> {
    if BUILT_FRAMEWORKS.contains(&name) {
        return Ok(());
    }
    let built = BUILT_FRAMEWORKS.join(", ");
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
    #[serde(default)]
    pub action_model: ActionModelConfig,
    /// starvla's small ViT + byte-text backbone (the `Vit*` frameworks; not a StarVLA key).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vit: Option<VitConfig>,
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

/// `framework.action_model:` — the union of the keys StarVLA's OFT, GR00T, PI and FAST heads read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionModelConfig {
    /// `MLP` (OFT), `DiT-B`/`DiT-L` (GR00T), `LayerwiseFM` (PI), `FAST`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_model_type: Option<String>,
    #[serde(default = "default_action_dim")]
    pub action_dim: usize,
    /// State dimension; absent, null or 0 means the model takes no state.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state_dim: Option<usize>,
    /// Actions per chunk `T`. StarVLA's legacy `future_action_window_size` is `T - 1`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_horizon: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub future_action_window_size: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub past_action_window_size: Option<usize>,
    /// Pad every embodiment's actions to this width (cross-embodiment); defaults to `action_dim`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_action_dim: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hidden_size: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_hidden_dim: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub add_pos_embed: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_seq_len: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub repeated_diffusion_steps: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "opt_f64_lenient")]
    pub noise_beta_alpha: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "opt_f64_lenient")]
    pub noise_beta_beta: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "opt_f64_lenient")]
    pub noise_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num_timestep_buckets: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num_inference_timesteps: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num_target_vision_tokens: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diffusion_model_cfg: Option<DiffusionModelConfig>,
    /// FAST: a fitted action-tokenizer directory (the FAST processor's `save_pretrained` layout:
    /// `processor_config.json` + `tokenizer.json`). Absent: the BPE is fitted on the training
    /// actions and saved in the run directory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fast_tokenizer: Option<String>,
    /// Real-time chunking defaults for the flow heads' `predict_action_realtime` (not a StarVLA
    /// key: StarVLA takes these as call arguments).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rtc: Option<RtcOptions>,
}

fn default_action_dim() -> usize {
    7
}

impl Default for ActionModelConfig {
    fn default() -> Self {
        serde_json::from_value(serde_json::json!({})).expect("action_model defaults")
    }
}

impl ActionModelConfig {
    /// The chunk length: `action_horizon`, else `future_action_window_size + 1`, else `default`.
    /// When both are given and disagree, `action_horizon` wins (as in StarVLA's compat layer).
    pub fn horizon_or(&self, default: usize) -> usize {
        self.action_horizon.or(self.future_action_window_size.map(|f| f + 1)).unwrap_or(default)
    }

    /// The state dimension, `None` when the model takes no state.
    pub fn state_dim(&self) -> Option<usize> {
        self.state_dim.filter(|&d| d > 0)
    }

    /// The padded action width.
    pub fn padded_action_dim(&self) -> usize {
        self.max_action_dim.unwrap_or(self.action_dim).max(self.action_dim)
    }
}

/// Which blocks of a DiT cross-attend to the VLM (the others self-attend). StarVLA encodes this
/// as `interleave_self_attention`; PR #373/#434 showed it must be an explicit choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AttentionMode {
    /// Even blocks cross-attend, odd blocks self-attend.
    Interleaved,
    /// Every block cross-attends.
    AllCross,
}

/// `framework.action_model.diffusion_model_cfg:` — the DiT's constructor arguments.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiffusionModelConfig {
    /// Explicit attention layout; when absent it follows `interleave_self_attention`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attention_mode: Option<AttentionMode>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interleave_self_attention: Option<bool>,
    /// StarVLA's deprecated alias of `interleave_self_attention` (wins when both are given, as there).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub use_canonical_forward: Option<bool>,
    /// diffusers' `upcast_attention` (softmax in f32): accepted; attention scores here are
    /// computed in the input dtype by burn's fused attention, f32 in the CPU tests.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upcast_attention: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "opt_f64_lenient")]
    pub dropout: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_dropout: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub norm_type: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub positional_embeddings: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num_layers: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_dim: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cross_attention_dim: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attention_head_dim: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num_attention_heads: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_embedding_dim: Option<usize>,
    /// QwenPI_v3: width of the DiT and of the per-layer projectors.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_dit_hidden_dim: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attention_bias: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub activation_fn: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num_embeds_ada_norm: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub norm_elementwise_affine: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "opt_f64_lenient")]
    pub norm_eps: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_num_positional_embeddings: Option<usize>,
}

impl DiffusionModelConfig {
    /// The attention layout: `attention_mode`, else from `interleave_self_attention`, else `default`.
    pub fn attention_mode_or(&self, default: AttentionMode) -> AttentionMode {
        self.attention_mode
            .or(self.use_canonical_forward.or(self.interleave_self_attention).map(|i| if i { AttentionMode::Interleaved } else { AttentionMode::AllCross }))
            .unwrap_or(default)
    }
}

/// How real-time chunking conditions sampling on the previous chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RtcMode {
    /// ΠGDM guidance (StarVLA's `pigdm`, its default).
    Guided,
    /// Replace-and-denoise with per-position timesteps (StarVLA's `simulated_delay`).
    SimulatedDelay,
}

/// ΠGDM weight schedule over the positions of the previous chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PrefixSchedule {
    Ones,
    Zeros,
    Linear,
    Exp,
}

/// `framework.action_model.rtc:` — options of real-time chunking (StarVLA's
/// `predict_action_realtime` arguments, same names and defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtcOptions {
    /// Leading actions of the previous chunk executed while this one is computed.
    #[serde(default = "default_delay")]
    pub inference_delay: usize,
    #[serde(default = "default_rtc_mode")]
    pub mode: RtcMode,
    /// ΠGDM: trailing positions with weight 0 (default: `inference_delay`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub suffix_length: Option<usize>,
    #[serde(default = "default_schedule")]
    pub prefix_attention_schedule: PrefixSchedule,
    #[serde(default = "default_max_guidance", deserialize_with = "super::lenient::f64_lenient")]
    pub max_guidance_weight: f64,
}

fn default_delay() -> usize {
    1
}
fn default_rtc_mode() -> RtcMode {
    RtcMode::Guided
}
fn default_schedule() -> PrefixSchedule {
    PrefixSchedule::Exp
}
fn default_max_guidance() -> f64 {
    10.0
}

impl RtcOptions {
    /// StarVLA's defaults with the given delay and mode.
    pub fn new(inference_delay: usize, mode: RtcMode) -> Self {
        Self { inference_delay, mode, suffix_length: None, prefix_attention_schedule: default_schedule(), max_guidance_weight: default_max_guidance() }
    }
}
