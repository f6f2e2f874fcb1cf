//! Activations under the names PyTorch models use.

use burn::tensor::{Tensor, activation, backend::Backend};

/// GELU with the tanh approximation: PyTorch's `gelu(x, approximate="tanh")`, HF's
/// `gelu_pytorch_tanh`, diffusers' `GELU(approximate="tanh")`.
/// One kernel on the GPU backends (`fused`, computed in f32 as PyTorch's); burn's
/// `gelu_approximate` elsewhere.
pub fn gelu_tanh<B: Backend, const D: usize>(x: Tensor<B, D>) -> Tensor<B, D> {
    super::fused::gelu_tanh(x).unwrap_or_else(activation::gelu_approximate)
}

/// `silu(gate) * up`: one kernel on the GPU backends (`fused`), tensor ops elsewhere.
pub fn silu_mul<B: Backend, const D: usize>(gate: Tensor<B, D>, up: Tensor<B, D>) -> Tensor<B, D> {
    match super::fused::silu_mul(gate, up) {
        Ok(y) => y,
        Err((gate, up)) => activation::silu(gate) * up,
    }
}
