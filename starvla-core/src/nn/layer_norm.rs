//! LayerNorm with PyTorch's parameter names (`weight`, `bias`) so HF and diffusers checkpoints
//! load by name (burn's own `LayerNorm` calls them `gamma`/`beta`). Statistics in f32.

use burn::config::Config;
use burn::module::{Module, Param};
use burn::tensor::{DType, Tensor, backend::Backend};

/// Config of [`LayerNorm`].
#[derive(Config, Debug)]
pub struct LayerNormConfig {
    pub hidden_size: usize,
    #[config(default = 1e-5)]
    pub eps: f64,
    /// `elementwise_affine` of PyTorch: learn `weight` and `bias`. diffusers' AdaLayerNorm turns
    /// it off and modulates instead.
    #[config(default = true)]
    pub affine: bool,
    /// Learn a bias (with `affine`).
    #[config(default = true)]
    pub bias: bool,
}

impl LayerNormConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> LayerNorm<B> {
        LayerNorm {
            weight: self.affine.then(|| Param::from_tensor(Tensor::ones([self.hidden_size], device))),
            bias: (self.affine && self.bias).then(|| Param::from_tensor(Tensor::zeros([self.hidden_size], device))),
            eps: self.eps,
        }
    }
}

/// `y = (x - mean) / sqrt(var + eps) * weight + bias` over the last dimension (biased variance).
#[derive(Module, Debug)]
pub struct LayerNorm<B: Backend> {
    /// `[hidden_size]`
    pub weight: Option<Param<Tensor<B, 1>>>,
    /// `[hidden_size]`
    pub bias: Option<Param<Tensor<B, 1>>>,
    pub eps: f64,
}

impl<B: Backend> LayerNorm<B> {
    /// `[..., hidden]` -> same shape and dtype. Statistics and the affine map run in f32 and the
    /// result is cast back, as PyTorch's LayerNorm does for bf16 inputs.
    pub fn forward<const D: usize>(&self, x: Tensor<B, D>) -> Tensor<B, D> {
        let x = match self.fused(x) {
            Ok(y) => return y,
            Err(x) => x,
        };
        let dtype = x.dtype();
        let f32_in = dtype == DType::F32;
        let xf = if f32_in { x } else { x.cast(DType::F32) };
        let (var, mean) = xf.clone().var_mean_bias(D - 1);
        let y = (xf - mean) / (var + self.eps).sqrt();
        let shape = |t: Tensor<B, 1>| {
            let mut s = [1usize; D];
            s[D - 1] = t.dims()[0];
            let t = t.reshape(s);
            if f32_in { t } else { t.cast(DType::F32) }
        };
        let y = match &self.weight {
            Some(w) => y * shape(w.val()),
            None => y,
        };
        let y = match &self.bias {
            Some(b) => y + shape(b.val()),
            None => y,
        };
        if f32_in { y } else { y.cast(dtype) }
    }

    /// One kernel on the GPU backends (`fused`), for a norm with weight and bias or neither;
    /// `x` back otherwise.
    fn fused<const D: usize>(&self, x: Tensor<B, D>) -> Result<Tensor<B, D>, Tensor<B, D>> {
        let affine = match (&self.weight, &self.bias) {
            (Some(w), Some(b)) => Some((w.val(), b.val())),
            (None, None) => None,
            _ => return Err(x),
        };
        let dims = x.dims();
        let width = dims[D - 1];
        let rows = dims.iter().product::<usize>() / width.max(1);
        super::fused::layer_norm(x.reshape([rows, width]), affine, self.eps).map(|y| y.reshape(dims)).map_err(|(x, _)| x.reshape(dims))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;

    /// The reduced-precision path (taken for bf16 on a GPU) agrees with the f32 path; exercised
    /// through f64, the other non-f32 float dtype the CPU backend has.
    #[test]
    fn upcast_path_matches_f32_path() {
        type B = NdArray<f32>;
        let device = Default::default();
        let mut norm = LayerNormConfig::new(8).init::<B>(&device);
        norm.weight = Some(Param::from_tensor(Tensor::random([8], burn::tensor::Distribution::Normal(1.0, 0.5), &device)));
        norm.bias = Some(Param::from_tensor(Tensor::random([8], burn::tensor::Distribution::Normal(0.0, 0.5), &device)));
        let x = Tensor::<B, 2>::random([3, 8], burn::tensor::Distribution::Normal(0.0, 2.0), &device);
        let reference: Vec<f32> = norm.forward(x.clone()).into_data().iter::<f32>().collect();
        let ours: Vec<f32> = norm.forward(x.cast(DType::F64)).cast(DType::F32).into_data().iter::<f32>().collect();
        for (a, b) in ours.iter().zip(&reference) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }
}
