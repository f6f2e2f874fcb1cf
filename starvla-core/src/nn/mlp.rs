//! The SwiGLU MLP of Llama/Qwen: `down_proj(silu(gate_proj(x)) * up_proj(x))`, HF names.

use burn::config::Config;
use burn::module::Module;
use burn::nn::LinearConfig;

use super::lora::LoraLinear;
use burn::tensor::{Tensor, backend::Backend};

use super::activation::silu_mul;

/// Config of [`SwiGluMlp`].
#[derive(Config, Debug)]
pub struct SwiGluMlpConfig {
    pub hidden_size: usize,
    pub intermediate_size: usize,
    /// Qwen and Llama MLPs have no biases.
    #[config(default = false)]
    pub bias: bool,
}

impl SwiGluMlpConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> SwiGluMlp<B> {
        let lin = |i, o| -> LoraLinear<B> { LinearConfig::new(i, o).with_bias(self.bias).init(device).into() };
        SwiGluMlp {
            gate_proj: lin(self.hidden_size, self.intermediate_size),
            up_proj: lin(self.hidden_size, self.intermediate_size),
            down_proj: lin(self.intermediate_size, self.hidden_size),
        }
    }
}

/// Gated MLP with SiLU.
#[derive(Module, Debug)]
pub struct SwiGluMlp<B: Backend> {
    pub gate_proj: LoraLinear<B>,
    pub up_proj: LoraLinear<B>,
    pub down_proj: LoraLinear<B>,
}

impl<B: Backend> SwiGluMlp<B> {
    /// `[..., hidden]` -> `[..., hidden]`.
    pub fn forward<const D: usize>(&self, x: Tensor<B, D>) -> Tensor<B, D> {
        let gate = self.gate_proj.forward(x.clone());
        self.down_proj.forward(silu_mul(gate, self.up_proj.forward(x)))
    }
}
