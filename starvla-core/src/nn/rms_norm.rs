//! RMSNorm as HF's Llama/Qwen3 `RMSNorm`: statistics in f32 whatever the input dtype, then the
//! learned scale. The parameter is called `weight`, as in HF checkpoints. Qwen3.5's (and Gemma's)
//! norms scale by `1 + weight` instead, with the weight stored zero-centred
//! ([`RmsNormConfig::unit_offset`]).

use burn::config::Config;
use burn::module::{Module, Param};
use burn::tensor::{DType, Tensor, backend::Backend};

/// Config of [`RmsNorm`].
#[derive(Config, Debug)]
pub struct RmsNormConfig {
    /// Width of the normalised (last) dimension.
    pub hidden_size: usize,
    /// `rms_norm_eps` of HF configs.
    #[config(default = 1e-6)]
    pub eps: f64,
    /// Scale by `1 + weight` (weight initialised at zero), as Qwen3.5's `Qwen3_5RMSNorm`.
    #[config(default = false)]
    pub unit_offset: bool,
}

impl RmsNormConfig {
    /// A norm whose scale starts at one.
    pub fn init<B: Backend>(&self, device: &B::Device) -> RmsNorm<B> {
        let weight = if self.unit_offset { Tensor::zeros([self.hidden_size], device) } else { Tensor::ones([self.hidden_size], device) };
        RmsNorm { weight: Param::from_tensor(weight), eps: self.eps, unit_offset: self.unit_offset }
    }
}

/// `y = weight * x / sqrt(mean(x^2) + eps)` over the last dimension (`1 + weight` with
/// `unit_offset`).
#[derive(Module, Debug)]
pub struct RmsNorm<B: Backend> {
    /// `[hidden_size]`
    pub weight: Param<Tensor<B, 1>>,
    pub eps: f64,
    pub unit_offset: bool,
}

impl<B: Backend> RmsNorm<B> {
    /// The multiplier: `weight`, or `1 + weight` with `unit_offset` (in f32, as HF adds it).
    fn scale(&self) -> Tensor<B, 1> {
        let w = self.weight.val();
        if self.unit_offset {
            let dtype = w.dtype();
            (w.cast(DType::F32) + 1.0).cast(dtype)
        } else {
            w
        }
    }

    /// `x`: `[..., hidden_size]` -> same shape and dtype.
    pub fn forward<const D: usize>(&self, x: Tensor<B, D>) -> Tensor<B, D> {
        let dims = x.dims();
        let width = dims[D - 1];
        let rows = dims.iter().product::<usize>() / width.max(1);
        // One kernel on the GPU backends (`fused`); these tensor ops elsewhere.
        let x = match super::fused::rms_norm(x.reshape([rows, width]), self.scale(), self.eps) {
            Ok(y) => return y.reshape(dims),
            Err((x, _)) => x.reshape(dims),
        };
        let dtype = x.dtype();
        let xf = if dtype == DType::F32 { x } else { x.cast(DType::F32) };
        let variance = xf.clone().powi_scalar(2).mean_dim(D - 1);
        let normed = xf * (variance + self.eps).sqrt().recip();
        let normed = if dtype == DType::F32 { normed } else { normed.cast(dtype) };
        let weight = self.scale();
        let mut shape = [1usize; D];
        shape[D - 1] = weight.dims()[0];
        normed * weight.reshape(shape)
    }
}
