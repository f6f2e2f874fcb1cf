//! GPU paths of burn's CubeCL backends (CUDA, wgpu) that burn 0.21 lacks, reached from generic
//! code: [`fused_adamw`] (feature `cuda` or `wgpu`) runs one kernel per parameter and
//! [`sum_of_squares`] one per tensor (plus one) for a global norm, when the backend is a CubeCL
//! one, and return `None` otherwise (the caller then uses tensor ops);
//! [`cublas`] (feature `cublas`, built by `scripts/gpu-build.sh` with the patches in `patches/`)
//! runs every CUDA matrix product through cuBLASLt.

#[cfg(any(feature = "cuda", feature = "wgpu"))]
pub mod adamw;
#[cfg(feature = "cublas")]
pub mod cublas;
#[cfg(any(feature = "cuda", feature = "wgpu"))]
pub mod sum_squares;

use burn::tensor::{Tensor, backend::Backend};

/// The numbers of one AdamW step (see [`fused_adamw`]).
#[derive(Debug, Clone, Copy)]
pub struct AdamWStep {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub weight_decay: f32,
    /// The step count `t` after this step (1 for the first).
    pub t: u64,
}

/// `torch.optim.AdamW` for one flattened parameter in one kernel, when `B` is a CubeCL backend
/// compiled in (CUDA, wgpu): `m`, `v` and `master` (f32, same length) are updated in place and
/// the new parameter is returned as a new tensor of `param`'s dtype (`master` is the f32 copy of a
/// lower-precision parameter; without it `param` must be f32 and is read, never written). `clip`
/// `[1]` scales the gradient; a non-finite value skips the update (the parameter comes back
/// unchanged). `None`: not a CubeCL backend (or a layout the kernel does not take); nothing was
/// changed.
pub fn fused_adamw<B: Backend>(
    grad: &Tensor<B, 1>,
    clip: &Tensor<B, 1>,
    m: &Tensor<B, 1>,
    v: &Tensor<B, 1>,
    master: Option<&Tensor<B, 1>>,
    param: &Tensor<B, 1>,
    step: AdamWStep,
) -> Option<Tensor<B, 1>> {
    #[cfg(any(feature = "cuda", feature = "wgpu"))]
    {
        let s = adamw::AdamWScalars {
            lr: step.lr,
            beta1: step.beta1,
            beta2: step.beta2,
            eps: step.eps,
            decay: 1.0 - step.lr * step.weight_decay,
            bias_correction1: 1.0 - step.beta1.powi(step.t as i32),
            bias_correction2_sqrt: (1.0 - step.beta2.powi(step.t as i32)).sqrt(),
        };
        macro_rules! try_runtime {
            ($r:ty) => {
                if let (Some(g), Some(c), Some(mm), Some(vv), Some(p)) =
                    (cube::<B, $r>(grad), cube::<B, $r>(clip), cube::<B, $r>(m), cube::<B, $r>(v), cube::<B, $r>(param))
                {
                    let ma = master.map(|t| cube::<B, $r>(t));
                    if ma.as_ref().is_some_and(Option::is_none) {
                        return None;
                    }
                    let ma = ma.flatten();
                    // A fresh output: the caller's parameter may still be referenced elsewhere.
                    let out =
                        burn_cubecl::ops::numeric::empty_device_contiguous_dtype::<$r>(p.client.clone(), p.device.clone(), p.meta.shape().clone(), p.dtype);
                    if !adamw::adamw_step::<$r>(&g, &c, &mm, &vv, ma.as_ref(), &p, &out, s) {
                        return None;
                    }
                    return Some(from_cube::<B, $r>(out));
                }
            };
        }
        #[cfg(feature = "cuda")]
        try_runtime!(burn_cubecl::cubecl::cuda::CudaRuntime);
        #[cfg(feature = "wgpu")]
        try_runtime!(burn_cubecl::cubecl::wgpu::WgpuRuntime);
    }
    let _ = (grad, clip, m, v, master, param, step);
    None
}

/// The sum of the squares of every element of `tensors` (any lengths, f32/f16/bf16), accumulated
/// in f32, as a new f32 `[1]` tensor, in one kernel launch per tensor and one more (see
/// [`sum_squares`]), when `B` is a CubeCL backend compiled in. `None`: not one, a tensor is not
/// contiguous or of another dtype, or `tensors` is empty; nothing was launched.
pub fn sum_of_squares<B: Backend>(tensors: &[Tensor<B, 1>]) -> Option<Tensor<B, 1>> {
    #[cfg(any(feature = "cuda", feature = "wgpu"))]
    {
        macro_rules! try_runtime {
            ($r:ty) => {
                let cubes: Option<Vec<_>> = tensors.iter().map(|t| cube::<B, $r>(t)).collect();
                if let Some(cubes) = cubes
                    && !cubes.is_empty()
                {
                    return sum_squares::sum_of_squares::<$r>(&cubes).map(from_cube::<B, $r>);
                }
            };
        }
        #[cfg(feature = "cuda")]
        try_runtime!(burn_cubecl::cubecl::cuda::CudaRuntime);
        #[cfg(feature = "wgpu")]
        try_runtime!(burn_cubecl::cubecl::wgpu::WgpuRuntime);
    }
    let _ = tensors;
    None
}

/// Whether [`fused_adamw`] runs on backend `B` (a CubeCL backend compiled in).
pub fn fused_adamw_available<B: Backend>() -> bool {
    use std::any::TypeId;
    let id = TypeId::of::<B::FloatTensorPrimitive>();
    #[cfg(feature = "cuda")]
    if id == TypeId::of::<burn_cubecl::tensor::CubeTensor<burn_cubecl::cubecl::cuda::CudaRuntime>>() {
        return true;
    }
    #[cfg(feature = "wgpu")]
    if id == TypeId::of::<burn_cubecl::tensor::CubeTensor<burn_cubecl::cubecl::wgpu::WgpuRuntime>>() {
        return true;
    }
    let _ = id;
    false
}

/// The CubeCL primitive under a tensor of backend `B`, when `B`'s float primitive is runtime
/// `R`'s (any `CubeBackend<R, ..>`). Shares the buffer (a clone of the handle).
#[cfg(any(feature = "cuda", feature = "wgpu"))]
fn cube<B: Backend, R: burn_cubecl::CubeRuntime>(t: &Tensor<B, 1>) -> Option<burn_cubecl::tensor::CubeTensor<R>> {
    let prim: B::FloatTensorPrimitive = t.clone().into_primitive().tensor();
    let any: Box<dyn std::any::Any> = Box::new(prim);
    any.downcast::<burn_cubecl::tensor::CubeTensor<R>>().ok().map(|b| *b)
}

#[cfg(any(feature = "cuda", feature = "wgpu"))]
fn from_cube<B: Backend, R: burn_cubecl::CubeRuntime>(t: burn_cubecl::tensor::CubeTensor<R>) -> Tensor<B, 1> {
    let any: Box<dyn std::any::Any> = Box::new(t);
    let prim = *any.downcast::<B::FloatTensorPrimitive>().expect("checked by `cube` first");
    Tensor::from_primitive(burn::tensor::TensorPrimitive::Float(prim))
}
