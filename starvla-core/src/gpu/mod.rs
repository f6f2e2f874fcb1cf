//! GPU paths of burn's CubeCL backends (CUDA, wgpu) that burn 0.21 lacks, reached from generic
//! code: [`fused_adamw`] (feature `cuda` or `wgpu`) runs one kernel per parameter and
//! [`sum_of_squares`] one per tensor (plus one) for a global norm, when the backend is a CubeCL
//! one, and return `None` otherwise (the caller then uses tensor ops);
//! [`cublas`] (feature `cublas`, built by `scripts/gpu-build.sh` with the patches in `patches/`)
//! runs every CUDA matrix product through cuBLASLt. The forward kernels of the shared modules
//! ([`rms_norm`], [`layer_norm`], [`attention_softmax`], [`rotary`], [`gelu_tanh`], [`silu_mul`] and their
//! backward halves) work the same way: one kernel where burn's tensor ops launch several, `None`
//! on other backends or layouts, and `nn`'s autodiff nodes call them on the backend under
//! `Autodiff`.

#[cfg(any(feature = "cuda", feature = "wgpu"))]
pub mod activations;
#[cfg(any(feature = "cuda", feature = "wgpu"))]
pub mod adamw;
#[cfg(feature = "cublas")]
pub mod cublas;
#[cfg(any(feature = "cuda", feature = "wgpu"))]
mod launch;
#[cfg(any(feature = "cuda", feature = "wgpu"))]
pub mod norms;
#[cfg(any(feature = "cuda", feature = "wgpu"))]
pub mod rotary;
#[cfg(any(feature = "cuda", feature = "wgpu"))]
mod rows;
#[cfg(any(feature = "cuda", feature = "wgpu"))]
pub mod softmax;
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
                    (cube::<B, $r, 1>(grad), cube::<B, $r, 1>(clip), cube::<B, $r, 1>(m), cube::<B, $r, 1>(v), cube::<B, $r, 1>(param))
                {
                    let ma = master.map(|t| cube::<B, $r, 1>(t));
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
                    return Some(from_cube::<B, $r, 1>(out));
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
                let cubes: Option<Vec<_>> = tensors.iter().map(|t| cube::<B, $r, 1>(t)).collect();
                if let Some(cubes) = cubes
                    && !cubes.is_empty()
                {
                    return sum_squares::sum_of_squares::<$r>(&cubes).map(from_cube::<B, $r, 1>);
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

/// Whether the modules' kernels run on backend `B`: they are on ([`fused_kernels`]) and `B` is a
/// CubeCL backend compiled in (not `Autodiff` over one: the nodes in `nn` reach those).
pub fn module_kernels_run_on<B: Backend>() -> bool {
    fused_kernels() && fused_adamw_available::<B>()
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
fn cube<B: Backend, R: burn_cubecl::CubeRuntime, const D: usize>(t: &Tensor<B, D>) -> Option<burn_cubecl::tensor::CubeTensor<R>> {
    let prim: B::FloatTensorPrimitive = t.clone().into_primitive().tensor();
    let any: Box<dyn std::any::Any> = Box::new(prim);
    any.downcast::<burn_cubecl::tensor::CubeTensor<R>>().ok().map(|b| *b)
}

#[cfg(any(feature = "cuda", feature = "wgpu"))]
fn from_cube<B: Backend, R: burn_cubecl::CubeRuntime, const D: usize>(t: burn_cubecl::tensor::CubeTensor<R>) -> Tensor<B, D> {
    let any: Box<dyn std::any::Any> = Box::new(t);
    let prim = *any.downcast::<B::FloatTensorPrimitive>().expect("checked by `cube` first");
    Tensor::from_primitive(burn::tensor::TensorPrimitive::Float(prim))
}

static FUSED: std::sync::OnceLock<std::sync::atomic::AtomicBool> = std::sync::OnceLock::new();

fn fused_switch() -> &'static std::sync::atomic::AtomicBool {
    FUSED.get_or_init(|| std::sync::atomic::AtomicBool::new(std::env::var("STARVLA_FUSED_KERNELS").map_or(true, |v| v != "0")))
}

/// Whether the modules' kernels below run (on by default; `STARVLA_FUSED_KERNELS=0` in the
/// environment, or [`set_fused_kernels`], turns them off, so burn's tensor ops run instead: the
/// A/B of the bench and the reference of its `check`).
pub fn fused_kernels() -> bool {
    fused_switch().load(std::sync::atomic::Ordering::Relaxed)
}

/// Turns the modules' kernels on or off for the whole process (see [`fused_kernels`]).
pub fn set_fused_kernels(on: bool) {
    fused_switch().store(on, std::sync::atomic::Ordering::Relaxed);
}

/// [`cube`], made contiguous (a copy only when it is not); `None` while [`fused_kernels`] is off.
/// Every wrapper of the modules' kernels below reads its inputs through it.
#[cfg(any(feature = "cuda", feature = "wgpu"))]
fn dense<B: Backend, R: burn_cubecl::CubeRuntime, const D: usize>(t: &Tensor<B, D>) -> Option<burn_cubecl::tensor::CubeTensor<R>> {
    if !fused_kernels() {
        return None;
    }
    cube::<B, R, D>(t).map(burn_cubecl::kernel::into_contiguous)
}

thread_local! {
    static LAUNCHES: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// How many results of the modules' kernels below this thread received (the tests check that the kernel,
/// not the tensor-op fallback, produced what they compare).
pub fn fused_launches_on_this_thread() -> u64 {
    LAUNCHES.with(|c| c.get())
}

/// [`from_cube`] of a kernel's result, counted.
#[cfg(any(feature = "cuda", feature = "wgpu"))]
fn launched<B: Backend, R: burn_cubecl::CubeRuntime, const D: usize>(t: burn_cubecl::tensor::CubeTensor<R>) -> Tensor<B, D> {
    LAUNCHES.with(|c| c.set(c.get() + 1));
    from_cube(t)
}

/// [`dense`] of an optional input: `Some(None)` without one, `None` when it is not of runtime `R`.
#[cfg(any(feature = "cuda", feature = "wgpu"))]
fn dense_opt<B: Backend, R: burn_cubecl::CubeRuntime, const D: usize>(t: Option<&Tensor<B, D>>) -> Option<Option<burn_cubecl::tensor::CubeTensor<R>>> {
    match t {
        Some(t) => dense::<B, R, D>(t).map(Some),
        None => Some(None),
    }
}

/// Runs `$body` with `$r` naming each CubeCL runtime compiled in (CUDA, wgpu), in turn; the body
/// returns when its tensors are of that runtime.
macro_rules! each_runtime {
    ($r:ident => $body:block) => {
        #[cfg(feature = "cuda")]
        {
            type $r = burn_cubecl::cubecl::cuda::CudaRuntime;
            $body
        }
        #[cfg(feature = "wgpu")]
        {
            type $r = burn_cubecl::cubecl::wgpu::WgpuRuntime;
            $body
        }
    };
}

/// RMSNorm over the last axis of `x` scaled by `weight` (`[width]`, `x`'s dtype), in one kernel
/// ([`norms`]): the output and `1 / rms` per row (f32, `[rows]`, rows = all leading axes).
/// `None`: not a CubeCL backend, not contiguous, or another dtype.
pub fn rms_norm<B: Backend, const D: usize>(x: &Tensor<B, D>, weight: &Tensor<B, 1>, eps: f64) -> Option<(Tensor<B, D>, Tensor<B, 1>)> {
    each_runtime!(R => {
        if let (Some(xc), Some(wc)) = (dense::<B, R, D>(x), dense::<B, R, 1>(weight)) {
            let (y, rstd) = norms::rms_norm(&xc, &wc, eps as f32)?;
            return Some((launched(y), launched(rstd)));
        }
    });
    let _ = (x, weight, eps);
    None
}

/// The gradient of [`rms_norm`] with respect to `x`, from the output's gradient `grad`.
pub fn rms_norm_backward<B: Backend, const D: usize>(
    x: &Tensor<B, D>,
    weight: &Tensor<B, 1>,
    rstd: &Tensor<B, 1>,
    grad: &Tensor<B, D>,
) -> Option<Tensor<B, D>> {
    each_runtime!(R => {
        if let (Some(xc), Some(wc), Some(rc), Some(gc)) = (dense::<B, R, D>(x), dense::<B, R, 1>(weight), dense::<B, R, 1>(rstd), dense::<B, R, D>(grad)) {
            return norms::rms_norm_backward(&xc, &wc, &rc, &gc).map(launched);
        }
    });
    let _ = (x, weight, rstd, grad);
    None
}

/// LayerNorm over the last axis with optional `weight`, `bias` (`[width]`, `x`'s dtype), in one
/// kernel: the output, and the mean and `1 / std` per row (f32 `[rows]`).
#[allow(clippy::type_complexity)]
pub fn layer_norm<B: Backend, const D: usize>(
    x: &Tensor<B, D>,
    weight: Option<&Tensor<B, 1>>,
    bias: Option<&Tensor<B, 1>>,
    eps: f64,
) -> Option<(Tensor<B, D>, Tensor<B, 1>, Tensor<B, 1>)> {
    each_runtime!(R => {
        if let Some(xc) = dense::<B, R, D>(x) {
            let w = dense_opt::<B, R, 1>(weight)?;
            let b = dense_opt::<B, R, 1>(bias)?;
            let (y, mean, rstd) = norms::layer_norm(&xc, w.as_ref(), b.as_ref(), eps as f32)?;
            return Some((launched(y), launched(mean), launched(rstd)));
        }
    });
    let _ = (x, weight, bias, eps);
    None
}

/// The gradient of [`layer_norm`] with respect to `x`.
pub fn layer_norm_backward<B: Backend, const D: usize>(
    x: &Tensor<B, D>,
    weight: Option<&Tensor<B, 1>>,
    mean: &Tensor<B, 1>,
    rstd: &Tensor<B, 1>,
    grad: &Tensor<B, D>,
) -> Option<Tensor<B, D>> {
    each_runtime!(R => {
        if let (Some(xc), Some(mc), Some(rc), Some(gc)) = (dense::<B, R, D>(x), dense::<B, R, 1>(mean), dense::<B, R, 1>(rstd), dense::<B, R, D>(grad)) {
            let w = dense_opt::<B, R, 1>(weight)?;
            return norms::layer_norm_backward(&xc, w.as_ref(), &mc, &rc, &gc).map(launched);
        }
    });
    let _ = (x, weight, mean, rstd, grad);
    None
}

/// Attention's `softmax(scale * scores + bias)` over the keys in one kernel ([`softmax`]):
/// `scores` `[B, G, Lq, Lk]` (G query groups), `bias` f32 `[B, 1, Lq', Lk]` where the query index
/// of score row `r` is `r % Lq'`; the probabilities in the scores' dtype.
pub fn attention_softmax<B: Backend>(scores: &Tensor<B, 4>, bias: Option<&Tensor<B, 4>>, queries: usize, scale: f64) -> Option<Tensor<B, 4>> {
    each_runtime!(R => {
        if let Some(sc) = dense::<B, R, 4>(scores) {
            let bc = dense_opt::<B, R, 4>(bias)?;
            return softmax::attention_softmax(&sc, bc.as_ref(), queries, scale as f32).map(launched);
        }
    });
    let _ = (scores, bias, queries, scale);
    None
}

/// `scale * p * (dp - rowsum(dp * p))`: the gradient of scaled scores through a softmax.
pub fn softmax_backward<B: Backend, const D: usize>(p: &Tensor<B, D>, dp: &Tensor<B, D>, scale: f64) -> Option<Tensor<B, D>> {
    each_runtime!(R => {
        if let (Some(pc), Some(dc)) = (dense::<B, R, D>(p), dense::<B, R, D>(dp)) {
            return softmax::softmax_backward(&pc, &dc, scale as f32).map(launched);
        }
    });
    let _ = (p, dp, scale);
    None
}

/// `gelu(x, approximate="tanh")` in one kernel ([`activations`]).
pub fn gelu_tanh<B: Backend, const D: usize>(x: &Tensor<B, D>) -> Option<Tensor<B, D>> {
    each_runtime!(R => {
        if let Some(xc) = dense::<B, R, D>(x) {
            return activations::gelu_tanh(&xc).map(launched);
        }
    });
    let _ = x;
    None
}

/// The gradient of [`gelu_tanh`] at `x` times `grad`.
pub fn gelu_tanh_backward<B: Backend, const D: usize>(x: &Tensor<B, D>, grad: &Tensor<B, D>) -> Option<Tensor<B, D>> {
    each_runtime!(R => {
        if let (Some(xc), Some(gc)) = (dense::<B, R, D>(x), dense::<B, R, D>(grad)) {
            return activations::gelu_tanh_backward(&xc, &gc).map(launched);
        }
    });
    let _ = (x, grad);
    None
}

/// `silu(gate) * up` in one kernel.
pub fn silu_mul<B: Backend, const D: usize>(gate: &Tensor<B, D>, up: &Tensor<B, D>) -> Option<Tensor<B, D>> {
    each_runtime!(R => {
        if let (Some(gc), Some(uc)) = (dense::<B, R, D>(gate), dense::<B, R, D>(up)) {
            return activations::silu_mul(&gc, &uc).map(launched);
        }
    });
    let _ = (gate, up);
    None
}

/// The gradients of [`silu_mul`] with respect to `gate` and `up`.
pub fn silu_mul_backward<B: Backend, const D: usize>(gate: &Tensor<B, D>, up: &Tensor<B, D>, grad: &Tensor<B, D>) -> Option<(Tensor<B, D>, Tensor<B, D>)> {
    each_runtime!(R => {
        if let (Some(gc), Some(uc), Some(dc)) = (dense::<B, R, D>(gate), dense::<B, R, D>(up), dense::<B, R, D>(grad)) {
            let (dg, du) = activations::silu_mul_backward(&gc, &uc, &dc)?;
            return Some((launched(dg), launched(du)));
        }
    });
    let _ = (gate, up, grad);
    None
}

/// HF's rotate-half rotation of `x` `[B, H, L, D]` (any strides) by f32 `cos`, `sin`
/// (`[B or 1, L, D]`), computed in f32, as a new contiguous tensor of `x`'s dtype ([`rotary`]);
/// with `backward` its transpose (the gradient of `x` from the output's).
pub fn rotate<B: Backend>(x: &Tensor<B, 4>, cos: &Tensor<B, 3>, sin: &Tensor<B, 3>, backward: bool) -> Option<Tensor<B, 4>> {
    each_runtime!(R => {
        if let (Some(xc), Some(cc), Some(sc)) = (cube::<B, R, 4>(x), dense::<B, R, 3>(cos), dense::<B, R, 3>(sin)) {
            return rotary::rotary(&xc, &cc, &sc, backward).map(launched);
        }
    });
    let _ = (x, cos, sin, backward);
    None
}

/// The gradients of a norm's scale and (LayerNorm, with `mean`) bias from the forward's saved
/// statistics, in f32 `[width]`: RMSNorm's `sum_rows dy * round(x r)`, LayerNorm's
/// `sum_rows dy * (x - mean) r` and `sum_rows dy` ([`norms`]: per-chunk column sums, then one
/// small reduction over the chunks).
pub fn norm_affine_grads<B: Backend>(
    x: &Tensor<B, 2>,
    mean: Option<&Tensor<B, 1>>,
    rstd: &Tensor<B, 1>,
    grad: &Tensor<B, 2>,
) -> Option<(Tensor<B, 1>, Option<Tensor<B, 1>>)> {
    each_runtime!(R => {
        if let (Some(xc), Some(rc), Some(gc)) = (dense::<B, R, 2>(x), dense::<B, R, 1>(rstd), dense::<B, R, 2>(grad)) {
            let mc = dense_opt::<B, R, 1>(mean)?;
            let (pw, pb) = norms::norm_affine_grads(&xc, mc.as_ref(), &rc, &gc)?;
            let total = |p: burn_cubecl::tensor::CubeTensor<R>| -> Tensor<B, 1> {
                let p: Tensor<B, 2> = launched(p);
                let width = p.dims()[1];
                p.sum_dim(0).reshape([width])
            };
            return Some((total(pw), pb.map(total)));
        }
    });
    let _ = (x, mean, rstd, grad);
    None
}

/// `t` laid out contiguously (a copy only when it is not), on a CubeCL backend while
/// [`fused_kernels`] is on. Attention's products need it: the text model's values arrive as the
/// `[B, L, H, D]` projection seen as `[B, H, L, D]`, whose batch cuBLASLt cannot stride in one
/// step, so burn's own (slower) matmul took them.
pub fn contiguous<B: Backend, const D: usize>(t: &Tensor<B, D>) -> Option<Tensor<B, D>> {
    each_runtime!(R => {
        if let Some(c) = dense::<B, R, D>(t) {
            return Some(from_cube(c));
        }
    });
    let _ = t;
    None
}
