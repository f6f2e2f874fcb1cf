//! The flow head's [`FlowMatchingHeadConfig`] from its YAML section
//! ([`starvla_core::config::FlowConfig`]): what GR00T ([`crate::heads::gr00t`]) and PI
//! ([`crate::heads::pi`]) read alike, with StarVLA's defaults. Each preset adds only its DiT shape,
//! its conditioning and its defaults.

use starvla_core::config::{ActionModelConfig, AttentionMode, DiffusionModelConfig, FlowConfig};
use starvla_core::{Error, Result};

use super::dit::DitConfig;
use super::{Conditioning, FlowMatchingHeadConfig};

/// The dotted path of a `diffusion_model_cfg` key.
pub(crate) fn dit_key(key: &str) -> String {
    format!("{}.diffusion_model_cfg.{key}", ActionModelConfig::PATH)
}

/// The DiT options both flow heads share, from `diffusion_model_cfg`, with StarVLA's defaults;
/// the options only one value of which exists here are checked. `file` names the config in errors.
pub(crate) fn dit_common(dm: &DiffusionModelConfig, default_mode: AttentionMode, file: &str) -> Result<DitConfig> {
    if let Some(n) = dm.norm_type.as_deref().filter(|n| *n != "ada_norm") {
        return Err(Error::config(file, dit_key("norm_type"), format!("only `ada_norm` is implemented, got `{n}`")));
    }
    if let Some(p) = dm.positional_embeddings.as_deref() {
        return Err(Error::config(file, dit_key("positional_embeddings"), format!("`{p}` is not implemented (StarVLA's GR00T and PI configs use null)")));
    }
    if let Some(a) = dm.activation_fn.as_deref().filter(|a| *a != "gelu-approximate") {
        return Err(Error::config(file, dit_key("activation_fn"), format!("only `gelu-approximate` is implemented, got `{a}`")));
    }
    Ok(DitConfig::new()
        .with_dropout(dm.dropout.unwrap_or(0.2))
        .with_final_dropout(dm.final_dropout.unwrap_or(true))
        .with_attention_bias(dm.attention_bias.unwrap_or(true))
        .with_norm_elementwise_affine(dm.norm_elementwise_affine.unwrap_or(false))
        .with_norm_eps(dm.norm_eps.unwrap_or(1e-5))
        .with_attention_mode(dm.attention_mode_or(default_mode)))
}

/// What GR00T and PI take alike from the shared keys (`am`) and the flow section (`flow`): the head
/// around `dit`, with a preset's chunk length and repeat count as defaults, checked (errors name
/// `file` and the key).
pub(crate) fn flow_common(
    am: &ActionModelConfig,
    flow: &FlowConfig,
    dit: DitConfig,
    conditioning: Conditioning,
    backbone_hidden: usize,
    defaults: FlowDefaults,
    file: &str,
) -> Result<FlowMatchingHeadConfig> {
    let pre_output = conditioning == Conditioning::Layerwise;
    let config = FlowMatchingHeadConfig::new(dit, conditioning, pre_output, am.padded_action_dim(), am.horizon_or(defaults.action_horizon), backbone_hidden)
        .with_state_dim(am.state_dim())
        .with_hidden_size(flow.hidden_size.unwrap_or(1024))
        .with_num_target_vision_tokens(flow.num_target_vision_tokens.unwrap_or(32))
        .with_add_pos_embed(flow.add_pos_embed.unwrap_or(true))
        .with_max_seq_len(flow.max_seq_len.unwrap_or(1024))
        .with_noise_beta_alpha(flow.noise_beta_alpha.unwrap_or(1.5))
        .with_noise_beta_beta(flow.noise_beta_beta.unwrap_or(1.0))
        .with_noise_s(flow.noise_s.unwrap_or(0.999))
        .with_num_timestep_buckets(flow.num_timestep_buckets.unwrap_or(1000))
        .with_num_inference_timesteps(flow.num_inference_timesteps.unwrap_or(4))
        .with_repeated_diffusion_steps(flow.repeated_diffusion_steps.unwrap_or(defaults.repeated_diffusion_steps));
    config.validate_in(file)?;
    Ok(config)
}

/// A preset's defaults for keys the YAML leaves out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct FlowDefaults {
    pub action_horizon: usize,
    pub repeated_diffusion_steps: usize,
}

/// Fails when the YAML gives the `diffusion_model_cfg` key `key` a value other than the one the
/// backbone dictates.
pub(crate) fn agree(key: &str, given: Option<usize>, actual: usize, why: &str, file: &str) -> Result<()> {
    match given {
        Some(g) if g != actual => Err(Error::config(file, dit_key(key), format!("is {g}, but {why} is {actual}"))),
        _ => Ok(()),
    }
}
