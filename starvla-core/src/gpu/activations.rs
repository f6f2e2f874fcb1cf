//! The MLP activations in one elementwise kernel each way, computed in f32 and rounded once as
//! PyTorch's kernels do: tanh-GELU (burn's `gelu_approximate` is 6 kernels, each rounding to the
//! tensor's dtype) and SwiGLU's `silu(gate) * up` (3 kernels).

use burn::tensor::DType;
use burn_cubecl::CubeRuntime;
use burn_cubecl::cubecl;
use burn_cubecl::cubecl::prelude::*;
use burn_cubecl::tensor::CubeTensor;

use super::launch::{arr, by_dtype, empty};

/// `sqrt(2 / pi)` and the cubic coefficient of the tanh approximation.
const BETA: f32 = 0.797_884_6;
const KAPPA: f32 = 0.044715;

#[cube(launch_unchecked)]
fn gelu_tanh_kernel<G: Float>(input: &Array<G>, output: &mut Array<G>) {
    let i = ABSOLUTE_POS;
    if i < input.len() {
        let x = f32::cast_from(input[i]);
        let inner = BETA * (x + KAPPA * x * x * x);
        output[i] = G::cast_from(0.5 * x * (1.0 + f32::tanh(inner)));
    }
}

#[cube(launch_unchecked)]
fn gelu_tanh_backward_kernel<G: Float>(input: &Array<G>, grad_out: &Array<G>, grad_in: &mut Array<G>) {
    let i = ABSOLUTE_POS;
    if i < input.len() {
        let x = f32::cast_from(input[i]);
        let t = f32::tanh(BETA * (x + KAPPA * x * x * x));
        let d = 0.5 * (1.0 + t) + 0.5 * x * (1.0 - t * t) * BETA * (1.0 + 3.0 * KAPPA * x * x);
        grad_in[i] = G::cast_from(f32::cast_from(grad_out[i]) * d);
    }
}

#[cube(launch_unchecked)]
fn silu_mul_kernel<G: Float>(gate: &Array<G>, up: &Array<G>, output: &mut Array<G>) {
    let i = ABSOLUTE_POS;
    if i < gate.len() {
        let g = f32::cast_from(gate[i]);
        // silu rounded to the dtype before the product, as `silu(gate) * up` is in PyTorch.
        let s = f32::cast_from(G::cast_from(g / (1.0 + f32::exp(-g))));
        output[i] = G::cast_from(s * f32::cast_from(up[i]));
    }
}

#[cube(launch_unchecked)]
fn silu_mul_backward_kernel<G: Float>(gate: &Array<G>, up: &Array<G>, grad_out: &Array<G>, grad_gate: &mut Array<G>, grad_up: &mut Array<G>) {
    let i = ABSOLUTE_POS;
    if i < gate.len() {
        let g = f32::cast_from(gate[i]);
        let dy = f32::cast_from(grad_out[i]);
        let sig = 1.0 / (1.0 + f32::exp(-g));
        let s = f32::cast_from(G::cast_from(g * sig));
        grad_up[i] = G::cast_from(dy * s);
        grad_gate[i] = G::cast_from(dy * f32::cast_from(up[i]) * sig * (1.0 + g * (1.0 - sig)));
    }
}

/// Contiguous float tensors of one shape and dtype: their length.
fn same_layout<R: CubeRuntime>(tensors: &[&CubeTensor<R>]) -> Option<usize> {
    let first = tensors.first()?;
    let float = matches!(first.dtype, DType::F32 | DType::BF16 | DType::F16);
    let fits = |t: &&CubeTensor<R>| t.is_contiguous() && t.dtype == first.dtype && t.meta.shape() == first.meta.shape();
    (float && tensors.iter().all(fits)).then(|| first.meta.num_elements())
}

fn elementwise_count<R: CubeRuntime>(t: &CubeTensor<R>, n: usize) -> (CubeCount, CubeDim) {
    let dim = CubeDim::new_1d(256);
    (cubecl::calculate_cube_count_elemwise(&t.client, n.max(1), dim), dim)
}

/// `gelu(x, approximate="tanh")`, `x`'s shape and dtype. `None`: not contiguous or not a float.
pub fn gelu_tanh<R: CubeRuntime>(x: &CubeTensor<R>) -> Option<CubeTensor<R>> {
    let n = same_layout(&[x])?;
    let out = empty(x, &x.meta.shape().to_vec(), x.dtype);
    let (count, dim) = elementwise_count(x, n);
    macro_rules! go {
        ($g:ty) => {
            unsafe { gelu_tanh_kernel::launch_unchecked::<$g, R>(&x.client, count, dim, arr(x), arr(&out)) }
        };
    }
    by_dtype!(x.dtype, go);
    Some(out)
}

/// The gradient of [`gelu_tanh`] at `x` times `grad`.
pub fn gelu_tanh_backward<R: CubeRuntime>(x: &CubeTensor<R>, grad: &CubeTensor<R>) -> Option<CubeTensor<R>> {
    let n = same_layout(&[x, grad])?;
    let out = empty(x, &x.meta.shape().to_vec(), x.dtype);
    let (count, dim) = elementwise_count(x, n);
    macro_rules! go {
        ($g:ty) => {
            unsafe { gelu_tanh_backward_kernel::launch_unchecked::<$g, R>(&x.client, count, dim, arr(x), arr(grad), arr(&out)) }
        };
    }
    by_dtype!(x.dtype, go);
    Some(out)
}

/// `silu(gate) * up`, same shape and dtype.
pub fn silu_mul<R: CubeRuntime>(gate: &CubeTensor<R>, up: &CubeTensor<R>) -> Option<CubeTensor<R>> {
    let n = same_layout(&[gate, up])?;
    let out = empty(gate, &gate.meta.shape().to_vec(), gate.dtype);
    let (count, dim) = elementwise_count(gate, n);
    macro_rules! go {
        ($g:ty) => {
            unsafe { silu_mul_kernel::launch_unchecked::<$g, R>(&gate.client, count, dim, arr(gate), arr(up), arr(&out)) }
        };
    }
    by_dtype!(gate.dtype, go);
    Some(out)
}

/// The gradients of [`silu_mul`] with respect to `gate` and `up`, from the output's `grad`.
pub fn silu_mul_backward<R: CubeRuntime>(gate: &CubeTensor<R>, up: &CubeTensor<R>, grad: &CubeTensor<R>) -> Option<(CubeTensor<R>, CubeTensor<R>)> {
    let n = same_layout(&[gate, up, grad])?;
    let shape = gate.meta.shape().to_vec();
    let (grad_gate, grad_up) = (empty(gate, &shape, gate.dtype), empty(gate, &shape, gate.dtype));
    let (count, dim) = elementwise_count(gate, n);
    macro_rules! go {
        ($g:ty) => {
            unsafe {
                silu_mul_backward_kernel::launch_unchecked::<$g, R>(&gate.client, count, dim, arr(gate), arr(up), arr(grad), arr(&grad_gate), arr(&grad_up))
            }
        };
    }
    by_dtype!(gate.dtype, go);
    Some((grad_gate, grad_up))
}
