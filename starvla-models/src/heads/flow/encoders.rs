//! The small networks around the DiT, as GR00T N1.5 / StarVLA name them: the action encoder
//! (`layer1`..`layer3` with the sinusoidal timestep), and the two-layer ReLU `MLP` used as state
//! encoder and action decoder.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Tensor, TensorData, activation::relu, activation::silu, backend::Backend};
use starvla_core::nn::in_dtype;

/// GR00T's `SinusoidalPositionalEncoding`: `timesteps` `[B, T]` -> `[B, T, dim]` as
/// `[sin(t * f_i) | cos(t * f_i)]`, `f_i = exp(-i * ln(10000) / (dim / 2))`.
pub fn sinusoidal_encoding<B: Backend>(timesteps: Tensor<B, 2>, dim: usize) -> Tensor<B, 3> {
    let [b, t] = timesteps.dims();
    let half = dim / 2;
    // f32 in the order torch computes it: arange * (ln(10000) / half), negated, then exp.
    let step = 10000f32.ln() / half as f32;
    let freqs: Vec<f32> = (0..half).map(|i| (-(i as f32) * step).exp()).collect();
    let freqs = Tensor::<B, 1>::from_data(TensorData::new(freqs, [half]), &timesteps.device());
    let args = timesteps.reshape([b, t, 1]) * freqs.reshape([1, 1, half]);
    Tensor::cat(vec![args.clone().sin(), args.cos()], 2)
}

/// Config of [`ActionEncoder`].
#[derive(Config, Debug)]
pub struct ActionEncoderConfig {
    pub action_dim: usize,
    pub hidden_size: usize,
}

impl ActionEncoderConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> ActionEncoder<B> {
        let w = self.hidden_size;
        ActionEncoder {
            layer1: LinearConfig::new(self.action_dim, w).init(device),
            layer2: LinearConfig::new(2 * w, w).init(device),
            layer3: LinearConfig::new(w, w).init(device),
        }
    }
}

/// `layer3(swish(layer2([layer1(a) | sinusoid(t)])))`.
#[derive(Module, Debug)]
pub struct ActionEncoder<B: Backend> {
    pub layer1: Linear<B>,
    pub layer2: Linear<B>,
    pub layer3: Linear<B>,
}

impl<B: Backend> ActionEncoder<B> {
    /// `actions` `[B, T, D]`, `timesteps` `[B, T]` (buckets, per token so that real-time chunking
    /// can give the executed prefix its own time) -> `[B, T, W]`, in the parameters' dtype. The
    /// sinusoid is computed from the times as given (f32: a bucket near 1000 needs it).
    pub fn forward(&self, actions: Tensor<B, 3>, timesteps: Tensor<B, 2>) -> Tensor<B, 3> {
        let dtype = self.layer1.weight.val().dtype();
        let a = self.layer1.forward(in_dtype(actions, dtype));
        let w = a.dims()[2];
        let tau = in_dtype(sinusoidal_encoding(timesteps, w), dtype);
        let x = silu(self.layer2.forward(Tensor::cat(vec![a, tau], 2)));
        self.layer3.forward(x)
    }
}

/// Config of [`Mlp`].
#[derive(Config, Debug)]
pub struct MlpConfig {
    pub input_dim: usize,
    pub hidden_dim: usize,
    pub output_dim: usize,
}

impl MlpConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> Mlp<B> {
        Mlp {
            layer1: LinearConfig::new(self.input_dim, self.hidden_dim).init(device),
            layer2: LinearConfig::new(self.hidden_dim, self.output_dim).init(device),
        }
    }
}

/// GR00T's `MLP`: `layer2(relu(layer1(x)))`.
#[derive(Module, Debug)]
pub struct Mlp<B: Backend> {
    pub layer1: Linear<B>,
    pub layer2: Linear<B>,
}

impl<B: Backend> Mlp<B> {
    /// `[..., input_dim]` (any float dtype; computed in the parameters') -> `[..., output_dim]`.
    pub fn forward<const D: usize>(&self, x: Tensor<B, D>) -> Tensor<B, D> {
        let x = in_dtype(x, self.layer1.weight.val().dtype());
        self.layer2.forward(relu(self.layer1.forward(x)))
    }
}
