//! Rotary position embeddings in HF's rotate-half convention (channel `i` pairs with
//! `i + head_dim/2`; burn's `RotaryEncoding` pairs adjacent channels instead, which HF weights do
//! not expect), including the multimodal sections of Qwen2.5-VL and Qwen3-VL.

use burn::config::Config;
use burn::module::Module;
use burn::tensor::{DType, Int, Tensor, TensorData, backend::Backend};

/// How multimodal RoPE assigns the `head_dim / 2` frequency channels to the (t, h, w) axes.
#[derive(Config, Debug, Copy, PartialEq, Eq)]
pub enum MropeLayout {
    /// Qwen2.5-VL: contiguous sections, `[t x s0 | h x s1 | w x s2]`.
    Chunked,
    /// Qwen3-VL (`mrope_interleaved`): channel `j` is h when `j % 3 == 1 && j < 3 s1`, w when
    /// `j % 3 == 2 && j < 3 s2`, t otherwise.
    Interleaved,
}

/// Config of [`RotaryEmbedding`].
#[derive(Config, Debug)]
pub struct RotaryEmbeddingConfig {
    /// Channels per head that rotate (the whole head in Qwen/Llama).
    pub head_dim: usize,
    /// `rope_theta`.
    #[config(default = 10000.0)]
    pub theta: f64,
    /// `mrope_section` (three sizes summing to `head_dim / 2`), for multimodal positions.
    pub mrope_section: Option<[usize; 3]>,
    #[config(default = "MropeLayout::Interleaved")]
    pub mrope_layout: MropeLayout,
}

impl RotaryEmbeddingConfig {
    /// The channel -> axis table for multimodal RoPE (`None` for one axis).
    pub fn channel_axes(&self) -> Option<Vec<usize>> {
        let half = self.head_dim / 2;
        let s = self.mrope_section?;
        Some(
            (0..half)
                .map(|j| match self.mrope_layout {
                    MropeLayout::Interleaved => {
                        if j % 3 == 1 && j < 3 * s[1] {
                            1
                        } else if j % 3 == 2 && j < 3 * s[2] {
                            2
                        } else {
                            0
                        }
                    }
                    MropeLayout::Chunked => {
                        if j < s[0] {
                            0
                        } else if j < s[0] + s[1] {
                            1
                        } else {
                            2
                        }
                    }
                })
                .collect(),
        )
    }

    pub fn init<B: Backend>(&self, device: &B::Device) -> RotaryEmbedding<B> {
        assert!(self.head_dim.is_multiple_of(2), "rotary head_dim must be even");
        let half = self.head_dim / 2;
        if let Some(s) = self.mrope_section {
            assert!(s.iter().sum::<usize>() == half || self.mrope_layout == MropeLayout::Interleaved, "mrope_section {s:?} must sum to head_dim/2 = {half}");
        }
        // f32 arithmetic in HF's order, so frequencies agree to the last bit where possible.
        let inv_freq: Vec<f32> = (0..half).map(|i| 1.0f32 / (self.theta as f32).powf((2 * i) as f32 / self.head_dim as f32)).collect();
        let axis_select = self.channel_axes().map(|axes| {
            let mut onehot = vec![0.0f32; 3 * half];
            for (j, &a) in axes.iter().enumerate() {
                onehot[a * half + j] = 1.0;
            }
            Tensor::from_data(TensorData::new(onehot, [3, 1, 1, half]), device)
        });
        RotaryEmbedding { inv_freq: Tensor::from_data(TensorData::new(inv_freq, [half]), device), axis_select, head_dim: self.head_dim }
    }
}

/// Produces `cos`/`sin` tables for positions; see [`apply_rotary`].
#[derive(Module, Debug)]
pub struct RotaryEmbedding<B: Backend> {
    /// `[head_dim / 2]`, a buffer (not trained, not saved).
    pub inv_freq: Tensor<B, 1>,
    /// `[3, 1, 1, head_dim / 2]` one-hot channel -> axis table (multimodal only).
    pub axis_select: Option<Tensor<B, 4>>,
    pub head_dim: usize,
}

impl<B: Backend> RotaryEmbedding<B> {
    /// `positions`: `[A, B, L]` with `A = 3` (t, h, w) for multimodal RoPE or `A = 1`.
    /// Returns `(cos, sin)`, each `[B, L, head_dim]` in f32.
    pub fn cos_sin(&self, positions: Tensor<B, 3, Int>) -> (Tensor<B, 3>, Tensor<B, 3>) {
        let [axes, b, l] = positions.dims();
        let half = self.head_dim / 2;
        let pos = positions.float().cast(DType::F32).reshape([axes, b, l, 1]);
        let freqs = pos * self.inv_freq.clone().cast(DType::F32).reshape([1, 1, 1, half]);
        let freqs: Tensor<B, 3> = match (&self.axis_select, axes) {
            (Some(sel), 3) => (freqs * sel.clone().cast(DType::F32)).sum_dim(0).reshape([b, l, half]),
            // Text-only positions: every axis carries the same index.
            (Some(_), 1) | (None, 1) => freqs.reshape([b, l, half]),
            _ => panic!("rotary positions must have 1 or 3 axes (3 only with mrope_section), got {axes}"),
        };
        let emb = Tensor::cat(vec![freqs.clone(), freqs], 2);
        (emb.clone().cos(), emb.sin())
    }

    /// Same as [`cos_sin`](Self::cos_sin) for `[B, L]` positions on one axis.
    pub fn cos_sin_1d(&self, positions: Tensor<B, 2, Int>) -> (Tensor<B, 3>, Tensor<B, 3>) {
        let [b, l] = positions.dims();
        self.cos_sin(positions.reshape([1, b, l]))
    }
}

/// `[-x2, x1]` where `x = [x1, x2]` split in halves along the last dimension.
pub fn rotate_half<B: Backend, const D: usize>(x: Tensor<B, D>) -> Tensor<B, D> {
    let d = x.dims()[D - 1];
    let x1 = x.clone().narrow(D - 1, 0, d / 2);
    let x2 = x.narrow(D - 1, d / 2, d - d / 2);
    Tensor::cat(vec![x2.neg(), x1], D - 1)
}

/// Rotates `x`: `[B, heads, L, head_dim]` by `cos`/`sin`: `[B, L, head_dim]` (HF's
/// `apply_rotary_pos_emb` for one of q or k). As tensor ops the tables are cast to `x`'s dtype
/// first and every step rounds to it, as HF does; the GPU backends' one kernel (`fused`) computes
/// in f32 and rounds once (the same values in f32).
pub fn apply_rotary<B: Backend>(x: Tensor<B, 4>, cos: &Tensor<B, 3>, sin: &Tensor<B, 3>) -> Tensor<B, 4> {
    // One kernel on the GPU backends (`fused`: f32 arithmetic, one rounding).
    let x = match super::fused::rotary(x, cos, sin) {
        Ok(y) => return y,
        Err(x) => x,
    };
    let dtype = x.dtype();
    let cos = cos.clone().cast(dtype).unsqueeze_dim::<4>(1);
    let sin = sin.clone().cast(dtype).unsqueeze_dim::<4>(1);
    x.clone() * cos + rotate_half(x) * sin
}

/// [`apply_rotary`] computed in f32 whatever `x`'s dtype, the result in `x`'s dtype (HF's vision
/// towers rotate their q/k this way): one kernel on the GPU backends, casts around
/// [`apply_rotary`] elsewhere.
pub fn apply_rotary_f32<B: Backend>(x: Tensor<B, 4>, cos: &Tensor<B, 3>, sin: &Tensor<B, 3>) -> Tensor<B, 4> {
    let x = match super::fused::rotary(x, cos, sin) {
        Ok(y) => return y,
        Err(x) => x,
    };
    let dtype = x.dtype();
    if dtype == DType::F32 { apply_rotary(x, cos, sin) } else { apply_rotary(x.cast(DType::F32), cos, sin).cast(dtype) }
}

/// [`apply_rotary`] on the first `rotary_dim` channels of each head, the rest passed through
/// (HF's partial rotary, `partial_rotary_factor < 1`: Qwen3.5, Qwen3-Next); `rotary_dim` is the
/// tables' width. The whole head when the tables are as wide as it.
pub fn apply_partial_rotary<B: Backend>(x: Tensor<B, 4>, cos: &Tensor<B, 3>, sin: &Tensor<B, 3>) -> Tensor<B, 4> {
    let head_dim = x.dims()[3];
    let rotary_dim = cos.dims()[2];
    if rotary_dim == head_dim {
        return apply_rotary(x, cos, sin);
    }
    let rot = x.clone().narrow(3, 0, rotary_dim);
    let pass = x.narrow(3, rotary_dim, head_dim - rotary_dim);
    Tensor::cat(vec![apply_rotary(rot, cos, sin), pass], 3)
}
