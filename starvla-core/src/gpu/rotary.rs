//! Rotary position embeddings (HF's rotate-half) in one kernel each way. As tensor ops
//! (`nn::apply_rotary`) a rotation is two casts, two slices, a negation, a concatenation, two
//! products and a sum, run for the queries and the keys of every layer; the kernel also reads the
//! heads where they lie (the `[B, L, H, D]` projection seen as `[B, H, L, D]`) and writes them
//! contiguous, as the attention products want them.
//!
//! Computed in f32 and rounded once to the input's dtype: the vision tower's arithmetic exactly
//! (HF rotates its q/k in f32); for a bf16 text model it skips the intermediate roundings of HF's
//! bf16 `q * cos + rotate_half(q) * sin`.

use burn::tensor::DType;
use burn_cubecl::CubeRuntime;
use burn_cubecl::cubecl;
use burn_cubecl::cubecl::prelude::*;
use burn_cubecl::tensor::CubeTensor;

use super::launch::{arr, by_dtype, empty};

/// `out[b,h,l,d] = x[d] cos[d] + sign(d) x[d'] sin[d]` with `d' = d ± D/2`, `sign = -1` in the
/// first half. The backward (the transpose) is `dx[d] = dy[d] cos[d] - sign(d) dy[d'] sin[d']`.
#[cube(launch_unchecked)]
#[allow(clippy::too_many_arguments)]
fn rotary_kernel<G: Float>(
    input: &Array<G>,
    cos: &Array<f32>,
    sin: &Array<f32>,
    output: &mut Array<G>,
    heads: usize,
    len: usize,
    dim: usize,
    s0: usize,
    s1: usize,
    s2: usize,
    s3: usize,
    table_batch_stride: usize,
    #[comptime] backward: bool,
) {
    let i = ABSOLUTE_POS;
    if i < output.len() {
        let d = i % dim;
        let l = (i / dim) % len;
        let h = (i / (dim * len)) % heads;
        let b = i / (dim * len * heads);
        let half = dim / 2;
        let p = (d + half) % dim;
        let sign = select(d < half, -1.0f32, 1.0f32);
        let base = b * s0 + h * s1 + l * s2;
        let x = f32::cast_from(input[base + d * s3]);
        let xp = f32::cast_from(input[base + p * s3]);
        let t = b * table_batch_stride + l * dim;
        let mut out = x * cos[t + d];
        if backward {
            out -= sign * xp * sin[t + p];
        } else {
            out += sign * xp * sin[t + d];
        }
        output[i] = G::cast_from(out);
    }
}

/// The rotation of `x` `[B, H, L, D]` (any strides, f32/f16/bf16) by `cos`, `sin` (f32
/// `[B or 1, L, D]`, contiguous), or with `backward` its transpose (the gradient of `x` from the
/// output's). A new contiguous tensor in `x`'s dtype; `None` for shapes or dtypes it does not take.
pub fn rotary<R: CubeRuntime>(x: &CubeTensor<R>, cos: &CubeTensor<R>, sin: &CubeTensor<R>, backward: bool) -> Option<CubeTensor<R>> {
    let dims = x.meta.shape().to_vec();
    let strides = x.meta.strides().to_vec();
    let table = cos.meta.shape().to_vec();
    if dims.len() != 4 || strides.len() != 4 || !matches!(x.dtype, DType::F32 | DType::BF16 | DType::F16) {
        return None;
    }
    let [b, h, l, d] = [dims[0], dims[1], dims[2], dims[3]];
    let fits = |t: &CubeTensor<R>| t.dtype == DType::F32 && t.is_contiguous() && t.meta.shape().to_vec() == table;
    if d == 0 || d % 2 != 0 || table.len() != 3 || !(table[0] == b || table[0] == 1) || table[1] != l || table[2] != d || !fits(cos) || !fits(sin) {
        return None;
    }
    let n = b * h * l * d;
    let out = empty(x, &dims, x.dtype);
    if n == 0 {
        return Some(out);
    }
    // What the kernel may read of `x`: up to its last element (a view may start anywhere).
    let extent = 1 + dims.iter().zip(&strides).map(|(n, s)| (n - 1) * s).sum::<usize>();
    let input = unsafe { ArrayArg::from_raw_parts(x.handle.clone(), extent) };
    let dim = CubeDim::new_1d(256);
    let count = cubecl::calculate_cube_count_elemwise(&x.client, n, dim);
    let table_batch_stride = if table[0] == 1 { 0 } else { l * d };
    macro_rules! go {
        ($g:ty) => {{
            unsafe {
                rotary_kernel::launch_unchecked::<$g, R>(
                    &x.client,
                    count,
                    dim,
                    input,
                    arr(cos),
                    arr(sin),
                    arr(&out),
                    h,
                    l,
                    d,
                    strides[0],
                    strides[1],
                    strides[2],
                    strides[3],
                    table_batch_stride,
                    backward,
                )
            }
        }};
    }
    by_dtype!(x.dtype, go);
    Some(out)
}
