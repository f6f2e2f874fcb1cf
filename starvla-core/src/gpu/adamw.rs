//! One fused kernel per parameter for `torch.optim.AdamW` with f32 moments and an f32 master copy
//! (the update of `starvla-train`'s optimizer). As burn tensor ops the update is ~16 kernels per
//! parameter, each a full pass over it; on Qwen3-VL-4B that is ~850 GB of memory traffic a step
//! against ~125 GB for one pass. The global-norm clipping factor is read from the device, so a
//! step needs no host synchronisation; a non-finite factor (a NaN or infinite gradient norm)
//! leaves parameter, moments and master untouched, and the trainer reports it.

use burn_cubecl::CubeRuntime;
use burn_cubecl::cubecl;
use burn_cubecl::cubecl::prelude::*;
use burn_cubecl::tensor::CubeTensor;

use super::launch::arr;

/// Host-side numbers of one AdamW step.
#[derive(Debug, Clone, Copy)]
pub struct AdamWScalars {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    /// `1 - lr * weight_decay`.
    pub decay: f32,
    /// `1 - beta1^t`.
    pub bias_correction1: f32,
    /// `sqrt(1 - beta2^t)`.
    pub bias_correction2_sqrt: f32,
}

#[cube(launch_unchecked)]
fn adamw_master_kernel<G: Float>(
    grad: &Array<G>,
    clip: &Array<f32>,
    m: &mut Array<f32>,
    v: &mut Array<f32>,
    master: &mut Array<f32>,
    param_out: &mut Array<G>,
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    decay: f32,
    bc1: f32,
    bc2_sqrt: f32,
) {
    let i = ABSOLUTE_POS;
    if i < grad.len() {
        let c = clip[0];
        let mut p = master[i];
        // A non-finite clipping factor comes from a non-finite gradient norm: skip the step.
        // (`c <= 1e30`, not `c < f32::INFINITY`: CubeCL writes infinity as `inf`, which NVRTC rejects.)
        if c == c && c <= 1.0e30 {
            let g = f32::cast_from(grad[i]) * c;
            let mi = m[i] * beta1 + g * (1.0 - beta1);
            let vi = v[i] * beta2 + g * g * (1.0 - beta2);
            m[i] = mi;
            v[i] = vi;
            let denom = f32::sqrt(vi) / bc2_sqrt + eps;
            p = p * decay - (mi / denom) * (lr / bc1);
            master[i] = p;
        }
        param_out[i] = G::cast_from(p);
    }
}

#[cube(launch_unchecked)]
fn adamw_kernel(
    grad: &Array<f32>,
    clip: &Array<f32>,
    m: &mut Array<f32>,
    v: &mut Array<f32>,
    param_in: &Array<f32>,
    param_out: &mut Array<f32>,
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    decay: f32,
    bc1: f32,
    bc2_sqrt: f32,
) {
    let i = ABSOLUTE_POS;
    if i < grad.len() {
        let c = clip[0];
        let mut p = param_in[i];
        // (`c <= 1e30`, not `c < f32::INFINITY`: CubeCL writes infinity as `inf`, which NVRTC rejects.)
        if c == c && c <= 1.0e30 {
            let g = grad[i] * c;
            let mi = m[i] * beta1 + g * (1.0 - beta1);
            let vi = v[i] * beta2 + g * g * (1.0 - beta2);
            m[i] = mi;
            v[i] = vi;
            let denom = f32::sqrt(vi) / bc2_sqrt + eps;
            p = p * decay - (mi / denom) * (lr / bc1);
        }
        param_out[i] = p;
    }
}

fn contiguous_len<R: CubeRuntime>(t: &CubeTensor<R>) -> Option<usize> {
    t.is_contiguous().then(|| t.meta.num_elements())
}

/// One AdamW step: `m`, `v` and (when given) `master` are updated in place, the new parameter
/// is written into `param_out` (same dtype as `grad`). Without a master the parameter is f32 and
/// `param_in` holds its current value. All are contiguous 1-D buffers of one length; `clip`
/// holds one f32, the clipping factor. Returns `false` (nothing launched) for layouts it does not
/// take.
#[allow(clippy::too_many_arguments)]
pub fn adamw_step<R: CubeRuntime>(
    grad: &CubeTensor<R>,
    clip: &CubeTensor<R>,
    m: &CubeTensor<R>,
    v: &CubeTensor<R>,
    master: Option<&CubeTensor<R>>,
    param_in: &CubeTensor<R>,
    param_out: &CubeTensor<R>,
    s: AdamWScalars,
) -> bool {
    use burn::tensor::DType;
    let Some(n) = contiguous_len(grad) else { return false };
    let same = |t: &CubeTensor<R>| contiguous_len(t) == Some(n);
    if !(same(m) && same(v) && same(param_in) && same(param_out) && master.is_none_or(same) && clip.meta.num_elements() == 1) {
        return false;
    }
    let f32s = [m.dtype, v.dtype, clip.dtype].iter().all(|d| *d == DType::F32);
    if !f32s || param_out.dtype != grad.dtype || param_in.dtype != grad.dtype {
        return false;
    }
    if n == 0 {
        return true;
    }
    let client = &grad.client;
    let dim = CubeDim::new_1d(256);
    let count = cubecl::calculate_cube_count_elemwise(client, n, dim);
    macro_rules! with_master {
        ($g:ty, $master:expr) => {
            unsafe {
                adamw_master_kernel::launch_unchecked::<$g, R>(
                    client,
                    count,
                    dim,
                    arr(grad),
                    arr(clip),
                    arr(m),
                    arr(v),
                    arr($master),
                    arr(param_out),
                    s.lr,
                    s.beta1,
                    s.beta2,
                    s.eps,
                    s.decay,
                    s.bias_correction1,
                    s.bias_correction2_sqrt,
                )
            }
        };
    }
    match (master, grad.dtype) {
        (Some(ma), _) if ma.dtype != DType::F32 => return false,
        (Some(ma), DType::BF16) => with_master!(half::bf16, ma),
        (Some(ma), DType::F16) => with_master!(half::f16, ma),
        (Some(ma), DType::F32) => with_master!(f32, ma),
        (None, DType::F32) => unsafe {
            adamw_kernel::launch_unchecked::<R>(
                client,
                count,
                dim,
                arr(grad),
                arr(clip),
                arr(m),
                arr(v),
                arr(param_in),
                arr(param_out),
                s.lr,
                s.beta1,
                s.beta2,
                s.eps,
                s.decay,
                s.bias_correction1,
                s.bias_correction2_sqrt,
            )
        },
        _ => return false,
    }
    true
}
