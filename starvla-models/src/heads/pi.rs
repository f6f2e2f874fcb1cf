//! **PI** (StarVLA's `QwenPI`, alias `QwenFM`, and `QwenPI_v3`): flow matching as in pi0 (Black et
//! al. 2024) with StarVLA's layer-wise cross-DiT: DiT block `i` cross-attends VLM layer `i` of the
//! last `L` (L = the LLM's layer count), the DiT runs at the LLM width (`width / 64` heads) and the
//! last block's output is decoded (`action_decoder` H -> 1024 -> D). Defaults: interleaved
//! attention, horizon 16, repeat 2, 4 Euler steps. `QwenPI_v3` puts a LayerNorm + Linear projector
//! per layer (LLM width -> `action_dit_hidden_dim` = 1024), runs the DiT at 1024 / 16 heads with
//! every block cross-attending, repeat 16 (StarVLA reads QwenPI_v3's from
//! `trainer.repeated_diffusion_steps`; the framework passes it in the flow section). Real-time
//! chunking: [`super::flow::rtc`].

use starvla_core::config::{ActionModelConfig, AttentionMode, FlowConfig};
use starvla_core::{Error, Result};

use super::flow::config::{FlowDefaults, agree, dit_common, dit_key, flow_common};
use super::flow::{Conditioning, FlowMatchingHeadConfig};

/// Which of StarVLA's layer-wise frameworks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PiVariant {
    /// `QwenPI` / `QwenFM`.
    Layerwise,
    /// `QwenPI_v3`.
    V3,
}

/// The PI head's config from the shared keys of `framework.action_model` (`am`) and the flow
/// section (`flow`), for a backbone of width `backbone_hidden` with `backbone_layers` layers (the
/// DiT's depth); `file` names the config in errors.
pub fn pi_head_config(
    am: &ActionModelConfig,
    flow: &FlowConfig,
    backbone_hidden: usize,
    backbone_layers: usize,
    variant: PiVariant,
    file: &str,
) -> Result<FlowMatchingHeadConfig> {
    let dm = flow.diffusion_model_cfg.clone().unwrap_or_default();
    if let Some(t) = am.action_model_type.as_deref().filter(|t| *t != "LayerwiseFM") {
        return Err(Error::config(file, format!("{}.action_model_type", ActionModelConfig::PATH), format!("the PI head is `LayerwiseFM`, got `{t}`")));
    }
    // QwenPI runs the DiT at the LLM width; QwenPI_v3 at `action_dit_hidden_dim` (1024), with
    // projectors whenever that differs from the LLM width (StarVLA: nn.Identity otherwise).
    let width = match variant {
        PiVariant::Layerwise => dm.action_dit_hidden_dim.unwrap_or(backbone_hidden),
        PiVariant::V3 => dm.action_dit_hidden_dim.unwrap_or(1024),
    };
    let head_dim = dm.attention_head_dim.unwrap_or(64);
    if head_dim == 0 || width % head_dim != 0 {
        return Err(Error::config(file, dit_key("attention_head_dim"), format!("{head_dim} does not divide the DiT width {width}")));
    }
    let heads = width / head_dim;
    agree("num_layers", dm.num_layers, backbone_layers, "the backbone's layer count", file)?;
    agree("input_embedding_dim", dm.input_embedding_dim, width, "the layer-wise DiT width", file)?;
    agree("cross_attention_dim", dm.cross_attention_dim, width, "the layer-wise DiT width", file)?;
    agree("num_attention_heads", dm.num_attention_heads, heads, "width / attention_head_dim", file)?;
    let (mode, repeat) = match variant {
        PiVariant::Layerwise => (AttentionMode::Interleaved, 2),
        PiVariant::V3 => (AttentionMode::AllCross, 16),
    };
    let dit = dit_common(&dm, mode, file)?
        .with_num_attention_heads(heads)
        .with_attention_head_dim(head_dim)
        .with_num_layers(backbone_layers)
        .with_output_dim(dm.output_dim.unwrap_or(26))
        .with_cross_attention_dim(Some(width));
    let defaults = FlowDefaults { action_horizon: 16, repeated_diffusion_steps: repeat };
    Ok(flow_common(am, flow, dit, Conditioning::Layerwise, backbone_hidden, defaults, file)?.with_project_layers(width != backbone_hidden))
}
