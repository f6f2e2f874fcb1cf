//! GR00T's `AdaLayerNorm`: a LayerNorm without affine parameters, modulated by the timestep
//! embedding (`x * (1 + scale) + shift`). Not diffusers' `AdaLayerNorm`, which embeds an integer
//! timestep itself; this one takes the embedding the DiT computed once for all blocks.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Tensor, activation::silu, backend::Backend};

use starvla_core::nn::{LayerNorm, LayerNormConfig};

/// Config of [`AdaLayerNorm`].
#[derive(Config, Debug)]
pub struct AdaLayerNormConfig {
    pub embedding_dim: usize,
    #[config(default = 1e-5)]
    pub norm_eps: f64,
    /// GR00T builds it with the default `False`.
    #[config(default = false)]
    pub norm_elementwise_affine: bool,
}

impl AdaLayerNormConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> AdaLayerNorm<B> {
        AdaLayerNorm {
            linear: LinearConfig::new(self.embedding_dim, 2 * self.embedding_dim).init(device),
            norm: LayerNormConfig::new(self.embedding_dim).with_eps(self.norm_eps).with_affine(self.norm_elementwise_affine).init(device),
        }
    }
}

/// `norm(x) * (1 + scale) + shift` with `[scale | shift] = linear(silu(temb))`.
#[derive(Module, Debug)]
pub struct AdaLayerNorm<B: Backend> {
    /// `[D] -> [2D]`
    pub linear: Linear<B>,
    pub norm: LayerNorm<B>,
}

impl<B: Backend> AdaLayerNorm<B> {
    /// `x`: `[B, T, D]`, `temb`: `[B, D]` -> `[B, T, D]`.
    pub fn forward(&self, x: Tensor<B, 3>, temb: Tensor<B, 2>) -> Tensor<B, 3> {
        self.forward_activated(x, silu(temb))
    }

    /// [`Self::forward`] given `silu(temb)` (the same for every block of a DiT forward, so the DiT
    /// computes it once).
    pub fn forward_activated(&self, x: Tensor<B, 3>, temb_act: Tensor<B, 2>) -> Tensor<B, 3> {
        let d = x.dims()[2];
        let emb = self.linear.forward(temb_act);
        // GR00T chunks scale first, then shift.
        let scale = emb.clone().narrow(1, 0, d).unsqueeze_dim::<3>(1);
        let shift = emb.narrow(1, d, d).unsqueeze_dim::<3>(1);
        self.norm.forward(x) * (scale + 1.0) + shift
    }
}
