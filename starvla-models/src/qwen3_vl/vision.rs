//! The Qwen3-VL vision tower (HF `Qwen3VLVisionModel`, parameters under `model.visual`).
//!
//! Patches (already in spatial-merge order, see [`super::processor`]) -> patch embedding
//! (HF's Conv3d with stride = kernel, i.e. one matmul per patch) + learned position embeddings
//! interpolated bilinearly to each image's grid -> blocks (LayerNorm, attention with 2D rotary
//! embeddings inside each image, GELU-tanh MLP) -> patch merger (2x2 patches -> one LLM token).
//! The outputs of the blocks listed in `deepstack_visual_indexes` go through their own mergers
//! and are added to the LLM's hidden states at the image tokens after its first layers.

use burn::config::Config;
use burn::module::Module;
use burn::nn::conv::{Conv3d, Conv3dConfig};
use burn::nn::{Embedding, EmbeddingConfig, Linear, LinearConfig};
use burn::tensor::{DType, Int, Tensor, TensorData, activation, backend::Backend};
use starvla_core::nn::{LayerNorm, LayerNormConfig, LoraLinear, apply_rotary_f32, attention, gelu_tanh};

use super::config::VisionConfig;

/// HF hard-codes this epsilon for every LayerNorm of the Qwen3-VL vision tower.
pub const LN_EPS: f64 = 1e-6;

/// Config of [`VisionMlp`].
#[derive(Config, Debug)]
pub struct VisionMlpConfig {
    pub hidden_size: usize,
    pub intermediate_size: usize,
}

impl VisionMlpConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> VisionMlp<B> {
        VisionMlp {
            linear_fc1: LinearConfig::new(self.hidden_size, self.intermediate_size).init(device).into(),
            linear_fc2: LinearConfig::new(self.intermediate_size, self.hidden_size).init(device).into(),
        }
    }
}

/// `linear_fc2(gelu_tanh(linear_fc1(x)))`.
#[derive(Module, Debug)]
pub struct VisionMlp<B: Backend> {
    pub linear_fc1: LoraLinear<B>,
    pub linear_fc2: LoraLinear<B>,
}

impl<B: Backend> VisionMlp<B> {
    /// `[N, E]` -> `[N, E]`.
    pub fn forward(&self, x: Tensor<B, 2>) -> Tensor<B, 2> {
        self.linear_fc2.forward(gelu_tanh(self.linear_fc1.forward(x)))
    }
}

/// Config of [`VisionAttention`].
#[derive(Config, Debug)]
pub struct VisionAttentionConfig {
    pub hidden_size: usize,
    pub num_heads: usize,
}

impl VisionAttentionConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> VisionAttention<B> {
        VisionAttention {
            qkv: LinearConfig::new(self.hidden_size, 3 * self.hidden_size).init(device).into(),
            proj: LinearConfig::new(self.hidden_size, self.hidden_size).init(device).into(),
            num_heads: self.num_heads,
        }
    }
}

/// Bidirectional attention within each image (HF's `cu_seqlens` blocks).
#[derive(Module, Debug)]
pub struct VisionAttention<B: Backend> {
    pub qkv: LoraLinear<B>,
    pub proj: LoraLinear<B>,
    pub num_heads: usize,
}

impl<B: Backend> VisionAttention<B> {
    /// `x`: `[N, E]` (all images' patches, concatenated); `cos`/`sin`: `[N, head_dim]`;
    /// `lengths`: patches per image, summing to `N`.
    pub fn forward(&self, x: Tensor<B, 2>, cos: &Tensor<B, 2>, sin: &Tensor<B, 2>, lengths: &[usize]) -> Tensor<B, 2> {
        let [n, e] = x.dims();
        let hd = e / self.num_heads;
        // [N, 3, heads, hd] -> [3, heads, N, hd]
        let qkv = self.qkv.forward(x).reshape([n, 3, self.num_heads, hd]).permute([1, 2, 0, 3]);
        if let Some(&len) = lengths.first()
            && lengths.len() > 1
            && lengths.iter().all(|&l| l == len)
        {
            // Images of one size (the usual robot batch): one batched attention call.
            let m = lengths.len();
            // [3, heads, m * len, hd] -> [3, m, heads, len, hd]
            let qkv = qkv.reshape([3, self.num_heads, m, len, hd]).swap_dims(1, 2);
            let pick = |i: usize| qkv.clone().narrow(0, i, 1).reshape([m, self.num_heads, len, hd]);
            let c = cos.clone().reshape([m, len, hd]);
            let s = sin.clone().reshape([m, len, hd]);
            let (q, k) = (apply_rotary_f32(pick(0), &c, &s), apply_rotary_f32(pick(1), &c, &s));
            let o = attention(q, k, pick(2), None, false, None); // [m, heads, len, hd]
            return self.proj.forward(o.swap_dims(1, 2).reshape([n, e]));
        }
        let mut outs = Vec::with_capacity(lengths.len());
        let mut start = 0;
        for &len in lengths {
            let part = qkv.clone().narrow(2, start, len); // [3, heads, len, hd]
            let pick = |i: usize| part.clone().narrow(0, i, 1); // [1, heads, len, hd]
            let c = cos.clone().narrow(0, start, len).unsqueeze_dim::<3>(0);
            let s = sin.clone().narrow(0, start, len).unsqueeze_dim::<3>(0);
            let (q, k) = (apply_rotary_f32(pick(0), &c, &s), apply_rotary_f32(pick(1), &c, &s));
            let o = attention(q, k, pick(2), None, false, None); // [1, heads, len, hd]
            outs.push(o.squeeze_dim::<3>(0).swap_dims(0, 1).reshape([len, e]));
            start += len;
        }
        self.proj.forward(Tensor::cat(outs, 0))
    }
}

/// Config of [`VisionBlock`].
#[derive(Config, Debug)]
pub struct VisionBlockConfig {
    pub hidden_size: usize,
    pub intermediate_size: usize,
    pub num_heads: usize,
}

impl VisionBlockConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> VisionBlock<B> {
        let ln = || LayerNormConfig::new(self.hidden_size).with_eps(LN_EPS).init(device);
        VisionBlock {
            norm1: ln(),
            norm2: ln(),
            attn: VisionAttentionConfig::new(self.hidden_size, self.num_heads).init(device),
            mlp: VisionMlpConfig::new(self.hidden_size, self.intermediate_size).init(device),
        }
    }
}

/// Pre-norm transformer block.
#[derive(Module, Debug)]
pub struct VisionBlock<B: Backend> {
    pub norm1: LayerNorm<B>,
    pub norm2: LayerNorm<B>,
    pub attn: VisionAttention<B>,
    pub mlp: VisionMlp<B>,
}

impl<B: Backend> VisionBlock<B> {
    /// `[N, E]` -> `[N, E]`.
    pub fn forward(&self, x: Tensor<B, 2>, cos: &Tensor<B, 2>, sin: &Tensor<B, 2>, lengths: &[usize]) -> Tensor<B, 2> {
        let x = x.clone() + self.attn.forward(self.norm1.forward(x), cos, sin, lengths);
        x.clone() + self.mlp.forward(self.norm2.forward(x))
    }
}

/// Config of [`PatchMerger`].
#[derive(Config, Debug)]
pub struct PatchMergerConfig {
    pub hidden_size: usize,
    pub out_hidden_size: usize,
    pub spatial_merge_size: usize,
    /// Deepstack mergers normalise after concatenating the 2x2 patches, the main one before.
    pub use_postshuffle_norm: bool,
}

impl PatchMergerConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> PatchMerger<B> {
        let merged = self.hidden_size * self.spatial_merge_size * self.spatial_merge_size;
        let norm_dim = if self.use_postshuffle_norm { merged } else { self.hidden_size };
        PatchMerger {
            norm: LayerNormConfig::new(norm_dim).with_eps(LN_EPS).init(device),
            linear_fc1: LinearConfig::new(merged, merged).init(device),
            linear_fc2: LinearConfig::new(merged, self.out_hidden_size).init(device),
            merged,
            use_postshuffle_norm: self.use_postshuffle_norm,
        }
    }
}

/// `linear_fc2(gelu(linear_fc1(norm(x) viewed as [N/4, 4E])))`.
#[derive(Module, Debug)]
pub struct PatchMerger<B: Backend> {
    pub norm: LayerNorm<B>,
    pub linear_fc1: Linear<B>,
    pub linear_fc2: Linear<B>,
    pub merged: usize,
    pub use_postshuffle_norm: bool,
}

impl<B: Backend> PatchMerger<B> {
    /// `[N, E]` -> `[N / merge^2, out_hidden_size]`.
    pub fn forward(&self, x: Tensor<B, 2>) -> Tensor<B, 2> {
        let [n, e] = x.dims();
        let rows = n * e / self.merged;
        let x = if self.use_postshuffle_norm { self.norm.forward(x.reshape([rows, self.merged])) } else { self.norm.forward(x).reshape([rows, self.merged]) };
        self.linear_fc2.forward(activation::gelu(self.linear_fc1.forward(x)))
    }
}

/// The vision tower's outputs for a batch of images.
#[derive(Debug, Clone)]
pub struct VisionOutput<B: Backend> {
    /// `[tokens, out_hidden_size]`: one row per LLM image token, images in order.
    pub embeds: Tensor<B, 2>,
    /// One `[tokens, out_hidden_size]` per deepstack level.
    pub deepstack: Vec<Tensor<B, 2>>,
}

/// Config of [`VisionModel`].
#[derive(Config, Debug)]
pub struct VisionModelConfig {
    pub depth: usize,
    pub hidden_size: usize,
    pub intermediate_size: usize,
    pub num_heads: usize,
    pub in_channels: usize,
    pub patch_size: usize,
    pub temporal_patch_size: usize,
    pub spatial_merge_size: usize,
    pub out_hidden_size: usize,
    pub num_position_embeddings: usize,
    pub deepstack_visual_indexes: Vec<usize>,
}

impl VisionModelConfig {
    pub fn from_hf(c: &VisionConfig) -> Self {
        Self::new(
            c.depth,
            c.hidden_size,
            c.intermediate_size,
            c.num_heads,
            c.in_channels,
            c.patch_size,
            c.temporal_patch_size,
            c.spatial_merge_size,
            c.out_hidden_size,
            c.num_position_embeddings,
            c.deepstack_visual_indexes.clone(),
        )
    }

    pub fn init<B: Backend>(&self, device: &B::Device) -> VisionModel<B> {
        let k = [self.temporal_patch_size, self.patch_size, self.patch_size];
        let merger = |post| PatchMergerConfig::new(self.hidden_size, self.out_hidden_size, self.spatial_merge_size, post).init(device);
        VisionModel {
            patch_embed: PatchEmbed { proj: Conv3dConfig::new([self.in_channels, self.hidden_size], k).with_stride(k).init(device) },
            pos_embed: EmbeddingConfig::new(self.num_position_embeddings, self.hidden_size).init(device),
            blocks: (0..self.depth).map(|_| VisionBlockConfig::new(self.hidden_size, self.intermediate_size, self.num_heads).init(device)).collect(),
            merger: merger(false),
            deepstack_merger_list: self.deepstack_visual_indexes.iter().map(|_| merger(true)).collect(),
            deepstack_visual_indexes: self.deepstack_visual_indexes.clone(),
            num_heads: self.num_heads,
            spatial_merge_size: self.spatial_merge_size,
            num_grid_per_side: (self.num_position_embeddings as f64).sqrt() as usize,
        }
    }
}

/// HF's `Qwen3VLVisionPatchEmbed`: a Conv3d whose stride equals its kernel, applied to patches
/// flattened as `(channel, frame, row, column)`; computed as one matmul with the kernel.
#[derive(Module, Debug)]
pub struct PatchEmbed<B: Backend> {
    /// weight `[E, C, T, P, P]`, bias `[E]` (HF names `proj.weight`, `proj.bias`).
    pub proj: Conv3d<B>,
}

impl<B: Backend> PatchEmbed<B> {
    /// `[N, C*T*P*P]` -> `[N, E]`.
    pub fn forward(&self, patches: Tensor<B, 2>) -> Tensor<B, 2> {
        let w = self.proj.weight.val();
        let [e, c, t, p1, p2] = w.dims();
        let w = w.reshape([e, c * t * p1 * p2]);
        let patches = patches.cast(w.dtype());
        let mut y = patches.matmul(w.transpose());
        if let Some(b) = &self.proj.bias {
            y = y + b.val().unsqueeze_dim::<2>(0);
        }
        y
    }
}

/// HF `Qwen3VLVisionModel`.
#[derive(Module, Debug)]
pub struct VisionModel<B: Backend> {
    pub patch_embed: PatchEmbed<B>,
    pub pos_embed: Embedding<B>,
    pub blocks: Vec<VisionBlock<B>>,
    pub merger: PatchMerger<B>,
    pub deepstack_merger_list: Vec<PatchMerger<B>>,
    pub deepstack_visual_indexes: Vec<usize>,
    pub num_heads: usize,
    pub spatial_merge_size: usize,
    pub num_grid_per_side: usize,
}

/// `torch.linspace(start, end, steps)` in f32, element by element as PyTorch's CPU kernel.
fn linspace_f32(start: f32, end: f32, steps: usize) -> Vec<f32> {
    if steps == 1 {
        return vec![start];
    }
    let step = (end - start) / (steps - 1) as f32;
    let half = steps / 2;
    (0..steps).map(|i| if i < half { start + step * i as f32 } else { end - step * (steps - i - 1) as f32 }).collect()
}

/// For each patch (in merge order) its `(row, column)` in the image's patch grid.
fn merge_order_coords(grid: [usize; 3], merge: usize) -> Vec<(usize, usize)> {
    let [t, h, w] = grid;
    let mut out = Vec::with_capacity(t * h * w);
    for _ in 0..t {
        for bh in 0..h / merge {
            for bw in 0..w / merge {
                for mh in 0..merge {
                    for mw in 0..merge {
                        out.push((bh * merge + mh, bw * merge + mw));
                    }
                }
            }
        }
    }
    out
}

impl<B: Backend> VisionModel<B> {
    pub fn head_dim(&self) -> usize {
        self.pos_embed.weight.dims()[1] / self.num_heads
    }

    /// Bilinear interpolation of the learned `num_grid_per_side^2` position table to each grid
    /// (HF's `fast_pos_embed_interpolate`), rows in merge order: `[N, E]`.
    fn interpolated_pos_embed(&self, grids: &[[usize; 3]], device: &B::Device) -> Tensor<B, 2> {
        let side = self.num_grid_per_side;
        let mut idx: [Vec<i64>; 4] = Default::default();
        let mut wts: [Vec<f32>; 4] = Default::default();
        for &grid in grids {
            let [_, h, w] = grid;
            let hs = linspace_f32(0.0, (side - 1) as f32, h);
            let ws = linspace_f32(0.0, (side - 1) as f32, w);
            for (r, c) in merge_order_coords(grid, self.spatial_merge_size) {
                let (hf, wf) = (hs[r].trunc(), ws[c].trunc());
                let (h0, w0) = (hf as usize, wf as usize);
                let (h1, w1) = ((h0 + 1).min(side - 1), (w0 + 1).min(side - 1));
                let (dh, dw) = (hs[r] - hf, ws[c] - wf);
                let cells = [(h0, w0), (h0, w1), (h1, w0), (h1, w1)];
                let weights = [(1.0 - dh) * (1.0 - dw), (1.0 - dh) * dw, dh * (1.0 - dw), dh * dw];
                for k in 0..4 {
                    idx[k].push((cells[k].0 * side + cells[k].1) as i64);
                    wts[k].push(weights[k]);
                }
            }
        }
        let n = idx[0].len();
        let table = self.pos_embed.weight.val();
        let dtype = table.dtype();
        let flat_idx: Vec<i64> = idx.concat();
        let flat_w: Vec<f32> = wts.concat();
        let e = table.dims()[1];
        let gathered = table.select(0, Tensor::<B, 1, Int>::from_data(TensorData::new(flat_idx, [4 * n]), device)).reshape([4, n, e]);
        let w = Tensor::<B, 3>::from_data(TensorData::new(flat_w, [4, n, 1]), device).cast(dtype);
        let weighted = gathered * w;
        let parts: Vec<Tensor<B, 2>> = (0..4).map(|k| weighted.clone().narrow(0, k, 1).reshape([n, e])).collect();
        let mut it = parts.into_iter();
        let first = it.next().expect("four parts");
        it.fold(first, |acc, p| acc + p)
    }

    /// The 2D rotary tables (HF's `rot_pos_emb`) of [`Self::stem`]'s rows: `(cos, sin)`, each
    /// `[N, head_dim]` in f32.
    pub fn rotary_tables(&self, grids: &[[usize; 3]], device: &B::Device) -> (Tensor<B, 2>, Tensor<B, 2>) {
        rotary_tables(grids, self.spatial_merge_size, self.head_dim(), device)
    }

    /// `patches`: `[N, C*T*P*P]` from the processor; `grids`: `(t, h, w)` per image in patches.
    pub fn forward(&self, patches: Tensor<B, 2>, grids: &[[usize; 3]]) -> VisionOutput<B> {
        let device = patches.device();
        let lengths = patch_lengths(grids);
        let mut x = self.stem(patches, grids);
        let (cos, sin) = self.rotary_tables(grids, &device);
        let mut deepstack = Vec::with_capacity(self.deepstack_visual_indexes.len());
        for (i, block) in self.blocks.iter().enumerate() {
            x = block.forward(x, &cos, &sin, &lengths);
            if let Some(level) = self.deepstack_level(i) {
                deepstack.push(self.deepstack_merger_list[level].forward(x.clone()));
            }
        }
        VisionOutput { embeds: self.merger.forward(x), deepstack }
    }

    /// The patch embedding plus the interpolated position embedding: `[N, E]`.
    pub fn stem(&self, patches: Tensor<B, 2>, grids: &[[usize; 3]]) -> Tensor<B, 2> {
        let n: usize = patch_lengths(grids).iter().sum();
        assert_eq!(patches.dims()[0], n, "pixel rows do not match image_grid_thw");
        let device = patches.device();
        let x = self.patch_embed.forward(patches);
        x.clone() + self.interpolated_pos_embed(grids, &device).cast(x.dtype())
    }

    /// The deepstack level taken after block `i`, if any.
    pub fn deepstack_level(&self, i: usize) -> Option<usize> {
        self.deepstack_visual_indexes.iter().position(|&d| d == i)
    }
}

/// The 2D rotary tables of a Qwen-VL vision tower (HF's `rot_pos_emb`, the same in Qwen2.5-VL
/// and Qwen3-VL) for patches in merge order: per patch, the first `head_dim / 4` frequencies
/// times its row, the next `head_dim / 4` times its column, repeated twice (rotate-half).
/// `(cos, sin)`, each `[N, head_dim]` in f32.
pub fn rotary_tables<B: Backend>(grids: &[[usize; 3]], merge: usize, head_dim: usize, device: &B::Device) -> (Tensor<B, 2>, Tensor<B, 2>) {
    let hd = head_dim;
    let dim = hd / 2; // HF's VisionRotaryEmbedding(head_dim // 2)
    let inv_freq: Vec<f32> = (0..dim).step_by(2).map(|i| 1.0f32 / 10000f32.powf(i as f32 / dim as f32)).collect();
    let mut cos = Vec::new();
    let mut sin = Vec::new();
    let mut n = 0;
    for &grid in grids {
        for (r, c) in merge_order_coords(grid, merge) {
            let mut freqs = Vec::with_capacity(hd);
            freqs.extend(inv_freq.iter().map(|f| r as f32 * f));
            freqs.extend(inv_freq.iter().map(|f| c as f32 * f));
            let freqs2 = freqs.clone();
            freqs.extend(freqs2);
            cos.extend(freqs.iter().map(|x| x.cos()));
            sin.extend(freqs.iter().map(|x| x.sin()));
            n += 1;
        }
    }
    (Tensor::from_data(TensorData::new(cos, [n, hd]), device), Tensor::from_data(TensorData::new(sin, [n, hd]), device))
}

/// Patches per image (attention runs within each image).
pub fn patch_lengths(grids: &[[usize; 3]]) -> Vec<usize> {
    grids.iter().map(|g| g[0] * g[1] * g[2]).collect()
}

/// The float dtype of the tower's parameters.
pub fn dtype_of<B: Backend>(m: &VisionModel<B>) -> DType {
    m.pos_embed.weight.val().dtype()
}
