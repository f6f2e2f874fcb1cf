//! `transformer/config.json` of a Cosmos snapshot (diffusers' `CosmosTransformer3DModel`
//! arguments); keys a file leaves out take diffusers' defaults.

use serde::Deserialize;
use starvla_core::{Error, Result};

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CosmosTransformerConfig {
    #[serde(default = "d::channels")]
    pub in_channels: usize,
    #[serde(default = "d::channels")]
    pub out_channels: usize,
    #[serde(default = "d::heads")]
    pub num_attention_heads: usize,
    #[serde(default = "d::head_dim")]
    pub attention_head_dim: usize,
    #[serde(default = "d::layers")]
    pub num_layers: usize,
    #[serde(default = "d::mlp_ratio")]
    pub mlp_ratio: f64,
    /// Width of the text embeddings the cross-attention reads (T5's `d_model`, after the
    /// optional projection).
    #[serde(default = "d::text_dim")]
    pub text_embed_dim: usize,
    #[serde(default = "d::lora")]
    pub adaln_lora_dim: usize,
    #[serde(default = "d::max_size")]
    pub max_size: [usize; 3],
    #[serde(default = "d::patch")]
    pub patch_size: [usize; 3],
    #[serde(default = "d::rope_scale")]
    pub rope_scale: [f64; 3],
    #[serde(default = "d::yes")]
    pub concat_padding_mask: bool,
    /// `"learnable"` or `null`.
    #[serde(default = "d::learnable")]
    pub extra_pos_embed_type: Option<String>,
    #[serde(default)]
    pub use_crossattn_projection: bool,
    #[serde(default = "d::text_dim")]
    pub crossattn_proj_in_channels: usize,
    #[serde(default = "d::text_dim")]
    pub encoder_hidden_states_channels: usize,
    /// Cosmos-Transfer's image context: not built here.
    #[serde(default)]
    pub img_context_dim_in: Option<usize>,
}

mod d {
    pub fn channels() -> usize {
        16
    }
    pub fn heads() -> usize {
        32
    }
    pub fn head_dim() -> usize {
        128
    }
    pub fn layers() -> usize {
        28
    }
    pub fn mlp_ratio() -> f64 {
        4.0
    }
    pub fn text_dim() -> usize {
        1024
    }
    pub fn lora() -> usize {
        256
    }
    pub fn max_size() -> [usize; 3] {
        [128, 240, 240]
    }
    pub fn patch() -> [usize; 3] {
        [1, 2, 2]
    }
    pub fn rope_scale() -> [f64; 3] {
        [2.0, 1.0, 1.0]
    }
    pub fn yes() -> bool {
        true
    }
    pub fn learnable() -> Option<String> {
        Some("learnable".into())
    }
}

impl CosmosTransformerConfig {
    pub fn from_json(text: &str, origin: &str) -> Result<Self> {
        let cfg: Self = serde_json::from_str(text).map_err(|e| Error::config(origin, "(root)", format!("not a CosmosTransformer3DModel config: {e}")))?;
        cfg.validate(origin)?;
        Ok(cfg)
    }

    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_json(&text, &path.display().to_string())
    }

    fn validate(&self, origin: &str) -> Result<()> {
        if self.img_context_dim_in.is_some_and(|d| d > 0) {
            return Err(Error::config(origin, "img_context_dim_in", "the image-context cross-attention (Cosmos-Transfer) is not built here"));
        }
        if let Some(t) = self.extra_pos_embed_type.as_deref().filter(|t| *t != "learnable") {
            return Err(Error::config(origin, "extra_pos_embed_type", format!("`{t}` (known: learnable, null)")));
        }
        if self.patch_size[0] != 1 {
            return Err(Error::config(origin, "patch_size", "a temporal patch other than 1 is not supported (diffusers' per-frame timesteps assume 1)"));
        }
        if self.patch_size.contains(&0) || self.num_attention_heads == 0 || self.attention_head_dim < 6 || self.attention_head_dim % 2 == 1 {
            return Err(Error::config(origin, "attention_head_dim", "patch sizes must be positive and the head width even and at least 6 (3-D rotary)"));
        }
        Ok(())
    }

    /// `num_attention_heads * attention_head_dim`.
    pub fn hidden_size(&self) -> usize {
        self.num_attention_heads * self.attention_head_dim
    }

    /// Input channels of the patch embedding (the latents, the condition mask when the model
    /// takes one, the padding mask).
    pub fn patch_in_channels(&self) -> usize {
        self.in_channels + usize::from(self.concat_padding_mask)
    }
}
