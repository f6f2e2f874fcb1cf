//! The softmax of attention (`nn::attention_grad`) in one kernel each way. Forward: scores (the
//! `q k^T` product in its dtype) scaled, plus the f32 mask bias, softmax over the keys in f32,
//! rounded to the scores' dtype; as burn tensor ops that is a cast, a scale, a broadcast add, a
//! max, a subtraction, an exponential, a sum, two clamps, a division and a cast, each a pass.
//! Backward: `ds = s p (dp - rowsum(dp p))`.
//!
//! A row that sees no key (every bias -inf) gives zeros, as the tensor-op version does.

use burn::tensor::DType;
use burn_cubecl::CubeRuntime;
use burn_cubecl::cubecl;
use burn_cubecl::cubecl::prelude::*;
use burn_cubecl::tensor::CubeTensor;

use super::launch::{arr, by_dtype, empty, rows_width};
use super::rows::{row_index, row_layout, row_max, row_sum};

/// Below every finite score and bias sum: the running maximum starts here, as the tensor-op
/// version clamps its maximum to `f32::MIN` (a literal infinity does not compile under NVRTC).
const LOWEST: f32 = -3.0e38;

#[cube(launch_unchecked)]
#[allow(clippy::too_many_arguments)]
fn attention_softmax_kernel<G: Float>(
    scores: &Array<G>,
    bias: &Array<f32>,
    probs: &mut Array<G>,
    rows: usize,
    width: usize,
    rows_per_batch: usize,
    queries: usize,
    scale: f32,
    #[comptime] units: u32,
    #[comptime] rows_per_cube: u32,
    #[comptime] has_bias: bool,
) {
    let mut shared = SharedMemory::<f32>::new(256usize);
    let row = row_index(rows_per_cube);
    // Units past the last row read nothing but still take part in the reductions.
    let n = select(row < rows, width, 0usize);
    let base = row * width;
    let bias_base = ((row / rows_per_batch) * queries + row % queries) * width;
    let mut m = LOWEST.runtime();
    let mut j = UNIT_POS_X as usize;
    while j < n {
        let mut v = f32::cast_from(scores[base + j]) * scale;
        if has_bias {
            v += bias[bias_base + j];
        }
        m = f32::max(m, v);
        j += units as usize;
    }
    let m = row_max(&mut shared, m, units);
    let mut acc = 0.0f32.runtime();
    let mut j = UNIT_POS_X as usize;
    while j < n {
        let mut v = f32::cast_from(scores[base + j]) * scale;
        if has_bias {
            v += bias[bias_base + j];
        }
        acc += f32::exp(v - m);
        j += units as usize;
    }
    let z = row_sum(&mut shared, acc, units);
    // z >= 1 once any key is visible (the maximum contributes exp(0)); 0 when none is.
    let inv_z = select(z > 0.0, 1.0 / z, 0.0);
    let mut j = UNIT_POS_X as usize;
    while j < n {
        let mut v = f32::cast_from(scores[base + j]) * scale;
        if has_bias {
            v += bias[bias_base + j];
        }
        probs[base + j] = G::cast_from(f32::exp(v - m) * inv_z);
        j += units as usize;
    }
}

#[cube(launch_unchecked)]
#[allow(clippy::too_many_arguments)]
fn softmax_backward_kernel<G: Float>(
    probs: &Array<G>,
    grad_probs: &Array<G>,
    grad_scores: &mut Array<G>,
    rows: usize,
    width: usize,
    scale: f32,
    #[comptime] units: u32,
    #[comptime] rows_per_cube: u32,
) {
    let mut shared = SharedMemory::<f32>::new(256usize);
    let row = row_index(rows_per_cube);
    let n = select(row < rows, width, 0usize);
    let base = row * width;
    let mut acc = 0.0f32.runtime();
    let mut j = UNIT_POS_X as usize;
    while j < n {
        acc += f32::cast_from(grad_probs[base + j]) * f32::cast_from(probs[base + j]);
        j += units as usize;
    }
    let dot = row_sum(&mut shared, acc, units);
    let mut j = UNIT_POS_X as usize;
    while j < n {
        let p = f32::cast_from(probs[base + j]);
        grad_scores[base + j] = G::cast_from(scale * p * (f32::cast_from(grad_probs[base + j]) - dot));
        j += units as usize;
    }
}

/// `softmax(scale * scores + bias)` over the last axis, rounded to the scores' dtype.
/// `scores`: `[B, G, Lq, Lk]` (any `G` rows of queries per batch, `Lq` dividing them: the query
/// index of a row is its index modulo `Lq`), `bias`: f32 `[B, 1, Lq, Lk]`. `None`: a layout or
/// dtype it does not take.
pub fn attention_softmax<R: CubeRuntime>(scores: &CubeTensor<R>, bias: Option<&CubeTensor<R>>, queries: usize, scale: f32) -> Option<CubeTensor<R>> {
    let (rows, width) = rows_width(scores)?;
    let dims = scores.meta.shape().to_vec();
    if dims.len() != 4 || queries == 0 || !dims[2].is_multiple_of(queries) {
        return None;
    }
    let rows_per_batch = dims[1] * dims[2];
    if let Some(b) = bias {
        let bd = b.meta.shape().to_vec();
        if !(b.is_contiguous() && b.dtype == DType::F32 && bd == [dims[0], 1, queries, width]) {
            return None;
        }
    }
    let out = empty(scores, &dims, scores.dtype);
    let layout = row_layout(width);
    // Without a bias the kernel's f32 bias parameter gets a buffer it never reads.
    let dummy;
    let b = match bias {
        Some(b) => b,
        None => {
            dummy = empty(scores, &[1], DType::F32);
            &dummy
        }
    };
    macro_rules! go {
        ($g:ty) => {
            unsafe {
                attention_softmax_kernel::launch_unchecked::<$g, R>(
                    &scores.client,
                    layout.count(rows),
                    layout.dim(),
                    arr(scores),
                    arr(b),
                    arr(&out),
                    rows,
                    width,
                    rows_per_batch,
                    queries,
                    scale,
                    layout.units,
                    layout.rows_per_cube,
                    bias.is_some(),
                )
            }
        };
    }
    by_dtype!(scores.dtype, go);
    Some(out)
}

/// The gradient of the scaled scores from the probabilities `p` and their gradient `dp` (same
/// shape and dtype, contiguous): `scale * p * (dp - rowsum(dp * p))`, in `p`'s dtype.
pub fn softmax_backward<R: CubeRuntime>(p: &CubeTensor<R>, dp: &CubeTensor<R>, scale: f32) -> Option<CubeTensor<R>> {
    let (rows, width) = rows_width(p)?;
    if rows_width(dp) != Some((rows, width)) || dp.dtype != p.dtype {
        return None;
    }
    let out = empty(p, &p.meta.shape().to_vec(), p.dtype);
    let layout = row_layout(width);
    macro_rules! go {
        ($g:ty) => {
            unsafe {
                softmax_backward_kernel::launch_unchecked::<$g, R>(
                    &p.client,
                    layout.count(rows),
                    layout.dim(),
                    arr(p),
                    arr(dp),
                    arr(&out),
                    rows,
                    width,
                    scale,
                    layout.units,
                    layout.rows_per_cube,
                )
            }
        };
    }
    by_dtype!(p.dtype, go);
    Some(out)
}
