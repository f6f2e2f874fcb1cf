//! GR00T's `DiT`: a timestep encoder, a stack of [`DitBlock`]s that cross-attend to the VLM
//! (one shared sequence for GR00T, one VLM layer per block for StarVLA's layer-wise PI) or
//! self-attend, chosen per block by [`AttentionMode`], and an AdaLN-modulated output projection.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Bool, Tensor, activation::silu, backend::Backend};

use super::block::{DitBlock, DitBlockConfig};
use starvla_core::config::AttentionMode;
use starvla_core::nn::{AttentionMask, LayerNorm, LayerNormConfig, TimestepEmbedding, TimestepEmbeddingConfig, Timesteps};
use starvla_core::{Error, Result};

/// Config of [`Dit`] (the constructor arguments of GR00T's `DiT`).
#[derive(Config, Debug)]
pub struct DitConfig {
    #[config(default = 8)]
    pub num_attention_heads: usize,
    #[config(default = 64)]
    pub attention_head_dim: usize,
    #[config(default = 26)]
    pub output_dim: usize,
    #[config(default = 12)]
    pub num_layers: usize,
    #[config(default = 0.1)]
    pub dropout: f64,
    #[config(default = true)]
    pub attention_bias: bool,
    #[config(default = false)]
    pub norm_elementwise_affine: bool,
    #[config(default = 1e-5)]
    pub norm_eps: f64,
    #[config(default = true)]
    pub final_dropout: bool,
    /// Which blocks cross-attend (StarVLA's `interleave_self_attention`, explicit here).
    #[config(default = "AttentionMode::AllCross")]
    pub attention_mode: AttentionMode,
    /// Width of the VLM states the cross-attention blocks read (`None` = the DiT's own width).
    pub cross_attention_dim: Option<usize>,
}

impl DitConfig {
    /// `num_attention_heads * attention_head_dim`.
    pub fn inner_dim(&self) -> usize {
        self.num_attention_heads * self.attention_head_dim
    }

    /// Whether block `idx` is a self-attention block.
    pub fn is_self_attention(&self, idx: usize) -> bool {
        idx % 2 == 1 && self.attention_mode == AttentionMode::Interleaved
    }

    pub fn init<B: Backend>(&self, device: &B::Device) -> Dit<B> {
        let inner = self.inner_dim();
        let blocks = (0..self.num_layers)
            .map(|idx| {
                DitBlockConfig::new(inner, self.num_attention_heads, self.attention_head_dim)
                    .with_cross_attention_dim(if self.is_self_attention(idx) { None } else { self.cross_attention_dim })
                    .with_cross_attention(!self.is_self_attention(idx))
                    .with_dropout(self.dropout)
                    .with_attention_bias(self.attention_bias)
                    .with_norm_elementwise_affine(self.norm_elementwise_affine)
                    .with_norm_eps(self.norm_eps)
                    .with_final_dropout(self.final_dropout)
                    .init(device)
            })
            .collect();
        Dit {
            timestep_encoder: TimestepEncoder { timestep_embedder: TimestepEmbeddingConfig::new(TimestepEncoder::<B>::CHANNELS, inner).init(device) },
            transformer_blocks: blocks,
            norm_out: LayerNormConfig::new(inner).with_eps(1e-6).with_affine(false).init(device),
            proj_out_1: LinearConfig::new(inner, 2 * inner).init(device),
            proj_out_2: LinearConfig::new(inner, self.output_dim).init(device),
            attention_mode: self.attention_mode,
        }
    }
}

/// GR00T's `TimestepEncoder`: `Timesteps(256, flip_sin_to_cos, shift 1)` then `TimestepEmbedding`.
#[derive(Module, Debug)]
pub struct TimestepEncoder<B: Backend> {
    pub timestep_embedder: TimestepEmbedding<B>,
}

impl<B: Backend> TimestepEncoder<B> {
    /// Sinusoid channels fed to the MLP.
    pub const CHANNELS: usize = 256;

    /// `[N]` timestep buckets (as floats) -> `[N, D]`.
    pub fn forward(&self, timesteps: Tensor<B, 1>) -> Tensor<B, 2> {
        let proj = Timesteps::new(Self::CHANNELS).forward(timesteps);
        self.timestep_embedder.forward(proj)
    }
}

/// What the cross-attention blocks read.
#[derive(Debug, Clone, Copy)]
pub enum DitEncoder<'a, B: Backend> {
    /// One sequence `[B, S, Dc]` for every block (GR00T).
    Shared(&'a Tensor<B, 3>),
    /// One sequence per block, `layers[i]` for block `i` (StarVLA's layer-wise PI).
    Layerwise(&'a [Tensor<B, 3>]),
}

/// The projected cross-attention keys and values `[B, H, S, dh]` of each block (`None` for a
/// self-attention block), from [`Dit::encoder_kv`].
#[derive(Debug, Clone)]
pub struct EncoderKv<B: Backend> {
    pub blocks: Vec<Option<(Tensor<B, 4>, Tensor<B, 4>)>>,
}

impl<B: Backend> EncoderKv<B> {
    /// Every block's keys and values tiled `r` times along the batch (torch's `.repeat(r, 1, 1, 1)`):
    /// those of the encoder states tiled the same way.
    pub fn repeat(self, r: usize) -> Self {
        if r == 1 {
            return self;
        }
        let blocks = self.blocks.into_iter().map(|kv| kv.map(|(k, v)| (k.repeat_dim(0, r), v.repeat_dim(0, r))));
        Self { blocks: blocks.collect() }
    }

    /// Cut from the autodiff graph (a guided sampler's per-step backward must not reach them).
    pub fn detach(self) -> Self {
        let blocks = self.blocks.into_iter().map(|kv| kv.map(|(k, v)| (k.detach(), v.detach())));
        Self { blocks: blocks.collect() }
    }
}

/// The DiT.
#[derive(Module, Debug)]
pub struct Dit<B: Backend> {
    pub timestep_encoder: TimestepEncoder<B>,
    pub transformer_blocks: Vec<DitBlock<B>>,
    pub norm_out: LayerNorm<B>,
    pub proj_out_1: Linear<B>,
    pub proj_out_2: Linear<B>,
    pub attention_mode: AttentionMode,
}

impl<B: Backend> Dit<B> {
    /// Width of the token sequence.
    pub fn inner_dim(&self) -> usize {
        self.proj_out_2.weight.dims()[0]
    }

    /// `hidden`: `[B, T, D]` tokens; `encoder`: the VLM states; `timestep`: `[B]` buckets;
    /// `encoder_mask`: `[B, S]` (true = real token), passed to every cross-attention block.
    ///
    /// Returns `proj_out_2(AdaLN(norm_out(h)))` `[B, T, output_dim]`, or with `pre_output` the last
    /// block's output `[B, T, D]` (what the layer-wise PI head decodes).
    pub fn forward(
        &self,
        hidden: Tensor<B, 3>,
        encoder: DitEncoder<'_, B>,
        timestep: Tensor<B, 1>,
        encoder_mask: Option<&Tensor<B, 2, Bool>>,
        pre_output: bool,
    ) -> Result<Tensor<B, 3>> {
        let kv = self.encoder_kv(encoder)?;
        self.forward_kv(hidden, &kv, timestep, encoder_mask, pre_output)
    }

    /// The cross-attention keys and values of every cross block, from the VLM states: they do not
    /// depend on the noisy actions or the time, so a flow sampler computes them once per chunk.
    pub fn encoder_kv(&self, encoder: DitEncoder<'_, B>) -> Result<EncoderKv<B>> {
        if let DitEncoder::Layerwise(layers) = encoder
            && layers.len() != self.transformer_blocks.len()
        {
            return Err(Error::Input(format!("layer-wise DiT has {} blocks but was given {} encoder layers", self.transformer_blocks.len(), layers.len())));
        }
        let blocks = self.transformer_blocks.iter().enumerate().map(|(idx, block)| {
            block.is_cross().then(|| {
                let enc = match encoder {
                    DitEncoder::Shared(e) => e,
                    DitEncoder::Layerwise(layers) => &layers[idx],
                };
                block.attn1.project_kv(enc)
            })
        });
        Ok(EncoderKv { blocks: blocks.collect() })
    }

    /// [`Self::forward`] with the encoder's keys and values from [`Self::encoder_kv`].
    pub fn forward_kv(
        &self,
        hidden: Tensor<B, 3>,
        kv: &EncoderKv<B>,
        timestep: Tensor<B, 1>,
        encoder_mask: Option<&Tensor<B, 2, Bool>>,
        pre_output: bool,
    ) -> Result<Tensor<B, 3>> {
        if kv.blocks.len() != self.transformer_blocks.len() {
            return Err(Error::Input(format!("encoder keys and values for {} blocks, the DiT has {}", kv.blocks.len(), self.transformer_blocks.len())));
        }
        // `silu(temb)` is what every block's AdaLN and the output's modulation read: once here.
        let temb_act = silu(self.timestep_encoder.forward(timestep));
        // One mask (and one bias) for every cross-attention block.
        let encoder_mask = AttentionMask::new(encoder_mask.cloned(), false);
        let mut h = hidden;
        for (block, block_kv) in self.transformer_blocks.iter().zip(&kv.blocks) {
            h = match block_kv {
                Some(kv) => block.forward_kv(h, temb_act.clone(), kv, &encoder_mask),
                None => block.forward_activated(h, temb_act.clone(), None, None),
            };
        }
        if pre_output {
            return Ok(h);
        }
        let d = h.dims()[2];
        let emb = self.proj_out_1.forward(temb_act);
        // Here the chunk order is shift, then scale (unlike AdaLayerNorm).
        let shift = emb.clone().narrow(1, 0, d).unsqueeze_dim::<3>(1);
        let scale = emb.narrow(1, d, d).unsqueeze_dim::<3>(1);
        let h = self.norm_out.forward(h) * (scale + 1.0) + shift;
        Ok(self.proj_out_2.forward(h))
    }
}
