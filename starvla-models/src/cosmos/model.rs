//! diffusers' `CosmosTransformer3DModel` (Cosmos-Predict2's DiT, text-to-world and
//! video-to-world): patch embedding of the latents (with the condition and padding masks as
//! extra channels), 3-D rotary embeddings, optional learnable positional embeddings, the
//! timestep embedding, blocks of adaLN-LoRA-modulated self-attention, cross-attention to the text
//! embeddings and a GELU MLP, each gated, and the modulated output projection. Parameter paths
//! are diffusers' (`transformer_blocks.0.attn1.to_q.weight`, `time_embed.t_embedder.linear_1.weight`).
//! Not built: Cosmos-Transfer's image context and control-net residuals.

use burn::module::{Module, Param};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::{gelu, silu};
use burn::tensor::{Bool, DType, Tensor, TensorData, backend::Backend};
use starvla_core::nn::{AttentionMask, LayerNorm, LayerNormConfig, RmsNorm, RmsNormConfig, apply_rotary_f32, attention_masked, timestep_embedding};
use starvla_core::{Error, Result};

use super::config::CosmosTransformerConfig;
use crate::heads::flow::dit::{FeedForward, FeedForwardConfig};

fn linear<B: Backend>(i: usize, o: usize, bias: bool, device: &B::Device) -> Linear<B> {
    LinearConfig::new(i, o).with_bias(bias).init(device)
}

/// `CosmosEmbedding`'s MLP: `linear_2(silu(linear_1(t)))` to `3 * hidden` (no biases).
#[derive(Module, Debug)]
pub struct CosmosTimestepEmbedding<B: Backend> {
    pub linear_1: Linear<B>,
    pub linear_2: Linear<B>,
}

/// `CosmosEmbedding`: the sinusoid of the timestep through the MLP (`temb`) and, RMS-normed, as the
/// `embedded_timestep` every modulation reads.
#[derive(Module, Debug)]
pub struct CosmosEmbedding<B: Backend> {
    pub t_embedder: CosmosTimestepEmbedding<B>,
    pub norm: RmsNorm<B>,
}

impl<B: Backend> CosmosEmbedding<B> {
    /// `timesteps` `[N]` -> (`temb` `[N, 3D]`, `embedded_timestep` `[N, D]`).
    pub fn forward(&self, timesteps: Tensor<B, 1>) -> (Tensor<B, 2>, Tensor<B, 2>) {
        let d = self.norm.weight.dims()[0];
        let proj = timestep_embedding(timesteps, d, true, 0.0, 1.0, 10000.0).cast(self.t_embedder.linear_1.weight.val().dtype());
        let temb = self.t_embedder.linear_2.forward(silu(self.t_embedder.linear_1.forward(proj.clone())));
        (temb, self.norm.forward(proj))
    }
}

/// `CosmosAdaLayerNormZero`: `norm(x) * (1 + scale) + shift` and the gate, from
/// `linear_2(linear_1(silu(embedded_timestep))) + temb` chunked as shift, scale, gate.
#[derive(Module, Debug)]
pub struct CosmosAdaLayerNormZero<B: Backend> {
    pub norm: LayerNorm<B>,
    pub linear_1: Linear<B>,
    pub linear_2: Linear<B>,
}

impl<B: Backend> CosmosAdaLayerNormZero<B> {
    /// `x` `[B, S, D]`, `embedded` `[B, 1 or S, D]`, `temb` `[B, 1 or S, 3D]` -> (normed, gate).
    pub fn forward(&self, x: Tensor<B, 3>, embedded: &Tensor<B, 3>, temb: &Tensor<B, 3>) -> (Tensor<B, 3>, Tensor<B, 3>) {
        let d = x.dims()[2];
        let e = self.linear_2.forward(self.linear_1.forward(silu(embedded.clone()))) + temb.clone();
        let (shift, scale, gate) = (e.clone().narrow(2, 0, d), e.clone().narrow(2, d, d), e.narrow(2, 2 * d, d));
        (self.norm.forward(x) * (scale + 1.0) + shift, gate)
    }
}

/// `CosmosAdaLayerNorm` (the output's): shift and scale from `linear_2(linear_1(silu(e))) +
/// temb[..., :2D]`.
#[derive(Module, Debug)]
pub struct CosmosAdaLayerNorm<B: Backend> {
    pub norm: LayerNorm<B>,
    pub linear_1: Linear<B>,
    pub linear_2: Linear<B>,
}

impl<B: Backend> CosmosAdaLayerNorm<B> {
    pub fn forward(&self, x: Tensor<B, 3>, embedded: &Tensor<B, 3>, temb: &Tensor<B, 3>) -> Tensor<B, 3> {
        let d = x.dims()[2];
        let e = self.linear_2.forward(self.linear_1.forward(silu(embedded.clone()))) + temb.clone().narrow(2, 0, 2 * d);
        let (shift, scale) = (e.clone().narrow(2, 0, d), e.narrow(2, d, d));
        self.norm.forward(x) * (scale + 1.0) + shift
    }
}

/// diffusers' `Attention` as Cosmos configures it: q/k/v without bias, RMS-normed per head
/// (`qk_norm="rms_norm"`, eps 1e-5), rotary on self-attention, `to_out.0` without bias.
#[derive(Module, Debug)]
pub struct CosmosAttention<B: Backend> {
    pub to_q: Linear<B>,
    pub to_k: Linear<B>,
    pub to_v: Linear<B>,
    pub norm_q: RmsNorm<B>,
    pub norm_k: RmsNorm<B>,
    pub to_out: Vec<Linear<B>>,
    pub heads: usize,
}

impl<B: Backend> CosmosAttention<B> {
    fn new(query_dim: usize, kv_dim: usize, heads: usize, head_dim: usize, device: &B::Device) -> Self {
        let inner = heads * head_dim;
        let norm = || RmsNormConfig::new(head_dim).with_eps(1e-5).init(device);
        Self {
            to_q: linear(query_dim, inner, false, device),
            to_k: linear(kv_dim, inner, false, device),
            to_v: linear(kv_dim, inner, false, device),
            norm_q: norm(),
            norm_k: norm(),
            to_out: vec![linear(inner, query_dim, false, device)],
            heads,
        }
    }

    /// `x` `[B, S, D]` attends to `context` `[B, Sc, Dc]` (itself when `None`), with `rotary`
    /// (cos, sin `[1, S, dh]`) on queries and keys of self-attention and `mask` over the keys.
    pub fn forward(
        &self,
        x: Tensor<B, 3>,
        context: Option<&Tensor<B, 3>>,
        rotary: Option<&(Tensor<B, 3>, Tensor<B, 3>)>,
        mask: &AttentionMask<B>,
    ) -> Tensor<B, 3> {
        let [b, s, _] = x.dims();
        let ctx = context.cloned().unwrap_or_else(|| x.clone());
        let split = |t: Tensor<B, 3>| {
            let [b, l, inner] = t.dims();
            t.reshape([b, l, self.heads, inner / self.heads]).swap_dims(1, 2)
        };
        let mut q = self.norm_q.forward(split(self.to_q.forward(x)));
        let mut k = self.norm_k.forward(split(self.to_k.forward(ctx.clone())));
        let v = split(self.to_v.forward(ctx));
        if let Some((cos, sin)) = rotary {
            q = apply_rotary_f32(q, cos, sin);
            k = apply_rotary_f32(k, cos, sin);
        }
        let out = attention_masked(q, k, v, mask, None).swap_dims(1, 2);
        let inner = out.dims()[2] * out.dims()[3];
        self.to_out[0].forward(out.reshape([b, s, inner]))
    }
}

/// `CosmosTransformerBlock`: gated self-attention (rotary), cross-attention to the text, MLP.
#[derive(Module, Debug)]
pub struct CosmosTransformerBlock<B: Backend> {
    pub norm1: CosmosAdaLayerNormZero<B>,
    pub attn1: CosmosAttention<B>,
    pub norm2: CosmosAdaLayerNormZero<B>,
    pub attn2: CosmosAttention<B>,
    pub norm3: CosmosAdaLayerNormZero<B>,
    pub ff: FeedForward<B>,
}

/// What a block reads besides the tokens.
pub struct BlockInputs<'a, B: Backend> {
    pub text: &'a Tensor<B, 3>,
    pub text_mask: &'a AttentionMask<B>,
    pub embedded: &'a Tensor<B, 3>,
    pub temb: &'a Tensor<B, 3>,
    pub rotary: &'a (Tensor<B, 3>, Tensor<B, 3>),
    pub extra_pos: Option<&'a Tensor<B, 3>>,
}

impl<B: Backend> CosmosTransformerBlock<B> {
    pub fn forward(&self, mut h: Tensor<B, 3>, inputs: &BlockInputs<'_, B>) -> Tensor<B, 3> {
        if let Some(p) = inputs.extra_pos {
            h = h + p.clone();
        }
        let none = AttentionMask::new(None, false);
        let (n, gate) = self.norm1.forward(h.clone(), inputs.embedded, inputs.temb);
        h = h + gate * self.attn1.forward(n, None, Some(inputs.rotary), &none);
        let (n, gate) = self.norm2.forward(h.clone(), inputs.embedded, inputs.temb);
        h = h + gate * self.attn2.forward(n, Some(inputs.text), None, inputs.text_mask);
        let (n, gate) = self.norm3.forward(h.clone(), inputs.embedded, inputs.temb);
        h.clone() + gate * self.ff.forward(n)
    }
}

/// `CosmosLearnablePositionalEmbed`: per-axis tables summed, each token's vector normalised.
#[derive(Module, Debug)]
pub struct CosmosLearnablePositionalEmbed<B: Backend> {
    pub pos_emb_t: Param<Tensor<B, 2>>,
    pub pos_emb_h: Param<Tensor<B, 2>>,
    pub pos_emb_w: Param<Tensor<B, 2>>,
}

impl<B: Backend> CosmosLearnablePositionalEmbed<B> {
    /// `[1, T*H*W, D]` for a latent grid of `[T, H, W]` patches.
    pub fn forward(&self, grid: [usize; 3]) -> Result<Tensor<B, 3>> {
        let [t, h, w] = grid;
        let tables = [&self.pos_emb_t, &self.pos_emb_h, &self.pos_emb_w];
        for (n, table) in [t, h, w].iter().zip(tables) {
            if *n > table.dims()[0] {
                return Err(Error::Input(format!("a latent grid of {grid:?} patches exceeds the positional tables' max_size")));
            }
        }
        let d = self.pos_emb_t.dims()[1];
        let et = self.pos_emb_t.val().narrow(0, 0, t).reshape([t, 1, 1, d]);
        let eh = self.pos_emb_h.val().narrow(0, 0, h).reshape([1, h, 1, d]);
        let ew = self.pos_emb_w.val().narrow(0, 0, w).reshape([1, 1, w, d]);
        let emb = (et + eh + ew).reshape([t * h * w, d]).cast(DType::F32);
        // `eps + ||emb|| * sqrt(numel(norm) / numel(emb))`, i.e. `sqrt(1 / D)`.
        let norm = emb.clone().powi_scalar(2).sum_dim(1).sqrt().mul_scalar((1.0 / d as f64).sqrt()).add_scalar(1e-6);
        Ok((emb / norm).unsqueeze_dim::<3>(0))
    }
}

/// `cos`, `sin` `[1, T*H*W, dh]` of `CosmosRotaryPosEmbed` for a grid of `[T, H, W]` patches:
/// the head width split into `t | h | w` parts (`dh/6*2` each for h and w, the rest for t), each
/// with its NTK-scaled base, the whole repeated twice (rotate-half pairs); `fps` scales the time
/// axis of videos (`None`: images).
pub fn cosmos_rotary(head_dim: usize, grid: [usize; 3], rope_scale: [f64; 3], fps: Option<f64>) -> (Vec<f32>, Vec<f32>) {
    const BASE_FPS: f64 = 24.0;
    let dim_h = head_dim / 6 * 2;
    let dim_w = dim_h;
    let dim_t = head_dim - dim_h - dim_w;
    let ntk = |scale: f64, dim: usize| scale.powf(dim as f64 / (dim as f64 - 2.0));
    // torch: `1 / (theta ** (arange(0, dim, 2)[: dim // 2] / dim))` in f32.
    let freqs = |theta: f64, dim: usize| -> Vec<f32> { (0..dim / 2).map(|i| 1.0 / (theta as f32).powf((2 * i) as f32 / dim as f32)).collect() };
    let (ft, fh, fw) = (
        freqs(10000.0 * ntk(rope_scale[0], dim_t), dim_t),
        freqs(10000.0 * ntk(rope_scale[1], dim_h), dim_h),
        freqs(10000.0 * ntk(rope_scale[2], dim_w), dim_w),
    );
    let [t, h, w] = grid;
    let (mut cos, mut sin) = (Vec::with_capacity(t * h * w * head_dim), Vec::with_capacity(t * h * w * head_dim));
    for ti in 0..t {
        let pt = match fps {
            Some(f) => ti as f32 / f as f32 * BASE_FPS as f32,
            None => ti as f32,
        };
        for hi in 0..h {
            for wi in 0..w {
                let half: Vec<f32> = ft.iter().map(|f| pt * f).chain(fh.iter().map(|f| hi as f32 * f)).chain(fw.iter().map(|f| wi as f32 * f)).collect();
                for _ in 0..2 {
                    cos.extend(half.iter().map(|a| a.cos()));
                    sin.extend(half.iter().map(|a| a.sin()));
                }
            }
        }
    }
    (cos, sin)
}

/// What [`CosmosTransformer3DModel::forward`] returns.
#[derive(Debug, Clone)]
pub struct CosmosOutput<B: Backend> {
    /// `[B, C_out, T, H, W]`: the denoiser's output.
    pub sample: Tensor<B, 5>,
    /// Each block's output tokens `[B, T'*H'*W', D]` (StarVLA's `extract_layers` reads these).
    pub block_outputs: Vec<Tensor<B, 3>>,
}

/// `CosmosTransformer3DModel`.
#[derive(Module, Debug)]
pub struct CosmosTransformer3DModel<B: Backend> {
    pub patch_embed: CosmosPatchEmbed<B>,
    pub learnable_pos_embed: Option<CosmosLearnablePositionalEmbed<B>>,
    pub time_embed: CosmosEmbedding<B>,
    pub transformer_blocks: Vec<CosmosTransformerBlock<B>>,
    pub norm_out: CosmosAdaLayerNorm<B>,
    pub proj_out: Linear<B>,
    /// `use_crossattn_projection`: `Sequential(Linear, GELU)`, path `crossattn_proj.0`.
    pub crossattn_proj: Vec<Linear<B>>,
    pub patch_size: [usize; 3],
    pub rope_scale: [f64; 3],
    pub head_dim: usize,
    pub concat_padding_mask: bool,
}

/// `CosmosPatchEmbed`: `[p_t, p_h, p_w]` patches of every channel through one Linear (no bias).
#[derive(Module, Debug)]
pub struct CosmosPatchEmbed<B: Backend> {
    pub proj: Linear<B>,
}

impl<B: Backend> CosmosTransformer3DModel<B> {
    pub fn init(cfg: &CosmosTransformerConfig, device: &B::Device) -> Self {
        let d = cfg.hidden_size();
        let [pt, ph, pw] = cfg.patch_size;
        let lora = cfg.adaln_lora_dim;
        let zero = |k: usize| CosmosAdaLayerNormZero {
            norm: LayerNormConfig::new(d).with_eps(1e-6).with_affine(false).init(device),
            linear_1: linear(d, lora, false, device),
            linear_2: linear(lora, k * d, false, device),
        };
        let (heads, dh) = (cfg.num_attention_heads, cfg.attention_head_dim);
        let blocks = (0..cfg.num_layers)
            .map(|_| CosmosTransformerBlock {
                norm1: zero(3),
                attn1: CosmosAttention::new(d, d, heads, dh, device),
                norm2: zero(3),
                attn2: CosmosAttention::new(d, cfg.text_embed_dim, heads, dh, device),
                norm3: zero(3),
                ff: FeedForwardConfig::new(d).with_inner_dim(Some((d as f64 * cfg.mlp_ratio) as usize)).with_bias(false).with_approximate(false).init(device),
            })
            .collect();
        let max = |i: usize| cfg.max_size[i] / cfg.patch_size[i];
        let table = |n: usize| Param::from_tensor(Tensor::zeros([n, d], device));
        Self {
            patch_embed: CosmosPatchEmbed { proj: linear(cfg.patch_in_channels() * pt * ph * pw, d, false, device) },
            learnable_pos_embed: cfg.extra_pos_embed_type.is_some().then(|| CosmosLearnablePositionalEmbed {
                pos_emb_t: table(max(0)),
                pos_emb_h: table(max(1)),
                pos_emb_w: table(max(2)),
            }),
            time_embed: CosmosEmbedding {
                t_embedder: CosmosTimestepEmbedding { linear_1: linear(d, d, false, device), linear_2: linear(d, 3 * d, false, device) },
                norm: RmsNormConfig::new(d).with_eps(1e-6).init(device),
            },
            transformer_blocks: blocks,
            norm_out: CosmosAdaLayerNorm {
                norm: LayerNormConfig::new(d).with_eps(1e-6).with_affine(false).init(device),
                linear_1: linear(d, lora, false, device),
                linear_2: linear(lora, 2 * d, false, device),
            },
            proj_out: linear(d, pt * ph * pw * cfg.out_channels, false, device),
            crossattn_proj: if cfg.use_crossattn_projection {
                vec![linear(cfg.crossattn_proj_in_channels, cfg.encoder_hidden_states_channels, true, device)]
            } else {
                Vec::new()
            },
            patch_size: cfg.patch_size,
            rope_scale: cfg.rope_scale,
            head_dim: dh,
            concat_padding_mask: cfg.concat_padding_mask,
        }
    }

    /// The denoiser on `latents` `[B, C, T, H, W]` at `timestep` `[B, 1]` (one per example) or
    /// `[B, T]` (one per latent frame, as video-to-world conditions its first frames), reading
    /// `text` `[B, S, Dt]` under `text_mask` `[B, S]` (`true` at real tokens; `None`: all).
    /// `condition_mask` `[B, 1, T, H, W]` is concatenated when given (models whose `in_channels`
    /// counts it); `padding_mask` `[1, 1, h, w]` is resized (nearest) to the latents' `H x W`
    /// (`None`: zeros, as the pipelines pass); `fps` scales the rotary time axis of videos.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        latents: Tensor<B, 5>,
        timestep: Tensor<B, 2>,
        text: Tensor<B, 3>,
        text_mask: Option<&Tensor<B, 2, Bool>>,
        condition_mask: Option<Tensor<B, 5>>,
        padding_mask: Option<Tensor<B, 4>>,
        fps: Option<f64>,
    ) -> Result<CosmosOutput<B>> {
        let [b, _, t, h, w] = latents.dims();
        let [pt, ph, pw] = self.patch_size;
        if t % pt != 0 || h % ph != 0 || w % pw != 0 {
            return Err(Error::Input(format!("latents of [T, H, W] = [{t}, {h}, {w}] are not a whole number of {:?} patches", self.patch_size)));
        }
        let device = latents.device();
        let dtype = self.proj_out.weight.val().dtype();
        let mut x = latents.cast(dtype);
        if let Some(c) = condition_mask {
            x = Tensor::cat(vec![x, c.cast(dtype)], 1);
        }
        if self.concat_padding_mask {
            let pad = match padding_mask {
                Some(m) => nearest_resize(m, h, w)?.cast(dtype),
                None => Tensor::<B, 4>::zeros([1, 1, h, w], &device).cast(dtype),
            };
            x = Tensor::cat(vec![x, pad.unsqueeze_dim::<5>(2).repeat_dim(0, b).repeat_dim(2, t)], 1);
        }
        let c_in = x.dims()[1];
        let expected = self.patch_embed.proj.weight.dims()[0];
        if c_in * pt * ph * pw != expected {
            return Err(Error::Input(format!(
                "{c_in} input channels (latents, condition mask, padding mask) for a patch embedding of {expected} = channels x {pt} x {ph} x {pw}"
            )));
        }
        let grid = [t / pt, h / ph, w / pw];
        let seq = grid.iter().product::<usize>();
        let (cos, sin) = cosmos_rotary(self.head_dim, grid, self.rope_scale, fps);
        let table = |v: Vec<f32>| Tensor::<B, 3>::from_data(TensorData::new(v, [1, seq, self.head_dim]), &device);
        let rotary = (table(cos), table(sin));
        let extra_pos = self.learnable_pos_embed.as_ref().map(|p| p.forward(grid)).transpose()?.map(|p| p.cast(dtype));

        // Patchify (p_t is 1; burn-ndarray has at most 6 dimensions): [B, C, T, H', ph, W', pw]
        // -> [B, T, H', W', C, ph, pw] flattened to [B, S, C*ph*pw].
        let patches = x
            .reshape([b * c_in * t, grid[1], ph, grid[2], pw])
            .permute([0, 1, 3, 2, 4])
            .reshape([b, c_in, t, grid[1] * grid[2], ph * pw])
            .permute([0, 2, 3, 1, 4])
            .reshape([b, seq, c_in * ph * pw]);
        let mut hidden = self.patch_embed.proj.forward(patches);

        // Timestep embeddings, per example or per latent frame, as [B, 1 or S, .].
        let [tb, tt] = timestep.dims();
        if tb != b || (tt != 1 && tt != grid[0]) {
            return Err(Error::Input(format!("timestep of shape [{tb}, {tt}] for a batch of {b} with {} latent frames", grid[0])));
        }
        let (temb, embedded) = self.time_embed.forward(timestep.reshape([b * tt]));
        let per_token = |e: Tensor<B, 2>| {
            let k = e.dims()[1];
            if tt == 1 { e.reshape([b, 1, k]) } else { e.reshape([b, tt, 1, k]).expand([b, tt, grid[1] * grid[2], k]).reshape([b, seq, k]) }
        };
        let (temb, embedded) = (per_token(temb), per_token(embedded));

        let mut text = text.cast(dtype);
        if let Some(proj) = self.crossattn_proj.first() {
            text = gelu(proj.forward(text));
        }
        let text_mask = AttentionMask::new(text_mask.cloned(), false);
        let inputs = BlockInputs { text: &text, text_mask: &text_mask, embedded: &embedded, temb: &temb, rotary: &rotary, extra_pos: extra_pos.as_ref() };
        let mut block_outputs = Vec::with_capacity(self.transformer_blocks.len());
        for block in &self.transformer_blocks {
            hidden = block.forward(hidden, &inputs);
            block_outputs.push(hidden.clone());
        }
        let out = self.proj_out.forward(self.norm_out.forward(hidden, &embedded, &temb));
        // Unpatchify as diffusers does (its channels last: `(ph, pw, pt, C)`, p_t 1):
        // [B*T, H', W', ph, pw, C] -> [B*T, C, H', ph, W', pw] -> [B, C, T, H, W].
        let c_out = out.dims()[2] / (pt * ph * pw);
        let sample = out.reshape([b * t, grid[1], grid[2], ph, pw, c_out]).permute([0, 5, 1, 3, 2, 4]).reshape([b, t, c_out, h, w]).swap_dims(1, 2);
        Ok(CosmosOutput { sample, block_outputs })
    }
}

/// torchvision's `resize(..., NEAREST)` of `[N, C, h, w]` to `[N, C, H, W]`: source index
/// `floor(i * h / H)`.
fn nearest_resize<B: Backend>(m: Tensor<B, 4>, height: usize, width: usize) -> Result<Tensor<B, 4>> {
    let [n, c, h, w] = m.dims();
    if n != 1 || c != 1 {
        return Err(Error::Input(format!("the padding mask must be [1, 1, h, w], got [{n}, {c}, {h}, {w}]")));
    }
    let device = m.device();
    let index = |out: usize, inp: usize| -> Tensor<B, 1, burn::tensor::Int> {
        let scale = inp as f32 / out as f32;
        let ids: Vec<i64> = (0..out).map(|i| ((i as f32 * scale).floor() as usize).min(inp - 1) as i64).collect();
        Tensor::from_data(TensorData::new(ids, [out]), &device)
    };
    Ok(m.select(2, index(height, h)).select(3, index(width, w)))
}
