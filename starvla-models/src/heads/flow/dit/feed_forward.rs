//! diffusers' `FeedForward` with `activation_fn="gelu-approximate"` (GR00T's DiT) or `"gelu"`
//! (Cosmos' DiT): `net = [GELU(proj), Dropout, Linear, Dropout?]`, kept as a list so the
//! parameters are `net.0.proj.*` and `net.2.*`.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, Linear, LinearConfig};
use burn::tensor::{Tensor, backend::Backend};

use starvla_core::nn::gelu_tanh;

/// Config of [`FeedForward`].
#[derive(Config, Debug)]
pub struct FeedForwardConfig {
    pub dim: usize,
    /// Inner width; diffusers' default is `4 * dim`.
    pub inner_dim: Option<usize>,
    #[config(default = 0.0)]
    pub dropout: f64,
    /// Appends a dropout after the output projection (`net.3`).
    #[config(default = false)]
    pub final_dropout: bool,
    #[config(default = true)]
    pub bias: bool,
    /// The tanh approximation of GELU (`gelu-approximate`); `false`: the exact erf GELU (`gelu`).
    #[config(default = true)]
    pub approximate: bool,
}

impl FeedForwardConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> FeedForward<B> {
        let inner = self.inner_dim.unwrap_or(4 * self.dim);
        let mut net = vec![
            FeedForwardLayer::Gelu(GeluProj { proj: LinearConfig::new(self.dim, inner).with_bias(self.bias).init(device), approximate: self.approximate }),
            FeedForwardLayer::Dropout(DropoutConfig::new(self.dropout).init()),
            FeedForwardLayer::Linear(LinearConfig::new(inner, self.dim).with_bias(self.bias).init(device)),
        ];
        if self.final_dropout {
            net.push(FeedForwardLayer::Dropout(DropoutConfig::new(self.dropout).init()));
        }
        FeedForward { net }
    }
}

/// diffusers' `GELU` module: `gelu(proj(x))`, tanh-approximated or exact.
#[derive(Module, Debug)]
pub struct GeluProj<B: Backend> {
    pub proj: Linear<B>,
    pub approximate: bool,
}

/// One entry of [`FeedForward::net`] (enum variants add no component to parameter paths).
#[derive(Module, Debug)]
pub enum FeedForwardLayer<B: Backend> {
    Gelu(GeluProj<B>),
    Dropout(Dropout),
    Linear(Linear<B>),
}

/// The DiT block's MLP.
#[derive(Module, Debug)]
pub struct FeedForward<B: Backend> {
    pub net: Vec<FeedForwardLayer<B>>,
}

impl<B: Backend> FeedForward<B> {
    /// `[B, T, D]` -> `[B, T, D]`.
    pub fn forward(&self, mut x: Tensor<B, 3>) -> Tensor<B, 3> {
        for layer in &self.net {
            x = match layer {
                FeedForwardLayer::Gelu(g) if g.approximate => gelu_tanh(g.proj.forward(x)),
                FeedForwardLayer::Gelu(g) => burn::tensor::activation::gelu(g.proj.forward(x)),
                FeedForwardLayer::Dropout(d) => d.forward(x),
                FeedForwardLayer::Linear(l) => l.forward(x),
            };
        }
        x
    }
}
