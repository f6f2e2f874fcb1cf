//! **PI** (StarVLA's `QwenPI`, alias `QwenFM`, and `QwenPI_v3`): flow matching as in pi0 (Black et
//! al. 2024) with StarVLA's layer-wise cross-DiT: DiT block `i` cross-attends VLM layer `i` of the
//! last `L` (L = the LLM's layer count), the DiT runs at the LLM width (`width / 64` heads) and the
//! last block's output is decoded (`action_decoder` H -> 1024 -> D). Defaults: interleaved
//! attention, horizon 16, repeat 2, 4 Euler steps. `QwenPI_v3` puts a LayerNorm + Linear projector
//! per layer (LLM width -> `action_dit_hidden_dim` = 1024), runs the DiT at 1024 / 16 heads with
//! every block cross-attending, repeat 16. Real-time chunking: [`super::flow::rtc`].

use starvla_core::config::{AttentionMode, TrainConfig};
use starvla_core::{Error, Result};

use super::flow::{Conditioning, FlowMatchingHeadConfig};
use super::gr00t::{agree, dit_common, flow_common};

/// Which of StarVLA's layer-wise frameworks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PiVariant {
    /// `QwenPI` / `QwenFM`.
    Layerwise,
    /// `QwenPI_v3`.
    V3,
}

/// The PI head's config from `framework.action_model` for a backbone of width `backbone_hidden`
/// with `backbone_layers` layers (the DiT's depth).
pub fn pi_head_config(cfg: &TrainConfig, backbone_hidden: usize, backbone_layers: usize, variant: PiVariant) -> Result<FlowMatchingHeadConfig> {
    let am = &cfg.framework.action_model;
    let dm = am.diffusion_model_cfg.clone().unwrap_or_default();
    if let Some(t) = am.action_model_type.as_deref().filter(|t| *t != "LayerwiseFM") {
        return Err(Error::Input(format!("framework.action_model.action_model_type: the PI head is `LayerwiseFM`, got `{t}`")));
    }
    // QwenPI runs the DiT at the LLM width; QwenPI_v3 at `action_dit_hidden_dim` (1024), with
    // projectors whenever that differs from the LLM width (StarVLA: nn.Identity otherwise).
    let width = match variant {
        PiVariant::Layerwise => dm.action_dit_hidden_dim.unwrap_or(backbone_hidden),
        PiVariant::V3 => dm.action_dit_hidden_dim.unwrap_or(1024),
    };
    let head_dim = dm.attention_head_dim.unwrap_or(64);
    if head_dim == 0 || width % head_dim != 0 {
        return Err(Error::Input(format!("framework.action_model.diffusion_model_cfg: DiT width {width} is not a multiple of attention_head_dim {head_dim}")));
    }
    let heads = width / head_dim;
    agree("num_layers", dm.num_layers, backbone_layers, "the backbone's layer count")?;
    agree("input_embedding_dim", dm.input_embedding_dim, width, "the layer-wise DiT width")?;
    agree("cross_attention_dim", dm.cross_attention_dim, width, "the layer-wise DiT width")?;
    agree("num_attention_heads", dm.num_attention_heads, heads, "width / attention_head_dim")?;
    let (mode, repeat) = match variant {
        PiVariant::Layerwise => (AttentionMode::Interleaved, 2),
        // QwenPI_v3 reads its repeat count from `trainer.repeated_diffusion_steps` (default 16).
        PiVariant::V3 => (AttentionMode::AllCross, cfg.trainer.repeated_diffusion_steps.unwrap_or(16)),
    };
    let dit = dit_common(&dm, mode)?
        .with_num_attention_heads(heads)
        .with_attention_head_dim(head_dim)
        .with_num_layers(backbone_layers)
        .with_output_dim(dm.output_dim.unwrap_or(26))
        .with_cross_attention_dim(Some(width));
    Ok(flow_common(am, dit, Conditioning::Layerwise, backbone_hidden, 16, repeat).with_project_layers(width != backbone_hidden))
}
