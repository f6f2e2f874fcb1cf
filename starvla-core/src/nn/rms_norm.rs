//! RMSNorm as HF's Llama/Qwen3 `RMSNorm`: statistics in f32 whatever the input dtype, then the
//! learned scale. The parameter is called `weight`, as in HF checkpoints.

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
}

impl RmsNormConfig {
    /// A norm whose scale starts at one.
    pub fn init<B: Backend>(&self, device: &B::Device) -> RmsNorm<B> {
        RmsNorm { weight: Param::from_tensor(Tensor::ones([self.hidden_size], device)), eps: self.eps }
    }
}

/// `y = weight * x / sqrt(mean(x^2) + eps)` over the last dimension.
#[derive(Module, Debug)]
pub struct RmsNorm<B: Backend> {
    /// `[hidden_size]`
    pub weight: Param<Tensor<B, 1>>,
    pub eps: f64,
}

impl<B: Backend> RmsNorm<B> {
    /// `x`: `[..., hidden_size]` -> same shape and dtype.
    pub fn forward<const D: usize>(&self, x: Tensor<B, D>) -> Tensor<B, D> {
        let dims = x.dims();
        let width = dims[D - 1];
        let rows = dims.iter().product::<usize>() / width.max(1);
        // One kernel on the GPU backends (`fused`); these tensor ops elsewhere.
        let x = match super::fused::rms_norm(x.reshape([rows, width]), self.weight.val(), self.eps) {
            Ok(y) => return y.reshape(dims),
            Err((x, _)) => x.reshape(dims),
        };
        let dtype = x.dtype();
        let xf = if dtype == DType::F32 { x } else { x.cast(DType::F32) };
        let variance = xf.clone().powi_scalar(2).mean_dim(D - 1);
        let normed = xf * (variance + self.eps).sqrt().recip();
        let normed = if dtype == DType::F32 { normed } else { normed.cast(dtype) };
        let weight = self.weight.val();
        let mut shape = [1usize; D];
        shape[D - 1] = weight.dims()[0];
        normed * weight.reshape(shape)
    }
}
