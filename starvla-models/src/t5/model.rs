//! transformers' `T5EncoderModel`: token embeddings (`shared`), a stack of pre-norm blocks
//! (self-attention with a learned relative-position bias, then a feed-forward), a final RMS norm.
//! Parameter paths are HF's (`encoder.block.0.layer.0.SelfAttention.q.weight`,
//! `encoder.block.0.layer.1.DenseReluDense.wi_0.weight`, `shared.weight`), so a snapshot loads
//! without a renaming table.

#![allow(non_snake_case)] // HF's module names: `SelfAttention`, `DenseReluDense`

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Embedding, EmbeddingConfig, Linear, LinearConfig};
use burn::tensor::activation::{gelu, relu, silu, softmax};
use burn::tensor::{Bool, DType, Int, Tensor, TensorData, backend::Backend};
use starvla_core::nn::{RmsNorm, RmsNormConfig, gelu_tanh};
use starvla_core::{Error, Result};

use super::config::{DenseActivation, T5Config};

/// The bucket of each relative position `key - query` (transformers'
/// `T5Attention._relative_position_bucket`): half the buckets for each direction
/// (`bidirectional`, the encoder), exact for small distances, logarithmic up to
/// `max_distance`, the last bucket beyond. The logarithm is taken in f32, as torch does.
pub fn relative_position_bucket(relative_position: i64, bidirectional: bool, num_buckets: usize, max_distance: usize) -> usize {
    let mut buckets = num_buckets as i64;
    let mut bucket = 0i64;
    let mut distance = relative_position;
    if bidirectional {
        buckets /= 2;
        if distance > 0 {
            bucket += buckets;
        }
        distance = distance.abs();
    } else {
        distance = -distance.min(0);
    }
    let max_exact = buckets / 2;
    if distance < max_exact {
        return (bucket + distance) as usize;
    }
    let ratio = (distance as f32 / max_exact as f32).ln() / (max_distance as f64 / max_exact as f64).ln() as f32;
    let large = max_exact + (ratio * (buckets - max_exact) as f32) as i64;
    (bucket + large.min(buckets - 1)) as usize
}

/// Config of [`T5Attention`].
#[derive(Config, Debug)]
pub struct T5AttentionConfig {
    pub d_model: usize,
    pub num_heads: usize,
    pub d_kv: usize,
    /// The first block holds the relative-position table every block reuses.
    pub has_relative_attention_bias: bool,
    pub num_buckets: usize,
    pub max_distance: usize,
}

impl T5AttentionConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> T5Attention<B> {
        let inner = self.num_heads * self.d_kv;
        let lin = |i, o| LinearConfig::new(i, o).with_bias(false).init(device);
        T5Attention {
            q: lin(self.d_model, inner),
            k: lin(self.d_model, inner),
            v: lin(self.d_model, inner),
            o: lin(inner, self.d_model),
            relative_attention_bias: self.has_relative_attention_bias.then(|| EmbeddingConfig::new(self.num_buckets, self.num_heads).init(device)),
            num_heads: self.num_heads,
            num_buckets: self.num_buckets,
            max_distance: self.max_distance,
        }
    }
}

/// T5's attention: no `1/sqrt(d)` scaling (T5 folds it into the initialisation) and an additive
/// per-head bias, which is why it is written out here rather than calling the shared attention
/// (that kernel takes a key mask, not a learned bias).
#[derive(Module, Debug)]
pub struct T5Attention<B: Backend> {
    pub q: Linear<B>,
    pub k: Linear<B>,
    pub v: Linear<B>,
    pub o: Linear<B>,
    /// `[num_buckets, num_heads]`, in the first block only.
    pub relative_attention_bias: Option<Embedding<B>>,
    pub num_heads: usize,
    pub num_buckets: usize,
    pub max_distance: usize,
}

impl<B: Backend> T5Attention<B> {
    /// The relative-position bias `[1, H, L, L]` of an encoder sequence of length `len`.
    pub fn compute_bias(&self, len: usize, device: &B::Device) -> Result<Tensor<B, 4>> {
        let table = self
            .relative_attention_bias
            .as_ref()
            .ok_or_else(|| Error::Input("this T5 attention layer holds no relative_attention_bias (only the first block does)".into()))?;
        let ids: Vec<i64> = (0..len)
            .flat_map(|q| (0..len).map(move |k| relative_position_bucket(k as i64 - q as i64, true, self.num_buckets, self.max_distance) as i64))
            .collect();
        let ids = Tensor::<B, 1, Int>::from_data(TensorData::new(ids, [len * len]), device);
        let values = table.weight.val().select(0, ids); // [L*L, H]
        Ok(values.reshape([len, len, self.num_heads]).permute([2, 0, 1]).unsqueeze_dim::<4>(0))
    }

    /// `x` `[B, L, D]`, `bias` `[B or 1, H, L, L]` (position bias plus the padding mask) -> `[B, L, D]`.
    pub fn forward(&self, x: Tensor<B, 3>, bias: &Tensor<B, 4>) -> Tensor<B, 3> {
        let [b, l, _] = x.dims();
        let split = |t: Tensor<B, 3>| {
            let inner = t.dims()[2];
            t.reshape([b, l, self.num_heads, inner / self.num_heads]).swap_dims(1, 2)
        };
        let (q, k, v) = (split(self.q.forward(x.clone())), split(self.k.forward(x.clone())), split(self.v.forward(x)));
        let dtype = q.dtype();
        let scores = q.matmul(k.swap_dims(2, 3)) + bias.clone().cast(dtype);
        // softmax in f32, as transformers does (`scores.float()`).
        let p = softmax(scores.cast(DType::F32), 3).cast(dtype);
        let ctx = p.matmul(v).swap_dims(1, 2);
        let inner = ctx.dims()[2] * ctx.dims()[3];
        self.o.forward(ctx.reshape([b, l, inner]))
    }
}

/// `T5DenseActDense` (`wi`, `wo`) or `T5DenseGatedActDense` (`wi_0`, `wi_1`, `wo`); the variants
/// add nothing to parameter paths.
#[derive(Module, Debug)]
#[allow(clippy::large_enum_variant)] // a few per block, built once: not worth a box
pub enum DenseReluDense<B: Backend> {
    Plain(DenseActDense<B>),
    Gated(DenseGatedActDense<B>),
}

#[derive(Module, Debug)]
pub struct DenseActDense<B: Backend> {
    pub wi: Linear<B>,
    pub wo: Linear<B>,
}

#[derive(Module, Debug)]
pub struct DenseGatedActDense<B: Backend> {
    pub wi_0: Linear<B>,
    pub wi_1: Linear<B>,
    pub wo: Linear<B>,
}

fn activate<B: Backend>(x: Tensor<B, 3>, act: DenseActivation) -> Tensor<B, 3> {
    match act {
        DenseActivation::Relu => relu(x),
        DenseActivation::GeluTanh => gelu_tanh(x),
        DenseActivation::Gelu => gelu(x),
        DenseActivation::Silu => silu(x),
    }
}

impl<B: Backend> DenseReluDense<B> {
    pub fn forward(&self, x: Tensor<B, 3>, act: DenseActivation) -> Tensor<B, 3> {
        match self {
            DenseReluDense::Plain(m) => m.wo.forward(activate(m.wi.forward(x), act)),
            DenseReluDense::Gated(m) => m.wo.forward(activate(m.wi_0.forward(x.clone()), act) * m.wi_1.forward(x)),
        }
    }
}

/// `layer.0`: RMS norm, self-attention, residual.
#[derive(Module, Debug)]
pub struct T5LayerSelfAttention<B: Backend> {
    pub SelfAttention: T5Attention<B>,
    pub layer_norm: RmsNorm<B>,
}

/// `layer.1`: RMS norm, feed-forward, residual.
#[derive(Module, Debug)]
pub struct T5LayerFf<B: Backend> {
    pub DenseReluDense: DenseReluDense<B>,
    pub layer_norm: RmsNorm<B>,
}

/// One entry of a block's `layer` list.
#[derive(Module, Debug)]
#[allow(clippy::large_enum_variant)] // a few per block, built once: not worth a box
pub enum T5Layer<B: Backend> {
    SelfAttention(T5LayerSelfAttention<B>),
    Ff(T5LayerFf<B>),
}

/// `T5Block` of the encoder: `layer = [self-attention, feed-forward]`.
#[derive(Module, Debug)]
pub struct T5Block<B: Backend> {
    pub layer: Vec<T5Layer<B>>,
}

impl<B: Backend> T5Block<B> {
    fn attention(&self) -> &T5Attention<B> {
        match &self.layer[0] {
            T5Layer::SelfAttention(a) => &a.SelfAttention,
            T5Layer::Ff(_) => unreachable!("a T5 block starts with its self-attention"),
        }
    }

    pub fn forward(&self, mut h: Tensor<B, 3>, bias: &Tensor<B, 4>, act: DenseActivation) -> Tensor<B, 3> {
        for layer in &self.layer {
            h = match layer {
                T5Layer::SelfAttention(a) => h.clone() + a.SelfAttention.forward(a.layer_norm.forward(h), bias),
                T5Layer::Ff(f) => h.clone() + f.DenseReluDense.forward(f.layer_norm.forward(h), act),
            };
        }
        h
    }
}

/// `T5Stack` as the encoder (its token embedding is the model's `shared`).
#[derive(Module, Debug)]
pub struct T5Stack<B: Backend> {
    pub block: Vec<T5Block<B>>,
    pub final_layer_norm: RmsNorm<B>,
}

/// What the encoder returns for `B` sequences of (padded) length `L`.
#[derive(Debug, Clone)]
pub struct T5EncoderOutput<B: Backend> {
    /// `[B, L, D]` after the final norm (transformers' `last_hidden_state`).
    pub last_hidden_state: Tensor<B, 3>,
    /// The embeddings and each block's output, before the final norm (transformers'
    /// `hidden_states` with `output_hidden_states`, whose last entry is normed).
    pub block_outputs: Vec<Tensor<B, 3>>,
}

/// `T5EncoderModel`.
#[derive(Module, Debug)]
pub struct T5EncoderModel<B: Backend> {
    /// `[vocab, D]`
    pub shared: Embedding<B>,
    pub encoder: T5Stack<B>,
    pub activation: DenseActivation,
}

impl<B: Backend> T5EncoderModel<B> {
    /// A randomly initialised encoder of `cfg`'s sizes.
    pub fn init(cfg: &T5Config, device: &B::Device) -> Result<Self> {
        let act = cfg.activation("<T5 config>")?;
        let lin = |i, o| LinearConfig::new(i, o).with_bias(false).init(device);
        let norm = || RmsNormConfig::new(cfg.d_model).with_eps(cfg.layer_norm_epsilon).init(device);
        let block = (0..cfg.num_layers)
            .map(|i| {
                let attention = T5AttentionConfig::new(
                    cfg.d_model,
                    cfg.num_heads,
                    cfg.d_kv,
                    i == 0,
                    cfg.relative_attention_num_buckets,
                    cfg.relative_attention_max_distance,
                );
                let ff = if cfg.is_gated() {
                    DenseReluDense::Gated(DenseGatedActDense {
                        wi_0: lin(cfg.d_model, cfg.d_ff),
                        wi_1: lin(cfg.d_model, cfg.d_ff),
                        wo: lin(cfg.d_ff, cfg.d_model),
                    })
                } else {
                    DenseReluDense::Plain(DenseActDense { wi: lin(cfg.d_model, cfg.d_ff), wo: lin(cfg.d_ff, cfg.d_model) })
                };
                T5Block {
                    layer: vec![
                        T5Layer::SelfAttention(T5LayerSelfAttention { SelfAttention: attention.init(device), layer_norm: norm() }),
                        T5Layer::Ff(T5LayerFf { DenseReluDense: ff, layer_norm: norm() }),
                    ],
                }
            })
            .collect();
        Ok(Self {
            shared: EmbeddingConfig::new(cfg.vocab_size, cfg.d_model).init(device),
            encoder: T5Stack { block, final_layer_norm: norm() },
            activation: act,
        })
    }

    /// Width of the outputs.
    pub fn hidden_size(&self) -> usize {
        self.shared.weight.dims()[1]
    }

    /// `input_ids` `[B, L]`, `attention_mask` `[B, L]` (`true` at real tokens; `None`: all real).
    pub fn forward(&self, input_ids: Tensor<B, 2, Int>, attention_mask: Option<&Tensor<B, 2, Bool>>) -> Result<T5EncoderOutput<B>> {
        let [b, l] = input_ids.dims();
        if l == 0 {
            return Err(Error::Input("T5 encoder: an empty sequence".into()));
        }
        let device = input_ids.device();
        let first = self.encoder.block.first().ok_or_else(|| Error::Input("T5 encoder without blocks".into()))?;
        let mut h = self.shared.forward(input_ids);
        // The first block's position bias, plus the padding mask (transformers adds
        // `finfo.min` at padded keys), shared by every block.
        let mut bias = first.attention().compute_bias(l, &device)?;
        if let Some(mask) = attention_mask {
            let pad = Tensor::<B, 2>::zeros([b, l], &device).mask_fill(mask.clone().bool_not(), f32::MIN).reshape([b, 1, 1, l]);
            bias = bias + pad;
        }
        let mut block_outputs = vec![h.clone()];
        for block in &self.encoder.block {
            h = block.forward(h, &bias, self.activation);
            block_outputs.push(h.clone());
        }
        Ok(T5EncoderOutput { last_hidden_state: self.encoder.final_layer_norm.forward(h), block_outputs })
    }
}
