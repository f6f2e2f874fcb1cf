//! Sinusoidal timestep embeddings as diffusers' `get_timestep_embedding`, `Timesteps` and
//! `TimestepEmbedding` (the flow-matching heads feed `floor(t * 1000)` through them).

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Tensor, TensorData, activation::silu, backend::Backend};

/// diffusers' `get_timestep_embedding`: `timesteps` `[N]` -> `[N, dim]`.
///
/// `exponent_i = -ln(max_period) * i / (dim/2 - downscale_freq_shift)`, `arg = scale * t * e^exponent`,
/// output `[sin | cos]`, or `[cos | sin]` with `flip_sin_to_cos`; an odd `dim` gets a zero column.
pub fn timestep_embedding<B: Backend>(
    timesteps: Tensor<B, 1>,
    dim: usize,
    flip_sin_to_cos: bool,
    downscale_freq_shift: f64,
    scale: f64,
    max_period: f64,
) -> Tensor<B, 2> {
    let n = timesteps.dims()[0];
    let device = timesteps.device();
    let half = dim / 2;
    // f32 in diffusers' order: arange(float32) * -ln(max_period) (f32), / (half - shift), exp;
    // then t * freq, * scale, sin/cos. Every op is correctly rounded except exp: ours (libm) is
    // correctly rounded, torch's CPU exp is MKL's vmsExp(VML_HA), which rounds a few
    // near-halfway frequencies the other way (2 of 128 at 256 channels, shift 1: i = 10 and 52).
    // One ulp of a frequency moves the argument t * f by t * ulp(f), up to 3e-5 at t = 999.
    let freqs: Vec<f32> = (0..half)
        .map(|i| {
            let exponent = -(max_period.ln() as f32) * i as f32;
            (exponent / (half as f32 - downscale_freq_shift as f32)).exp()
        })
        .collect();
    let freqs = Tensor::<B, 1>::from_data(TensorData::new(freqs, [half]), &device);
    let args = timesteps.reshape([n, 1]) * freqs.reshape([1, half]);
    let args = if scale == 1.0 { args } else { args.mul_scalar(scale) };
    let (sin, cos) = (args.clone().sin(), args.cos());
    let mut emb = if flip_sin_to_cos { Tensor::cat(vec![cos, sin], 1) } else { Tensor::cat(vec![sin, cos], 1) };
    if dim % 2 == 1 {
        emb = Tensor::cat(vec![emb, Tensor::zeros([n, 1], &device)], 1);
    }
    emb
}

/// diffusers' `Timesteps` (no parameters).
#[derive(Config, Debug)]
pub struct Timesteps {
    pub num_channels: usize,
    #[config(default = true)]
    pub flip_sin_to_cos: bool,
    #[config(default = 1.0)]
    pub downscale_freq_shift: f64,
    #[config(default = 1.0)]
    pub scale: f64,
}

impl Timesteps {
    /// `[N]` -> `[N, num_channels]`.
    pub fn forward<B: Backend>(&self, timesteps: Tensor<B, 1>) -> Tensor<B, 2> {
        timestep_embedding(timesteps, self.num_channels, self.flip_sin_to_cos, self.downscale_freq_shift, self.scale, 10000.0)
    }
}

/// Config of [`TimestepEmbedding`].
#[derive(Config, Debug)]
pub struct TimestepEmbeddingConfig {
    pub in_channels: usize,
    pub time_embed_dim: usize,
}

impl TimestepEmbeddingConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> TimestepEmbedding<B> {
        TimestepEmbedding {
            linear_1: LinearConfig::new(self.in_channels, self.time_embed_dim).init(device),
            linear_2: LinearConfig::new(self.time_embed_dim, self.time_embed_dim).init(device),
        }
    }
}

/// diffusers' `TimestepEmbedding` with its default SiLU: `linear_2(silu(linear_1(x)))`.
#[derive(Module, Debug)]
pub struct TimestepEmbedding<B: Backend> {
    pub linear_1: Linear<B>,
    pub linear_2: Linear<B>,
}

impl<B: Backend> TimestepEmbedding<B> {
    /// `[N, in_channels]` -> `[N, time_embed_dim]`.
    /// `[N, in_channels]` (any float dtype; computed in the parameters') -> `[N, time_embed_dim]`.
    pub fn forward(&self, x: Tensor<B, 2>) -> Tensor<B, 2> {
        let x = super::in_dtype(x, self.linear_1.weight.val().dtype());
        self.linear_2.forward(silu(self.linear_1.forward(x)))
    }
}
