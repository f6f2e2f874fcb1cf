//! **GR00T** (StarVLA's `QwenGR00T`, after NVIDIA GR00T N1 / N1.5, Bjorck et al. 2025): a
//! flow-matching DiT action expert cross-attending the VLM's last layer. The DiT reads
//! `[state? | 32 future tokens | T action tokens]`, alternates cross- and self-attention blocks
//! (`interleaved`), and its AdaLN output goes through `action_decoder` at the last `T` positions.
//! Presets `DiT-B` (768 = 12 x 64, the default) and `DiT-L` (1536 = 32 x 48); 16 layers, dropout
//! 0.2, output 1024, horizon 8, repeat 8, 4 Euler steps.

use crate::heads::flow::dit::DitConfig;
use starvla_core::config::{ActionModelConfig, AttentionMode, DiffusionModelConfig, TrainConfig};
use starvla_core::{Error, Result};

use super::flow::{Conditioning, FlowMatchingHeadConfig};

/// `(input_embedding_dim, attention_head_dim, num_attention_heads)` of GR00T's `DiTConfig` presets.
pub fn dit_preset(action_model_type: &str) -> Result<(usize, usize, usize)> {
    match action_model_type {
        "DiT-B" => Ok((768, 64, 12)),
        "DiT-L" => Ok((1536, 48, 32)),
        other => Err(Error::Input(format!("framework.action_model.action_model_type: `{other}` is not a GR00T DiT (DiT-B, DiT-L)"))),
    }
}

/// The DiT options both flow heads share, from `diffusion_model_cfg`, with StarVLA's defaults;
/// the options only one value of which exists here are checked.
pub(crate) fn dit_common(dm: &DiffusionModelConfig, default_mode: AttentionMode) -> Result<DitConfig> {
    let key = |k: &str| format!("framework.action_model.diffusion_model_cfg.{k}");
    if let Some(n) = dm.norm_type.as_deref().filter(|n| *n != "ada_norm") {
        return Err(Error::Input(format!("{}: only `ada_norm` is implemented, got `{n}`", key("norm_type"))));
    }
    if let Some(p) = dm.positional_embeddings.as_deref() {
        return Err(Error::Input(format!("{}: `{p}` is not implemented (StarVLA's GR00T and PI configs use null)", key("positional_embeddings"))));
    }
    if let Some(a) = dm.activation_fn.as_deref().filter(|a| *a != "gelu-approximate") {
        return Err(Error::Input(format!("{}: only `gelu-approximate` is implemented, got `{a}`", key("activation_fn"))));
    }
    Ok(DitConfig::new()
        .with_dropout(dm.dropout.unwrap_or(0.2))
        .with_final_dropout(dm.final_dropout.unwrap_or(true))
        .with_attention_bias(dm.attention_bias.unwrap_or(true))
        .with_norm_elementwise_affine(dm.norm_elementwise_affine.unwrap_or(false))
        .with_norm_eps(dm.norm_eps.unwrap_or(1e-5))
        .with_attention_mode(dm.attention_mode_or(default_mode)))
}

/// Fields of `ActionModelConfig` shared by both flow heads.
pub(crate) fn flow_common(
    am: &ActionModelConfig,
    dit: DitConfig,
    conditioning: Conditioning,
    backbone_hidden: usize,
    horizon_default: usize,
    repeat_default: usize,
) -> FlowMatchingHeadConfig {
    let pre_output = conditioning == Conditioning::Layerwise;
    FlowMatchingHeadConfig::new(dit, conditioning, pre_output, am.padded_action_dim(), am.horizon_or(horizon_default), backbone_hidden)
        .with_state_dim(am.state_dim())
        .with_hidden_size(am.hidden_size.unwrap_or(1024))
        .with_num_target_vision_tokens(am.num_target_vision_tokens.unwrap_or(32))
        .with_add_pos_embed(am.add_pos_embed.unwrap_or(true))
        .with_max_seq_len(am.max_seq_len.unwrap_or(1024))
        .with_noise_beta_alpha(am.noise_beta_alpha.unwrap_or(1.5))
        .with_noise_beta_beta(am.noise_beta_beta.unwrap_or(1.0))
        .with_noise_s(am.noise_s.unwrap_or(0.999))
        .with_num_timestep_buckets(am.num_timestep_buckets.unwrap_or(1000))
        .with_num_inference_timesteps(am.num_inference_timesteps.unwrap_or(4))
        .with_repeated_diffusion_steps(am.repeated_diffusion_steps.unwrap_or(repeat_default))
}

/// Fails when the YAML gives `key` a value other than the one the backbone dictates.
pub(crate) fn agree(key: &str, given: Option<usize>, actual: usize, why: &str) -> Result<()> {
    match given {
        Some(g) if g != actual => Err(Error::Input(format!("framework.action_model.diffusion_model_cfg.{key} is {g}, but {why} is {actual}"))),
        _ => Ok(()),
    }
}

/// The GR00T head's config from `framework.action_model` for a backbone of width
/// `backbone_hidden` (the DiT's `cross_attention_dim`, as StarVLA sets it from the VLM).
pub fn gr00t_head_config(cfg: &TrainConfig, backbone_hidden: usize) -> Result<FlowMatchingHeadConfig> {
    let am = &cfg.framework.action_model;
    let dm = am.diffusion_model_cfg.clone().unwrap_or_default();
    let (preset_width, preset_head_dim, preset_heads) = dit_preset(am.action_model_type.as_deref().unwrap_or("DiT-B"))?;
    let head_dim = dm.attention_head_dim.unwrap_or(preset_head_dim);
    let heads = dm.num_attention_heads.unwrap_or(preset_heads);
    // StarVLA takes `input_embedding_dim` from the preset; a YAML value must describe the same DiT.
    let width = heads * head_dim;
    if dm.num_attention_heads.is_none() && dm.attention_head_dim.is_none() {
        debug_assert_eq!(width, preset_width);
    }
    agree("input_embedding_dim", dm.input_embedding_dim, width, "num_attention_heads x attention_head_dim")?;
    agree("cross_attention_dim", dm.cross_attention_dim, backbone_hidden, "the backbone's hidden size")?;
    let dit = dit_common(&dm, AttentionMode::Interleaved)?
        .with_num_attention_heads(heads)
        .with_attention_head_dim(head_dim)
        .with_num_layers(dm.num_layers.unwrap_or(16))
        .with_output_dim(dm.output_dim.unwrap_or(1024))
        .with_cross_attention_dim(Some(backbone_hidden));
    Ok(flow_common(am, dit, Conditioning::LastLayer, backbone_hidden, 8, 8))
}
