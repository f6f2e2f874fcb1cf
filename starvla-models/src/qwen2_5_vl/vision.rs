//! The Qwen2.5-VL vision tower (HF `Qwen2_5_VisionTransformerPretrainedModel`, parameters under
//! `model.visual`).
//!
//! Patches (in spatial-merge order, from the shared processor) -> patch embedding (a Conv3d
//! without bias, one matmul per patch) -> rows reordered into attention windows -> blocks
//! (RMSNorm, attention with the shared 2D rotary tables, SwiGLU MLP with biases), each attending
//! within its window of `window_size` pixels, or within the whole image for the blocks in
//! `fullatt_block_indexes` -> patch merger (RMSNorm, 2x2 patches -> one LLM token through a
//! GELU MLP) -> rows back in image order. Unlike Qwen3-VL: no learned position table, no
//! deepstack.

use burn::config::Config;
use burn::module::Module;
use burn::nn::conv::Conv3dConfig;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Int, Tensor, TensorData, activation, backend::Backend};
use starvla_core::nn::{RmsNorm, RmsNormConfig, SwiGluMlp, SwiGluMlpConfig};

use crate::qwen3_vl::config::VisionConfig;
use crate::qwen3_vl::vision::{PatchEmbed, VisionAttention, VisionAttentionConfig, rotary_tables};

/// HF hard-codes this epsilon for the tower's RMSNorms.
pub const RMS_EPS: f64 = 1e-6;

/// Config of [`Qwen2_5VisionBlock`].
#[derive(Config, Debug)]
pub struct Qwen2_5VisionBlockConfig {
    pub hidden_size: usize,
    pub intermediate_size: usize,
    pub num_heads: usize,
}

impl Qwen2_5VisionBlockConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> Qwen2_5VisionBlock<B> {
        let norm = || RmsNormConfig::new(self.hidden_size).with_eps(RMS_EPS).init(device);
        Qwen2_5VisionBlock {
            norm1: norm(),
            norm2: norm(),
            attn: VisionAttentionConfig::new(self.hidden_size, self.num_heads).init(device),
            mlp: SwiGluMlpConfig::new(self.hidden_size, self.intermediate_size).with_bias(true).init(device),
        }
    }
}

/// HF `Qwen2_5_VLVisionBlock`: pre-norm attention and SwiGLU MLP.
#[derive(Module, Debug)]
pub struct Qwen2_5VisionBlock<B: Backend> {
    pub norm1: RmsNorm<B>,
    pub norm2: RmsNorm<B>,
    pub attn: VisionAttention<B>,
    pub mlp: SwiGluMlp<B>,
}

impl<B: Backend> Qwen2_5VisionBlock<B> {
    /// `[N, E]` -> `[N, E]`; attention runs within consecutive runs of `lengths` rows.
    pub fn forward(&self, x: Tensor<B, 2>, cos: &Tensor<B, 2>, sin: &Tensor<B, 2>, lengths: &[usize]) -> Tensor<B, 2> {
        let x = x.clone() + self.attn.forward(self.norm1.forward(x), cos, sin, lengths);
        x.clone() + self.mlp.forward(self.norm2.forward(x))
    }
}

/// HF `Qwen2_5_VLPatchMerger`: `mlp.2(gelu(mlp.0(ln_q(x) viewed as [N/4, 4E])))`.
#[derive(Module, Debug)]
pub struct Qwen2_5PatchMerger<B: Backend> {
    pub ln_q: RmsNorm<B>,
    /// HF's `nn.Sequential(Linear, GELU, Linear)`: entries 0 and 2 hold the linears (entry 1,
    /// the activation, has no parameters), so the paths are HF's `mlp.0.*` and `mlp.2.*`.
    pub mlp: Vec<Option<Linear<B>>>,
    pub merged: usize,
}

impl<B: Backend> Qwen2_5PatchMerger<B> {
    pub fn new(hidden_size: usize, out_hidden_size: usize, merge: usize, device: &B::Device) -> Self {
        let merged = hidden_size * merge * merge;
        Self {
            ln_q: RmsNormConfig::new(hidden_size).with_eps(RMS_EPS).init(device),
            mlp: vec![Some(LinearConfig::new(merged, merged).init(device)), None, Some(LinearConfig::new(merged, out_hidden_size).init(device))],
            merged,
        }
    }

    /// `[N, E]` -> `[N / merge^2, out_hidden_size]`.
    pub fn forward(&self, x: Tensor<B, 2>) -> Tensor<B, 2> {
        let [n, e] = x.dims();
        let x = self.ln_q.forward(x).reshape([n * e / self.merged, self.merged]);
        let (fc1, fc2) = match (&self.mlp[0], &self.mlp[2]) {
            (Some(a), Some(b)) => (a, b),
            _ => unreachable!("the merger is built with linears at mlp.0 and mlp.2"),
        };
        fc2.forward(activation::gelu(fc1.forward(x)))
    }
}

/// How a batch of images is cut into attention windows (HF's `get_window_index`).
#[derive(Debug, Clone, PartialEq)]
pub struct WindowPlan {
    /// For each merged token in window order, its index in image order (over the whole batch).
    pub order: Vec<usize>,
    /// Patches per window, in window order (windows that hold no patch are left out, as HF's
    /// `unique_consecutive` drops them).
    pub window_lengths: Vec<usize>,
    /// Patches per frame of each image (the full-attention blocks' runs).
    pub frame_lengths: Vec<usize>,
}

/// `window` merged tokens a side; `merge` patches a side per merged token.
pub fn window_plan(grids: &[[usize; 3]], merge: usize, window: usize) -> WindowPlan {
    let unit = merge * merge;
    let mut plan = WindowPlan { order: Vec::new(), window_lengths: Vec::new(), frame_lengths: Vec::new() };
    let mut base = 0;
    for &[t, h, w] in grids {
        let (gh, gw) = (h / merge, w / merge);
        // HF pads by `window - g % window`, a whole empty window when `g` divides evenly.
        let (nh, nw) = ((gh + window - gh % window) / window, (gw + window - gw % window) / window);
        for ti in 0..t {
            for wh in 0..nh {
                for ww in 0..nw {
                    let mut count = 0;
                    for r in wh * window..(wh + 1) * window {
                        for c in ww * window..(ww + 1) * window {
                            if r < gh && c < gw {
                                plan.order.push(base + ti * gh * gw + r * gw + c);
                                count += 1;
                            }
                        }
                    }
                    if count > 0 {
                        plan.window_lengths.push(count * unit);
                    }
                }
            }
            plan.frame_lengths.push(h * w);
        }
        base += t * gh * gw;
    }
    plan
}

/// `order` at merged-token granularity as patch rows: new row `j * unit + u` is old row
/// `order[j] * unit + u`.
fn patch_rows(order: &[usize], unit: usize) -> Vec<i64> {
    order.iter().flat_map(|&o| (0..unit).map(move |u| (o * unit + u) as i64)).collect()
}

/// The inverse permutation of `order`.
fn inverse(order: &[usize]) -> Vec<i64> {
    let mut inv = vec![0i64; order.len()];
    for (j, &o) in order.iter().enumerate() {
        inv[o] = j as i64;
    }
    inv
}

/// Config of [`Qwen2_5VisionModel`].
#[derive(Config, Debug)]
pub struct Qwen2_5VisionModelConfig {
    pub depth: usize,
    pub hidden_size: usize,
    pub intermediate_size: usize,
    pub num_heads: usize,
    pub in_channels: usize,
    pub patch_size: usize,
    pub temporal_patch_size: usize,
    pub spatial_merge_size: usize,
    pub out_hidden_size: usize,
    /// Pixels a side of an attention window.
    pub window_size: usize,
    pub fullatt_block_indexes: Vec<usize>,
}

impl Qwen2_5VisionModelConfig {
    /// From a validated Qwen2.5-VL `vision_config`.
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
            c.window_size.unwrap_or(112),
            c.fullatt_block_indexes.clone(),
        )
    }

    pub fn init<B: Backend>(&self, device: &B::Device) -> Qwen2_5VisionModel<B> {
        let k = [self.temporal_patch_size, self.patch_size, self.patch_size];
        Qwen2_5VisionModel {
            patch_embed: PatchEmbed { proj: Conv3dConfig::new([self.in_channels, self.hidden_size], k).with_stride(k).with_bias(false).init(device) },
            blocks: (0..self.depth).map(|_| Qwen2_5VisionBlockConfig::new(self.hidden_size, self.intermediate_size, self.num_heads).init(device)).collect(),
            merger: Qwen2_5PatchMerger::new(self.hidden_size, self.out_hidden_size, self.spatial_merge_size, device),
            fullatt_block_indexes: self.fullatt_block_indexes.clone(),
            num_heads: self.num_heads,
            spatial_merge_size: self.spatial_merge_size,
            window: self.window_size / self.spatial_merge_size / self.patch_size,
        }
    }
}

/// HF `Qwen2_5_VisionTransformerPretrainedModel`.
#[derive(Module, Debug)]
pub struct Qwen2_5VisionModel<B: Backend> {
    pub patch_embed: PatchEmbed<B>,
    pub blocks: Vec<Qwen2_5VisionBlock<B>>,
    pub merger: Qwen2_5PatchMerger<B>,
    pub fullatt_block_indexes: Vec<usize>,
    pub num_heads: usize,
    pub spatial_merge_size: usize,
    /// Merged tokens a side of an attention window.
    pub window: usize,
}

/// What every block of one forward pass shares: the window layout and the rotary tables in
/// window order.
#[derive(Debug, Clone)]
pub struct WindowedInputs<B: Backend> {
    pub plan: WindowPlan,
    /// `[N, head_dim]` each, rows in window order.
    pub cos: Tensor<B, 2>,
    pub sin: Tensor<B, 2>,
    /// Patch rows in window order (a gather of the image-order rows).
    pub to_windows: Tensor<B, 1, Int>,
    /// Merged rows back in image order.
    pub to_images: Tensor<B, 1, Int>,
}

impl<B: Backend> Qwen2_5VisionModel<B> {
    pub fn head_dim(&self) -> usize {
        self.merger.ln_q.weight.dims()[0] / self.num_heads
    }

    /// The window layout and rotary tables of `grids`.
    pub fn windowed_inputs(&self, grids: &[[usize; 3]], device: &B::Device) -> WindowedInputs<B> {
        let unit = self.spatial_merge_size * self.spatial_merge_size;
        let plan = window_plan(grids, self.spatial_merge_size, self.window);
        let rows = patch_rows(&plan.order, unit);
        let n = rows.len();
        let to_windows = Tensor::<B, 1, Int>::from_data(TensorData::new(rows, [n]), device);
        let to_images = Tensor::<B, 1, Int>::from_data(TensorData::new(inverse(&plan.order), [plan.order.len()]), device);
        let (cos, sin) = rotary_tables::<B>(grids, self.spatial_merge_size, self.head_dim(), device);
        WindowedInputs { cos: cos.select(0, to_windows.clone()), sin: sin.select(0, to_windows.clone()), to_windows, to_images, plan }
    }

    /// The patch embedding, rows in window order: `[N, E]`.
    pub fn stem(&self, patches: Tensor<B, 2>, w: &WindowedInputs<B>) -> Tensor<B, 2> {
        assert_eq!(patches.dims()[0], w.to_windows.dims()[0], "pixel rows do not match image_grid_thw");
        self.patch_embed.forward(patches).select(0, w.to_windows.clone())
    }

    /// Block `i` on rows in window order.
    pub fn block(&self, i: usize, x: Tensor<B, 2>, w: &WindowedInputs<B>) -> Tensor<B, 2> {
        let lengths = if self.fullatt_block_indexes.contains(&i) { &w.plan.frame_lengths } else { &w.plan.window_lengths };
        self.blocks[i].forward(x, &w.cos, &w.sin, lengths)
    }

    /// The merger on the last block's output, rows back in image order: `[tokens, out]`.
    pub fn merge(&self, x: Tensor<B, 2>, w: &WindowedInputs<B>) -> Tensor<B, 2> {
        self.merger.forward(x).select(0, w.to_images.clone())
    }

    /// `patches`: `[N, C*T*P*P]` from the processor; `grids`: `(t, h, w)` per image in patches.
    /// Returns one row per LLM image token, images in order.
    pub fn forward(&self, patches: Tensor<B, 2>, grids: &[[usize; 3]]) -> Tensor<B, 2> {
        let w = self.windowed_inputs(grids, &patches.device());
        let mut x = self.stem(patches, &w);
        for i in 0..self.blocks.len() {
            x = self.block(i, x, &w);
        }
        self.merge(x, &w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// HF's `get_window_index` by hand: a 3x5 merged grid with 2x2 windows, then a 4x4 one
    /// whose padding adds a row and a column of empty windows (dropped).
    #[test]
    fn windows_as_hf_cuts_them() {
        let p = window_plan(&[[1, 6, 10], [1, 8, 8]], 2, 2);
        let first: Vec<usize> = vec![0, 1, 5, 6, 2, 3, 7, 8, 4, 9, 10, 11, 12, 13, 14];
        assert_eq!(&p.order[..15], &first[..]);
        assert_eq!(&p.window_lengths[..6], &[16, 16, 8, 8, 8, 4]);
        let second: Vec<usize> = [0, 1, 4, 5, 2, 3, 6, 7, 8, 9, 12, 13, 10, 11, 14, 15].iter().map(|i| i + 15).collect();
        assert_eq!(&p.order[15..], &second[..]);
        assert_eq!(&p.window_lengths[6..], &[16, 16, 16, 16]);
        assert_eq!(p.frame_lengths, vec![60, 64]);
        let inv = inverse(&p.order);
        for (j, &o) in p.order.iter().enumerate() {
            assert_eq!(inv[o] as usize, j);
        }
    }
}
