//! GR00T's `BasicTransformerBlock` (norm_type `ada_norm`): AdaLayerNorm on the timestep ->
//! attention (cross to the VLM states, or self) -> residual -> LayerNorm -> FeedForward ->
//! residual.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig};
use burn::tensor::{Bool, Tensor, activation::silu, backend::Backend};

use super::ada_norm::{AdaLayerNorm, AdaLayerNormConfig};
use super::attention::{DitAttention, DitAttentionConfig};
use super::feed_forward::{FeedForward, FeedForwardConfig};
use starvla_core::nn::{AttentionMask, LayerNorm, LayerNormConfig};

/// Config of [`DitBlock`].
#[derive(Config, Debug)]
pub struct DitBlockConfig {
    pub dim: usize,
    pub num_attention_heads: usize,
    pub attention_head_dim: usize,
    /// Width of the encoder states (`None` = the block's own width).
    pub cross_attention_dim: Option<usize>,
    /// Whether the block attends to encoder states (cross) or to its own tokens (self). GR00T
    /// decides this by block index, independently of `cross_attention_dim`.
    #[config(default = true)]
    pub cross_attention: bool,
    #[config(default = 0.0)]
    pub dropout: f64,
    #[config(default = true)]
    pub attention_bias: bool,
    /// Affine parameters of `norm3` (the DiT passes `False`).
    #[config(default = false)]
    pub norm_elementwise_affine: bool,
    #[config(default = 1e-5)]
    pub norm_eps: f64,
    /// Dropout on the attention output before the residual.
    #[config(default = true)]
    pub final_dropout: bool,
}

impl DitBlockConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> DitBlock<B> {
        DitBlock {
            // GR00T constructs AdaLayerNorm(dim) with its own defaults (eps 1e-5, no affine).
            norm1: AdaLayerNormConfig::new(self.dim).init(device),
            attn1: DitAttentionConfig::new(self.dim, self.num_attention_heads, self.attention_head_dim)
                .with_cross_attention_dim(self.cross_attention_dim)
                .with_bias(self.attention_bias)
                .with_dropout(self.dropout)
                .init(device),
            norm3: LayerNormConfig::new(self.dim).with_eps(self.norm_eps).with_affine(self.norm_elementwise_affine).init(device),
            ff: FeedForwardConfig::new(self.dim).with_dropout(self.dropout).with_final_dropout(self.final_dropout).init(device),
            final_dropout: self.final_dropout.then(|| DropoutConfig::new(self.dropout).init()),
            cross_attention: self.cross_attention,
        }
    }
}

/// One DiT block.
#[derive(Module, Debug)]
pub struct DitBlock<B: Backend> {
    pub norm1: AdaLayerNorm<B>,
    pub attn1: DitAttention<B>,
    pub norm3: LayerNorm<B>,
    pub ff: FeedForward<B>,
    pub final_dropout: Option<Dropout>,
    pub cross_attention: bool,
}

impl<B: Backend> DitBlock<B> {
    /// Whether the block cross-attends (needs encoder states).
    pub fn is_cross(&self) -> bool {
        self.cross_attention
    }

    /// `x`: `[B, T, D]`, `temb`: `[B, D]`; `encoder` `[B, S, Dc]` and its mask `[B, S]` (true = real)
    /// for a cross-attention block, `None` for a self-attention block -> `[B, T, D]`.
    pub fn forward(&self, x: Tensor<B, 3>, temb: Tensor<B, 2>, encoder: Option<&Tensor<B, 3>>, encoder_mask: Option<&Tensor<B, 2, Bool>>) -> Tensor<B, 3> {
        self.forward_activated(x, silu(temb), encoder, encoder_mask)
    }

    /// [`Self::forward`] given `silu(temb)` (see [`AdaLayerNorm::forward_activated`]).
    pub fn forward_activated(
        &self,
        x: Tensor<B, 3>,
        temb_act: Tensor<B, 2>,
        encoder: Option<&Tensor<B, 3>>,
        encoder_mask: Option<&Tensor<B, 2, Bool>>,
    ) -> Tensor<B, 3> {
        let h = self.norm1.forward_activated(x.clone(), temb_act);
        let attn = self.attn1.forward(h, encoder, encoder_mask);
        self.finish(attn, x)
    }

    /// [`Self::forward_activated`] of a cross-attention block with the encoder's keys and values
    /// already projected ([`DitAttention::project_kv`]).
    pub fn forward_kv(&self, x: Tensor<B, 3>, temb_act: Tensor<B, 2>, kv: &(Tensor<B, 4>, Tensor<B, 4>), mask: &AttentionMask<B>) -> Tensor<B, 3> {
        let h = self.norm1.forward_activated(x.clone(), temb_act);
        let attn = self.attn1.forward_kv(h, kv, mask);
        self.finish(attn, x)
    }

    /// Dropout, residual, LayerNorm -> FeedForward, residual.
    fn finish(&self, mut attn: Tensor<B, 3>, x: Tensor<B, 3>) -> Tensor<B, 3> {
        if let Some(d) = &self.final_dropout {
            attn = d.forward(attn);
        }
        let x = attn + x;
        self.ff.forward(self.norm3.forward(x.clone())) + x
    }
}
