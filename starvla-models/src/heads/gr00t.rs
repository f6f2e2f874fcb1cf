//! **GR00T** (StarVLA's `QwenGR00T`, after NVIDIA GR00T N1 / N1.5, Bjorck et al. 2025): a
//! flow-matching DiT action expert cross-attending the VLM's last layer. The DiT reads
//! `[state? | 32 future tokens | T action tokens]`, alternates cross- and self-attention blocks
//! (`interleaved`), and its AdaLN output goes through `action_decoder` at the last `T` positions.
//! Presets `DiT-B` (768 = 12 x 64, the default) and `DiT-L` (1536 = 32 x 48); 16 layers, dropout
//! 0.2, output 1024, horizon 8, repeat 8, 4 Euler steps.

use starvla_core::config::{ActionModelConfig, AttentionMode, FlowConfig};
use starvla_core::{Error, Result};

use super::flow::config::{FlowDefaults, agree, dit_common};
use super::flow::{Conditioning, FlowMatchingHeadConfig, config::flow_common};

/// `(input_embedding_dim, attention_head_dim, num_attention_heads)` of GR00T's `DiTConfig` presets;
/// `file` names the config in errors.
pub fn dit_preset(action_model_type: &str, file: &str) -> Result<(usize, usize, usize)> {
    match action_model_type {
        "DiT-B" => Ok((768, 64, 12)),
        "DiT-L" => Ok((1536, 48, 32)),
        other => Err(Error::config(file, format!("{}.action_model_type", ActionModelConfig::PATH), format!("`{other}` is not a GR00T DiT (DiT-B, DiT-L)"))),
    }
}

/// The GR00T head's config from the shared keys of `framework.action_model` (`am`) and the flow
/// section (`flow`), for a backbone of width `backbone_hidden` (the DiT's `cross_attention_dim`, as
/// StarVLA sets it from the VLM); `file` names the config in errors.
pub fn gr00t_head_config(am: &ActionModelConfig, flow: &FlowConfig, backbone_hidden: usize, file: &str) -> Result<FlowMatchingHeadConfig> {
    let dm = flow.diffusion_model_cfg.clone().unwrap_or_default();
    let (preset_width, preset_head_dim, preset_heads) = dit_preset(am.action_model_type.as_deref().unwrap_or("DiT-B"), file)?;
    let head_dim = dm.attention_head_dim.unwrap_or(preset_head_dim);
    let heads = dm.num_attention_heads.unwrap_or(preset_heads);
    // StarVLA takes `input_embedding_dim` from the preset; a YAML value must describe the same DiT.
    let width = heads * head_dim;
    if dm.num_attention_heads.is_none() && dm.attention_head_dim.is_none() {
        debug_assert_eq!(width, preset_width);
    }
    agree("input_embedding_dim", dm.input_embedding_dim, width, "num_attention_heads x attention_head_dim", file)?;
    agree("cross_attention_dim", dm.cross_attention_dim, backbone_hidden, "the backbone's hidden size", file)?;
    let dit = dit_common(&dm, AttentionMode::Interleaved, file)?
        .with_num_attention_heads(heads)
        .with_attention_head_dim(head_dim)
        .with_num_layers(dm.num_layers.unwrap_or(16))
        .with_output_dim(dm.output_dim.unwrap_or(1024))
        .with_cross_attention_dim(Some(backbone_hidden));
    flow_common(am, flow, dit, Conditioning::LastLayer, backbone_hidden, FlowDefaults { action_horizon: 8, repeated_diffusion_steps: 8 }, file)
}
