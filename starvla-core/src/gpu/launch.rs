//! What the launches of `gpu`'s kernels share: new output buffers, array arguments, the layout
//! checks, and the dispatch over the float dtypes a kernel is compiled for.

use burn::tensor::DType;
use burn_cubecl::CubeRuntime;
use burn_cubecl::cubecl::prelude::*;
use burn_cubecl::tensor::CubeTensor;

/// A new contiguous tensor on `like`'s device.
pub fn empty<R: CubeRuntime>(like: &CubeTensor<R>, shape: &[usize], dtype: DType) -> CubeTensor<R> {
    burn_cubecl::ops::numeric::empty_device_contiguous_dtype::<R>(like.client.clone(), like.device.clone(), shape.to_vec().into(), dtype)
}

pub fn arr<R: CubeRuntime>(t: &CubeTensor<R>) -> ArrayArg<R> {
    unsafe { ArrayArg::from_raw_parts(t.handle.clone(), t.meta.num_elements()) }
}

/// `[rows, width]` of a contiguous tensor of rank >= 1 in f32/f16/bf16, or `None`.
pub fn rows_width<R: CubeRuntime>(t: &CubeTensor<R>) -> Option<(usize, usize)> {
    let dims = t.meta.shape().to_vec();
    let width = *dims.last()?;
    let float = matches!(t.dtype, DType::F32 | DType::BF16 | DType::F16);
    (float && t.is_contiguous() && width > 0).then(|| (t.meta.num_elements() / width, width))
}

/// Whether `t` is a contiguous vector of `n` values of `dtype`.
pub fn vector_of<R: CubeRuntime>(t: &CubeTensor<R>, n: usize, dtype: DType) -> bool {
    t.is_contiguous() && t.meta.num_elements() == n && t.dtype == dtype
}

macro_rules! by_dtype {
    ($dtype:expr, $go:ident) => {
        match $dtype {
            DType::F32 => $go!(f32),
            DType::BF16 => $go!(half::bf16),
            DType::F16 => $go!(half::f16),
            _ => return None,
        }
    };
}
pub(crate) use by_dtype;
