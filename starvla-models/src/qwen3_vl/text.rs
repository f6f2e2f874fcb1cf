//! The Qwen3 language model of Qwen3-VL (HF `Qwen3VLTextModel`, parameters under
//! `model.language_model`): token embeddings, decoder layers (RMSNorm, GQA attention with
//! per-head RMSNorm on q and k, interleaved multimodal RoPE, SwiGLU MLP), final RMSNorm.
//! Deepstack visual features are added to the residual stream at the image tokens after the
//! first `len(deepstack)` layers, exactly where HF adds them.
//!
//! The same decoder is Qwen2.5-VL's Qwen2 text model (HF `Qwen2_5_VLTextModel`) with three
//! differences, all from the config: biases on q/k/v but not on o, no q/k norms, and the RoPE
//! sections laid out in contiguous chunks instead of interleaved.
//!
//! And Qwen3.5's hybrid text model (HF `Qwen3_5TextModel`): per `layer_types`, a layer mixes
//! tokens by Gated DeltaNet linear attention ([`crate::qwen3_5::gated_delta_net`], `linear_attn`)
//! or by full attention whose output is gated by `sigmoid` of a second half of `q_proj`
//! (`self_attn`); rotary on the first `partial_rotary_factor` of each head; every RMSNorm scales
//! by `1 + weight`.
use burn::config::Config;
use burn::module::Module;
use burn::nn::{Embedding, EmbeddingConfig, LinearConfig};
use burn::tensor::{Bool, Int, Tensor, backend::Backend};
use starvla_core::nn::{
    AttentionMask, LoraLinear, MropeLayout, RmsNorm, RmsNormConfig, RotaryEmbedding, RotaryEmbeddingConfig, SwiGluMlp, SwiGluMlpConfig, apply_partial_rotary,
    attention_masked,
};

use super::config::TextConfig;
use crate::qwen3_5::gated_delta_net::{GatedDeltaNet, GatedDeltaNetConfig, LinearState};

/// Config of [`TextAttention`].
#[derive(Config, Debug)]
pub struct TextAttentionConfig {
    pub hidden_size: usize,
    pub num_heads: usize,
    pub num_kv_heads: usize,
    pub head_dim: usize,
    /// Biases on `q_proj`, `k_proj`, `v_proj`.
    pub bias: bool,
    pub rms_norm_eps: f64,
    /// Bias on `o_proj` (Qwen3: as `bias`; Qwen2: none).
    #[config(default = false)]
    pub o_bias: bool,
    /// Per-head RMSNorm on q and k (Qwen3; Qwen2 has none).
    #[config(default = true)]
    pub qk_norm: bool,
    /// Qwen3.5: `q_proj` also gives a gate per output channel (`o * sigmoid(gate)`), laid out
    /// per head as `[query | gate]`.
    #[config(default = false)]
    pub output_gate: bool,
    /// Qwen3.5: the q/k norms scale by `1 + weight`.
    #[config(default = false)]
    pub norm_unit_offset: bool,
}

impl TextAttentionConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> TextAttention<B> {
        let lin = |i, o, bias| -> LoraLinear<B> { LinearConfig::new(i, o).with_bias(bias).init(device).into() };
        let norm = || self.qk_norm.then(|| RmsNormConfig::new(self.head_dim).with_eps(self.rms_norm_eps).with_unit_offset(self.norm_unit_offset).init(device));
        let q_width = self.num_heads * self.head_dim * if self.output_gate { 2 } else { 1 };
        TextAttention {
            q_proj: lin(self.hidden_size, q_width, self.bias),
            k_proj: lin(self.hidden_size, self.num_kv_heads * self.head_dim, self.bias),
            v_proj: lin(self.hidden_size, self.num_kv_heads * self.head_dim, self.bias),
            o_proj: lin(self.num_heads * self.head_dim, self.hidden_size, self.o_bias),
            q_norm: norm(),
            k_norm: norm(),
            num_heads: self.num_heads,
            num_kv_heads: self.num_kv_heads,
            head_dim: self.head_dim,
            output_gate: self.output_gate,
        }
    }
}

/// Causal grouped-query self-attention.
#[derive(Module, Debug)]
pub struct TextAttention<B: Backend> {
    pub q_proj: LoraLinear<B>,
    pub k_proj: LoraLinear<B>,
    pub v_proj: LoraLinear<B>,
    pub o_proj: LoraLinear<B>,
    /// `None` in Qwen2.5-VL.
    pub q_norm: Option<RmsNorm<B>>,
    pub k_norm: Option<RmsNorm<B>>,
    pub num_heads: usize,
    pub num_kv_heads: usize,
    pub head_dim: usize,
    pub output_gate: bool,
}

/// What one layer keeps of the tokens seen so far.
#[derive(Debug, Clone)]
pub enum LayerCache<B: Backend> {
    /// Full attention: keys and values, each `[B, Hkv, T, head_dim]`, rotary already applied.
    Attention { key: Tensor<B, 4>, value: Tensor<B, 4> },
    /// Linear attention: a fixed-size state.
    Linear(LinearState<B>),
}

/// The cache of every decoder layer.
#[derive(Debug, Clone)]
pub struct KvCache<B: Backend> {
    pub layers: Vec<Option<LayerCache<B>>>,
    /// Tokens seen so far.
    pub tokens: usize,
}

impl<B: Backend> KvCache<B> {
    pub fn new(num_layers: usize) -> Self {
        Self { layers: vec![None; num_layers], tokens: 0 }
    }

    /// Tokens cached so far (0 when empty).
    pub fn len(&self) -> usize {
        self.tokens
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl<B: Backend> TextAttention<B> {
    /// `x`: `[B, L, H]`; `cos`/`sin`: `[B, L, head_dim]`; `mask`: [`causal_mask`] of the key mask
    /// `[B, T]` over cached + new tokens (`true` = real). Returns `[B, L, H]`.
    pub fn forward(
        &self,
        x: Tensor<B, 3>,
        cos: &Tensor<B, 3>,
        sin: &Tensor<B, 3>,
        mask: &AttentionMask<B>,
        cache: Option<&mut Option<LayerCache<B>>>,
    ) -> Tensor<B, 3> {
        let [b, l, _] = x.dims();
        let hd = self.head_dim;
        let heads = |t: Tensor<B, 3>, n: usize| t.reshape([b, l, n, hd]);
        let norm = |n: &Option<RmsNorm<B>>, t: Tensor<B, 4>| match n {
            Some(n) => n.forward(t),
            None => t,
        };
        let (q, gate) = if self.output_gate {
            let qg = self.q_proj.forward(x.clone()).reshape([b, l, self.num_heads, 2 * hd]);
            (qg.clone().narrow(3, 0, hd), Some(qg.narrow(3, hd, hd).reshape([b, l, self.num_heads * hd])))
        } else {
            (heads(self.q_proj.forward(x.clone()), self.num_heads), None)
        };
        let q = norm(&self.q_norm, q).swap_dims(1, 2);
        let k = norm(&self.k_norm, heads(self.k_proj.forward(x.clone()), self.num_kv_heads)).swap_dims(1, 2);
        let v = heads(self.v_proj.forward(x), self.num_kv_heads).swap_dims(1, 2);
        let q = apply_partial_rotary(q, cos, sin);
        let mut k = apply_partial_rotary(k, cos, sin);
        let mut v = v;
        if let Some(slot) = cache {
            if let Some(LayerCache::Attention { key, value }) = slot.take() {
                k = Tensor::cat(vec![key, k], 2);
                v = Tensor::cat(vec![value, v], 2);
            }
            *slot = Some(LayerCache::Attention { key: k.clone(), value: v.clone() });
        }
        // Grouped-query heads as they are: `attention` reads each key/value head for its group.
        let o = attention_masked(q, k, v, mask, None).swap_dims(1, 2).reshape([b, l, self.num_heads * hd]);
        let o = match gate {
            Some(g) => o * burn::tensor::activation::sigmoid(g),
            None => o,
        };
        self.o_proj.forward(o)
    }
}

/// Config of [`DecoderLayer`].
#[derive(Config, Debug)]
pub struct DecoderLayerConfig {
    pub attention: TextAttentionConfig,
    pub intermediate_size: usize,
    /// Qwen3.5: the layer's token mixer is this linear attention instead of `attention`.
    pub linear_attention: Option<GatedDeltaNetConfig>,
    /// Qwen3.5: the layer norms scale by `1 + weight`.
    #[config(default = false)]
    pub norm_unit_offset: bool,
}

impl DecoderLayerConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> DecoderLayer<B> {
        let h = self.attention.hidden_size;
        let norm = || RmsNormConfig::new(h).with_eps(self.attention.rms_norm_eps).with_unit_offset(self.norm_unit_offset).init(device);
        DecoderLayer {
            self_attn: self.linear_attention.is_none().then(|| self.attention.init(device)),
            linear_attn: self.linear_attention.as_ref().map(|c| c.init(device)),
            mlp: SwiGluMlpConfig::new(h, self.intermediate_size).init(device),
            input_layernorm: norm(),
            post_attention_layernorm: norm(),
        }
    }
}

/// Pre-norm decoder layer: one token mixer (`self_attn` or `linear_attn`), then the MLP.
#[derive(Module, Debug)]
pub struct DecoderLayer<B: Backend> {
    pub self_attn: Option<TextAttention<B>>,
    pub linear_attn: Option<GatedDeltaNet<B>>,
    pub mlp: SwiGluMlp<B>,
    pub input_layernorm: RmsNorm<B>,
    pub post_attention_layernorm: RmsNorm<B>,
}

/// What every layer of one decoder pass shares.
#[derive(Debug)]
pub struct LayerInputs<B: Backend> {
    /// Rotary tables `[B, L, rotary_dim]`.
    pub cos: Tensor<B, 3>,
    pub sin: Tensor<B, 3>,
    /// The attention layers' mask.
    pub mask: AttentionMask<B>,
    /// The linear layers' `[B, L, 1]` zeros at left padding (`None`: no padding among the new
    /// tokens).
    pub padding: Option<Tensor<B, 3>>,
}

impl<B: Backend> LayerInputs<B> {
    /// For new tokens at `positions` `[A, B, L]` with `key_mask` `[B, T]` over cached + new
    /// tokens (`true` = real); `linear`: whether any layer is a linear one (only those read
    /// `padding`, which costs a look at the mask).
    pub fn new(rotary: &RotaryEmbedding<B>, positions: Tensor<B, 3, Int>, key_mask: &Tensor<B, 2, Bool>, linear: bool) -> Self {
        let (cos, sin) = rotary.cos_sin(positions.clone());
        let [b, t] = key_mask.dims();
        let l = positions.dims()[2];
        let padding = linear
            .then(|| key_mask.clone().narrow(1, t - l, l))
            .filter(|new| new.clone().bool_not().any().into_data().iter::<bool>().next().unwrap_or(false))
            .map(|new| new.float().reshape([b, l, 1]));
        Self { cos, sin, mask: causal_mask(key_mask), padding }
    }
}

impl<B: Backend> DecoderLayer<B> {
    /// `[B, L, H]` -> `[B, L, H]`.
    pub fn forward(&self, x: Tensor<B, 3>, inputs: &LayerInputs<B>, cache: Option<&mut Option<LayerCache<B>>>) -> Tensor<B, 3> {
        let normed = self.input_layernorm.forward(x.clone());
        let mixed = match (&self.self_attn, &self.linear_attn) {
            (Some(attn), _) => attn.forward(normed, &inputs.cos, &inputs.sin, &inputs.mask, cache),
            (None, Some(linear)) => match cache {
                Some(slot) => {
                    let prev = match slot.take() {
                        Some(LayerCache::Linear(s)) => Some(s),
                        _ => None,
                    };
                    let (y, state) = linear.forward(normed, inputs.padding.as_ref(), prev, true);
                    *slot = state.map(LayerCache::Linear);
                    y
                }
                None => linear.forward(normed, inputs.padding.as_ref(), None, false).0,
            },
            (None, None) => unreachable!("a decoder layer has a token mixer"),
        };
        let h = x + mixed;
        h.clone() + self.mlp.forward(self.post_attention_layernorm.forward(h))
    }
}

/// Config of [`TextModel`].
#[derive(Config, Debug)]
pub struct TextModelConfig {
    pub vocab_size: usize,
    pub num_layers: usize,
    pub layer: DecoderLayerConfig,
    pub rope_theta: f64,
    pub mrope_section: [usize; 3],
    /// Qwen3-VL interleaves the sections, Qwen2.5-VL chunks them.
    #[config(default = "MropeLayout::Interleaved")]
    pub mrope_layout: MropeLayout,
    /// Channels of each head that rotate (`head_dim * partial_rotary_factor`; `None`: all).
    #[config(default = "None")]
    pub rotary_dim: Option<usize>,
    /// Qwen3.5: which layers mix tokens by `layer.linear_attention` (the rest attend); empty:
    /// every layer attends.
    #[config(default = "Vec::new()")]
    pub linear_layers: Vec<bool>,
}

impl TextModelConfig {
    pub fn from_hf(c: &TextConfig) -> Self {
        let s = c.mrope_section();
        let qwen2 = c.model_type.as_deref() == Some("qwen2_5_vl_text");
        let qwen3_5 = c.model_type.as_deref() == Some("qwen3_5_text");
        let attention =
            TextAttentionConfig::new(c.hidden_size, c.num_attention_heads, c.num_kv_heads(), c.head_dim(), qwen2 || c.attention_bias, c.rms_norm_eps)
                .with_o_bias(!qwen2 && c.attention_bias)
                .with_qk_norm(!qwen2)
                .with_output_gate(qwen3_5)
                .with_norm_unit_offset(qwen3_5);
        let mut layer = DecoderLayerConfig::new(attention, c.intermediate_size).with_norm_unit_offset(qwen3_5);
        let mut linear_layers = Vec::new();
        if qwen3_5 {
            layer.linear_attention = Some(c.linear_attention());
            linear_layers = c.layer_types().iter().map(|t| t == "linear_attention").collect();
        }
        Self::new(c.vocab_size, c.num_hidden_layers, layer, c.rope_theta(), [s[0], s[1], s[2]])
            .with_mrope_layout(if qwen2 { MropeLayout::Chunked } else { MropeLayout::Interleaved })
            .with_rotary_dim(Some(c.rotary_dim()))
            .with_linear_layers(linear_layers)
    }

    pub fn init<B: Backend>(&self, device: &B::Device) -> TextModel<B> {
        let h = self.layer.attention.hidden_size;
        let layer = |i: usize| {
            let linear = self.linear_layers.get(i).copied().unwrap_or(false);
            let mut c = self.layer.clone();
            if !linear {
                c.linear_attention = None;
            }
            c.init(device)
        };
        TextModel {
            embed_tokens: EmbeddingConfig::new(self.vocab_size, h).init(device),
            layers: (0..self.num_layers).map(layer).collect(),
            norm: RmsNormConfig::new(h).with_eps(self.layer.attention.rms_norm_eps).with_unit_offset(self.layer.norm_unit_offset).init(device),
            rotary_emb: RotaryEmbeddingConfig::new(self.rotary_dim.unwrap_or(self.layer.attention.head_dim))
                .with_theta(self.rope_theta)
                .with_mrope_section(Some(self.mrope_section))
                .with_mrope_layout(self.mrope_layout)
                .init(device),
        }
    }
}

/// Deepstack features to add after the first layers.
#[derive(Debug, Clone)]
pub struct Deepstack<B: Backend> {
    /// `[B * L]` row index into `[0 | features]`: 0 for non-image tokens, `k + 1` for the k-th
    /// image token of the batch (row-major over batch and sequence).
    pub gather: Tensor<B, 1, Int>,
    /// One `[tokens, H]` per level; level `k` is added after decoder layer `k + 1`.
    pub features: Vec<Tensor<B, 2>>,
}

/// HF `Qwen3VLTextModel` (and `Qwen2_5_VLTextModel`, `Qwen3_5TextModel`).
#[derive(Module, Debug)]
pub struct TextModel<B: Backend> {
    pub embed_tokens: Embedding<B>,
    pub layers: Vec<DecoderLayer<B>>,
    pub norm: RmsNorm<B>,
    pub rotary_emb: RotaryEmbedding<B>,
}

impl<B: Backend> TextModel<B> {
    /// Whether any layer mixes tokens by linear attention (Qwen3.5).
    pub fn has_linear_layers(&self) -> bool {
        self.layers.iter().any(|l| l.linear_attn.is_some())
    }

    /// `ids`: `[B, L]` -> `[B, L, H]`.
    pub fn embed(&self, ids: Tensor<B, 2, Int>) -> Tensor<B, 3> {
        self.embed_tokens.forward(ids)
    }

    /// Runs the decoder on `inputs_embeds` `[B, L, H]` with multimodal `positions` `[3, B, L]`
    /// and `key_mask` `[B, T]` (cached + new tokens, `true` = real).
    ///
    /// Returns HF's `hidden_states` when `all_hidden` (`L + 1` entries: the embeddings, the output
    /// of each decoder layer before any deepstack addition, and for the last entry the output
    /// after the final norm), else only the final normed output.
    pub fn forward(
        &self,
        inputs_embeds: Tensor<B, 3>,
        positions: Tensor<B, 3, Int>,
        key_mask: &Tensor<B, 2, Bool>,
        deepstack: Option<&Deepstack<B>>,
        mut cache: Option<&mut KvCache<B>>,
        all_hidden: bool,
    ) -> Vec<Tensor<B, 3>> {
        let new_tokens = positions.dims()[2];
        let inputs = LayerInputs::new(&self.rotary_emb, positions, key_mask, self.has_linear_layers());
        let mut hidden = Vec::new();
        if all_hidden {
            hidden.push(inputs_embeds.clone());
        }
        let mut x = inputs_embeds;
        for (i, layer) in self.layers.iter().enumerate() {
            let slot = cache.as_deref_mut().map(|c| &mut c.layers[i]);
            x = layer.forward(x, &inputs, slot);
            if all_hidden && i + 1 < self.layers.len() {
                hidden.push(x.clone());
            }
            if let Some(ds) = deepstack
                && let Some(feat) = ds.features.get(i)
            {
                x = add_deepstack(x, &ds.gather, feat);
            }
        }
        if let Some(c) = cache {
            c.tokens += new_tokens;
        }
        hidden.push(self.norm.forward(x));
        hidden
    }
}

/// The decoder's mask: causal over `key_mask` `[B, T]` (`true` = real token), built once per
/// forward for all layers.
pub fn causal_mask<B: Backend>(key_mask: &Tensor<B, 2, Bool>) -> AttentionMask<B> {
    AttentionMask::new(Some(key_mask.clone()), true)
}

/// `x` `[B, L, H]` plus one deepstack level `feature` `[tokens, H]` at the image tokens
/// (`gather`: [`Deepstack::gather`]).
pub fn add_deepstack<B: Backend>(x: Tensor<B, 3>, gather: &Tensor<B, 1, Int>, feature: &Tensor<B, 2>) -> Tensor<B, 3> {
    let [b, l, h] = x.dims();
    let dtype = x.dtype();
    let zeros = Tensor::<B, 2>::zeros([1, h], &x.device()).cast(dtype);
    let table = Tensor::cat(vec![zeros, feature.clone().cast(dtype)], 0);
    x + table.select(0, gather.clone()).reshape([b, l, h])
}
