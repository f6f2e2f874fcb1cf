//! RMSNorm and LayerNorm over the last dimension, forward and the input's gradient, each one
//! kernel (rows spread over cubes as [`super::rows`] lays them out). As burn tensor ops RMSNorm is 9 kernels
//! (casts, square, mean, add, sqrt, reciprocal, two products, a cast back) and LayerNorm about
//! 10, each a pass over the activations; Qwen3-VL-4B runs ~190 of them per forward.
//!
//! Arithmetic as the modules' tensor ops (`nn::RmsNorm`, `nn::LayerNorm`): statistics in f32;
//! RMSNorm rounds `x / rms` to the input dtype before the scale (HF's
//! `weight * hidden_states.to(input_dtype)`), LayerNorm applies its affine map in f32 and rounds
//! once. The forward kernels also write the per-row statistics the backward reads (f32).

use burn::tensor::DType;
use burn_cubecl::CubeRuntime;
use burn_cubecl::cubecl;
use burn_cubecl::cubecl::prelude::*;
use burn_cubecl::tensor::CubeTensor;

use super::launch::{arr, by_dtype, empty, rows_width, vector_of};
use super::rows::{row_index, row_layout, row_sum};

#[cube(launch_unchecked)]
#[allow(clippy::too_many_arguments)]
fn rms_norm_kernel<G: Float>(
    input: &Array<G>,
    weight: &Array<G>,
    output: &mut Array<G>,
    rstd: &mut Array<f32>,
    rows: usize,
    width: usize,
    eps: f32,
    #[comptime] units: u32,
    #[comptime] rows_per_cube: u32,
) {
    let mut shared = SharedMemory::<f32>::new(256usize);
    let row = row_index(rows_per_cube);
    // Units past the last row read nothing but still take part in the reductions.
    let n = select(row < rows, width, 0usize);
    let base = row * width;
    let mut acc = 0.0f32.runtime();
    let mut j = UNIT_POS_X as usize;
    while j < n {
        let x = f32::cast_from(input[base + j]);
        acc += x * x;
        j += units as usize;
    }
    let total = row_sum(&mut shared, acc, units);
    let r = 1.0 / f32::sqrt(total / f32::cast_from(width) + eps);
    let mut j = UNIT_POS_X as usize;
    while j < n {
        let normed = G::cast_from(f32::cast_from(input[base + j]) * r);
        output[base + j] = G::cast_from(f32::cast_from(normed) * f32::cast_from(weight[j]));
        j += units as usize;
    }
    if UNIT_POS_X == 0 && row < rows {
        rstd[row] = r;
    }
}

/// `dx = r (g - n mean(g n))` with `n = x r`, `g = dy w` (f32 throughout, rounded once).
#[cube(launch_unchecked)]
#[allow(clippy::too_many_arguments)]
fn rms_norm_backward_kernel<G: Float>(
    input: &Array<G>,
    weight: &Array<G>,
    rstd: &Array<f32>,
    grad_out: &Array<G>,
    grad_in: &mut Array<G>,
    rows: usize,
    width: usize,
    #[comptime] units: u32,
    #[comptime] rows_per_cube: u32,
) {
    let mut shared = SharedMemory::<f32>::new(256usize);
    let row = row_index(rows_per_cube);
    let valid = row < rows;
    let n = select(valid, width, 0usize);
    let base = row * width;
    let r = select(valid, rstd[select(valid, row, 0usize)], 0.0f32);
    let mut acc = 0.0f32.runtime();
    let mut j = UNIT_POS_X as usize;
    while j < n {
        let x = f32::cast_from(input[base + j]) * r;
        let g = f32::cast_from(grad_out[base + j]) * f32::cast_from(weight[j]);
        acc += g * x;
        j += units as usize;
    }
    let mean_gn = row_sum(&mut shared, acc, units) / f32::cast_from(width);
    let mut j = UNIT_POS_X as usize;
    while j < n {
        let x = f32::cast_from(input[base + j]) * r;
        let g = f32::cast_from(grad_out[base + j]) * f32::cast_from(weight[j]);
        grad_in[base + j] = G::cast_from(r * (g - x * mean_gn));
        j += units as usize;
    }
}

/// Two passes for the statistics (mean, then the mean squared deviation), as exact as PyTorch's
/// Welford on rows of any offset; a third writes.
#[cube(launch_unchecked)]
#[allow(clippy::too_many_arguments)]
fn layer_norm_kernel<G: Float>(
    input: &Array<G>,
    weight: &Array<G>,
    bias: &Array<G>,
    output: &mut Array<G>,
    mean_out: &mut Array<f32>,
    rstd: &mut Array<f32>,
    rows: usize,
    width: usize,
    eps: f32,
    #[comptime] units: u32,
    #[comptime] rows_per_cube: u32,
    #[comptime] affine: bool,
    #[comptime] has_bias: bool,
) {
    let mut shared = SharedMemory::<f32>::new(256usize);
    let row = row_index(rows_per_cube);
    let n = select(row < rows, width, 0usize);
    let base = row * width;
    let inv_width = 1.0 / f32::cast_from(width);
    let mut acc = 0.0f32.runtime();
    let mut j = UNIT_POS_X as usize;
    while j < n {
        acc += f32::cast_from(input[base + j]);
        j += units as usize;
    }
    let mean = row_sum(&mut shared, acc, units) * inv_width;
    let mut acc = 0.0f32.runtime();
    let mut j = UNIT_POS_X as usize;
    while j < n {
        let d = f32::cast_from(input[base + j]) - mean;
        acc += d * d;
        j += units as usize;
    }
    let var = row_sum(&mut shared, acc, units) * inv_width;
    let r = 1.0 / f32::sqrt(var + eps);
    let mut j = UNIT_POS_X as usize;
    while j < n {
        let mut y = (f32::cast_from(input[base + j]) - mean) * r;
        if affine {
            y *= f32::cast_from(weight[j]);
        }
        if has_bias {
            y += f32::cast_from(bias[j]);
        }
        output[base + j] = G::cast_from(y);
        j += units as usize;
    }
    if UNIT_POS_X == 0 && row < rows {
        mean_out[row] = mean;
        rstd[row] = r;
    }
}

/// `dx = r (g - mean(g) - h mean(g h))` with `h = (x - mean) r`, `g = dy w`.
#[cube(launch_unchecked)]
#[allow(clippy::too_many_arguments)]
fn layer_norm_backward_kernel<G: Float>(
    input: &Array<G>,
    weight: &Array<G>,
    mean_in: &Array<f32>,
    rstd: &Array<f32>,
    grad_out: &Array<G>,
    grad_in: &mut Array<G>,
    rows: usize,
    width: usize,
    #[comptime] units: u32,
    #[comptime] rows_per_cube: u32,
    #[comptime] affine: bool,
) {
    let mut shared = SharedMemory::<f32>::new(256usize);
    let row = row_index(rows_per_cube);
    let valid = row < rows;
    let n = select(valid, width, 0usize);
    let base = row * width;
    let inv_width = 1.0 / f32::cast_from(width);
    let stat = select(valid, row, 0usize);
    let mean = mean_in[stat];
    let r = rstd[stat];
    let mut acc_g = 0.0f32.runtime();
    let mut acc_gh = 0.0f32.runtime();
    let mut j = UNIT_POS_X as usize;
    while j < n {
        let h = (f32::cast_from(input[base + j]) - mean) * r;
        let mut g = f32::cast_from(grad_out[base + j]);
        if affine {
            g *= f32::cast_from(weight[j]);
        }
        acc_g += g;
        acc_gh += g * h;
        j += units as usize;
    }
    let mean_g = row_sum(&mut shared, acc_g, units) * inv_width;
    let mean_gh = row_sum(&mut shared, acc_gh, units) * inv_width;
    let mut j = UNIT_POS_X as usize;
    while j < n {
        let h = (f32::cast_from(input[base + j]) - mean) * r;
        let mut g = f32::cast_from(grad_out[base + j]);
        if affine {
            g *= f32::cast_from(weight[j]);
        }
        grad_in[base + j] = G::cast_from(r * (g - mean_g - h * mean_gh));
        j += units as usize;
    }
}

/// Rows per cube's share of a column sum, at least (see [`norm_affine_grads`]).
const ROWS_PER_CHUNK: usize = 64;
/// At most this many row chunks: the partial sums then take one small reduction.
const MAX_CHUNKS: usize = 256;

/// The norms' parameter gradients as per-chunk column sums: for each block of 32 columns and
/// chunk of rows, `sum dy * n` (RMSNorm: `n = round(x r)`; LayerNorm: `n = (x - mean) r`, and
/// `sum dy` for the bias). As burn's `sum_dim(0)` the sum over rows runs one unit per output
/// column down all the rows: for Qwen3's q/k norms that is 128 columns over ~67k rows.
#[cube(launch_unchecked)]
#[allow(clippy::too_many_arguments)]
fn norm_affine_grad_kernel<G: Float>(
    input: &Array<G>,
    mean_in: &Array<f32>,
    rstd: &Array<f32>,
    grad_out: &Array<G>,
    partial_w: &mut Array<f32>,
    partial_b: &mut Array<f32>,
    rows: usize,
    width: usize,
    rows_per_chunk: usize,
    #[comptime] layer: bool,
) {
    let mut shared_w = SharedMemory::<f32>::new(256usize);
    let mut shared_b = SharedMemory::<f32>::new(256usize);
    let col = CUBE_POS_X as usize * 32 + UNIT_POS_X as usize;
    let chunk = CUBE_POS_Y as usize;
    let start = chunk * rows_per_chunk;
    let end = select(start + rows_per_chunk < rows, start + rows_per_chunk, rows);
    let mut acc_w = 0.0f32.runtime();
    let mut acc_b = 0.0f32.runtime();
    if col < width {
        let mut r = start + UNIT_POS_Y as usize;
        while r < end {
            let x = f32::cast_from(input[r * width + col]);
            let dy = f32::cast_from(grad_out[r * width + col]);
            if layer {
                acc_w += dy * (x - mean_in[r]) * rstd[r];
                acc_b += dy;
            } else {
                acc_w += dy * f32::cast_from(G::cast_from(x * rstd[r]));
            }
            r += 8;
        }
    }
    let slot = UNIT_POS_Y as usize * 32 + UNIT_POS_X as usize;
    shared_w[slot] = acc_w;
    shared_b[slot] = acc_b;
    sync_cube();
    if UNIT_POS_Y == 0 && col < width {
        let mut total_w = 0.0f32.runtime();
        let mut total_b = 0.0f32.runtime();
        let mut k = 0usize.runtime();
        while k < 8 {
            total_w += shared_w[k * 32 + UNIT_POS_X as usize];
            total_b += shared_b[k * 32 + UNIT_POS_X as usize];
            k += 1;
        }
        partial_w[chunk * width + col] = total_w;
        if layer {
            partial_b[chunk * width + col] = total_b;
        }
    }
}

/// The gradients of a norm's scale (and, for LayerNorm, given `mean`, its bias) as f32 partial
/// column sums `[chunks, width]`, one row per chunk of rows, to be summed over the chunks.
/// RMSNorm without `mean`. `None` for layouts it does not take.
#[allow(clippy::type_complexity)]
pub fn norm_affine_grads<R: CubeRuntime>(
    x: &CubeTensor<R>,
    mean: Option<&CubeTensor<R>>,
    rstd: &CubeTensor<R>,
    grad: &CubeTensor<R>,
) -> Option<(CubeTensor<R>, Option<CubeTensor<R>>)> {
    let (rows, width) = rows_width(x)?;
    if !vector_of(rstd, rows, DType::F32)
        || !mean.is_none_or(|m| vector_of(m, rows, DType::F32))
        || rows_width(grad) != Some((rows, width))
        || grad.dtype != x.dtype
    {
        return None;
    }
    let chunks = rows.div_ceil(ROWS_PER_CHUNK).clamp(1, MAX_CHUNKS);
    let rows_per_chunk = rows.div_ceil(chunks).max(1);
    let chunks = rows.div_ceil(rows_per_chunk).max(1);
    if chunks > 65_535 || width.div_ceil(32) > 65_535 {
        return None;
    }
    let partial_w = empty(x, &[chunks, width], DType::F32);
    let partial_b = mean.map(|_| empty(x, &[chunks, width], DType::F32));
    let count = CubeCount::new_2d(width.div_ceil(32) as u32, chunks as u32);
    let (m, b) = (mean.unwrap_or(rstd), partial_b.as_ref().unwrap_or(&partial_w));
    macro_rules! go {
        ($g:ty) => {
            unsafe {
                norm_affine_grad_kernel::launch_unchecked::<$g, R>(
                    &x.client,
                    count,
                    CubeDim::new_2d(32, 8),
                    arr(x),
                    arr(m),
                    arr(rstd),
                    arr(grad),
                    arr(&partial_w),
                    arr(b),
                    rows,
                    width,
                    rows_per_chunk,
                    mean.is_some(),
                )
            }
        };
    }
    by_dtype!(x.dtype, go);
    Some((partial_w, partial_b))
}

/// RMSNorm of `x` (contiguous, any rank) scaled by `weight` (`[width]`, `x`'s dtype): the output
/// (`x`'s shape and dtype) and `1 / rms` per row (f32 `[rows]`). `None`: a layout or dtype it
/// does not take (nothing launched).
pub fn rms_norm<R: CubeRuntime>(x: &CubeTensor<R>, weight: &CubeTensor<R>, eps: f32) -> Option<(CubeTensor<R>, CubeTensor<R>)> {
    let (rows, width) = rows_width(x)?;
    if !vector_of(weight, width, x.dtype) {
        return None;
    }
    let out = empty(x, &x.meta.shape().to_vec(), x.dtype);
    let rstd = empty(x, &[rows], DType::F32);
    let layout = row_layout(width);
    macro_rules! go {
        ($g:ty) => {
            unsafe {
                rms_norm_kernel::launch_unchecked::<$g, R>(
                    &x.client,
                    layout.count(rows),
                    layout.dim(),
                    arr(x),
                    arr(weight),
                    arr(&out),
                    arr(&rstd),
                    rows,
                    width,
                    eps,
                    layout.units,
                    layout.rows_per_cube,
                )
            }
        };
    }
    by_dtype!(x.dtype, go);
    Some((out, rstd))
}

/// The gradient of [`rms_norm`]'s output with respect to `x`, from `grad` (the output's
/// gradient, `x`'s shape and dtype) and the saved `rstd`.
pub fn rms_norm_backward<R: CubeRuntime>(x: &CubeTensor<R>, weight: &CubeTensor<R>, rstd: &CubeTensor<R>, grad: &CubeTensor<R>) -> Option<CubeTensor<R>> {
    let (rows, width) = rows_width(x)?;
    if !vector_of(weight, width, x.dtype) || !vector_of(rstd, rows, DType::F32) || rows_width(grad) != Some((rows, width)) || grad.dtype != x.dtype {
        return None;
    }
    let out = empty(x, &x.meta.shape().to_vec(), x.dtype);
    let layout = row_layout(width);
    macro_rules! go {
        ($g:ty) => {
            unsafe {
                rms_norm_backward_kernel::launch_unchecked::<$g, R>(
                    &x.client,
                    layout.count(rows),
                    layout.dim(),
                    arr(x),
                    arr(weight),
                    arr(rstd),
                    arr(grad),
                    arr(&out),
                    rows,
                    width,
                    layout.units,
                    layout.rows_per_cube,
                )
            }
        };
    }
    by_dtype!(x.dtype, go);
    Some(out)
}

/// LayerNorm of `x` (contiguous, any rank) with optional `weight` and `bias` (`[width]`, `x`'s
/// dtype): the output and the per-row mean and `1 / std` (f32 `[rows]`).
pub fn layer_norm<R: CubeRuntime>(
    x: &CubeTensor<R>,
    weight: Option<&CubeTensor<R>>,
    bias: Option<&CubeTensor<R>>,
    eps: f32,
) -> Option<(CubeTensor<R>, CubeTensor<R>, CubeTensor<R>)> {
    let (rows, width) = rows_width(x)?;
    if !weight.is_none_or(|w| vector_of(w, width, x.dtype)) || !bias.is_none_or(|b| vector_of(b, width, x.dtype)) {
        return None;
    }
    let out = empty(x, &x.meta.shape().to_vec(), x.dtype);
    let mean = empty(x, &[rows], DType::F32);
    let rstd = empty(x, &[rows], DType::F32);
    let layout = row_layout(width);
    // An absent weight or bias: any buffer of the dtype (never read).
    let (w, b) = (weight.unwrap_or(x), bias.unwrap_or(x));
    macro_rules! go {
        ($g:ty) => {
            unsafe {
                layer_norm_kernel::launch_unchecked::<$g, R>(
                    &x.client,
                    layout.count(rows),
                    layout.dim(),
                    arr(x),
                    arr(w),
                    arr(b),
                    arr(&out),
                    arr(&mean),
                    arr(&rstd),
                    rows,
                    width,
                    eps,
                    layout.units,
                    layout.rows_per_cube,
                    weight.is_some(),
                    bias.is_some(),
                )
            }
        };
    }
    by_dtype!(x.dtype, go);
    Some((out, mean, rstd))
}

/// The gradient of [`layer_norm`]'s output with respect to `x`.
pub fn layer_norm_backward<R: CubeRuntime>(
    x: &CubeTensor<R>,
    weight: Option<&CubeTensor<R>>,
    mean: &CubeTensor<R>,
    rstd: &CubeTensor<R>,
    grad: &CubeTensor<R>,
) -> Option<CubeTensor<R>> {
    let (rows, width) = rows_width(x)?;
    let stats = vector_of(mean, rows, DType::F32) && vector_of(rstd, rows, DType::F32);
    if !weight.is_none_or(|w| vector_of(w, width, x.dtype)) || !stats || rows_width(grad) != Some((rows, width)) || grad.dtype != x.dtype {
        return None;
    }
    let out = empty(x, &x.meta.shape().to_vec(), x.dtype);
    let layout = row_layout(width);
    let w = weight.unwrap_or(x);
    macro_rules! go {
        ($g:ty) => {
            unsafe {
                layer_norm_backward_kernel::launch_unchecked::<$g, R>(
                    &x.client,
                    layout.count(rows),
                    layout.dim(),
                    arr(x),
                    arr(w),
                    arr(mean),
                    arr(rstd),
                    arr(grad),
                    arr(&out),
                    rows,
                    width,
                    layout.units,
                    layout.rows_per_cube,
                    weight.is_some(),
                )
            }
        };
    }
    by_dtype!(x.dtype, go);
    Some(out)
}
