//! `framework.action_model` keys of the flow-matching head of GR00T and PI (StarVLA's
//! `FlowmatchingActionHead` and `LayerwiseFlowmatchingActionHead` read the same ones); absent keys
//! take the head's defaults, which differ between GR00T and PI and are resolved there
//! (`starvla_models::heads::flow::config`).

use serde::{Deserialize, Serialize};

use super::rtc::RtcOptions;
use crate::config::lenient::opt_f64_lenient;

/// The flow head's section of `framework.action_model`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlowConfig {
    /// Width of the state encoder and the action decoder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hidden_size: Option<usize>,
    /// A learned position embedding over the action tokens.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub add_pos_embed: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_seq_len: Option<usize>,
    /// Copies of each batch in the loss, each with its own noise and time.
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
    /// Learned "future" tokens between the state token and the action tokens.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num_target_vision_tokens: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diffusion_model_cfg: Option<DiffusionModelConfig>,
    /// Real-time chunking defaults for `predict_action_realtime` (not a StarVLA key: StarVLA takes
    /// these as call arguments).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rtc: Option<RtcOptions>,
}

impl FlowConfig {
    /// The keys of this section, as the YAML spells them.
    pub const KEYS: &[&str] = &[
        "hidden_size",
        "add_pos_embed",
        "max_seq_len",
        "repeated_diffusion_steps",
        "noise_beta_alpha",
        "noise_beta_beta",
        "noise_s",
        "num_timestep_buckets",
        "num_inference_timesteps",
        "num_target_vision_tokens",
        "diffusion_model_cfg",
        "rtc",
    ];

    /// The real-time chunking options: `rtc`, else StarVLA's defaults (`inference_delay` 1, ΠGDM,
    /// exp schedule, max guidance 10).
    pub fn rtc_options(&self) -> RtcOptions {
        self.rtc.clone().unwrap_or_else(|| RtcOptions::new(1, super::rtc::RtcMode::Guided))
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
