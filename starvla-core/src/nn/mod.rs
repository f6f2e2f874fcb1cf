//! Tensor modules shared by every model, each faithful to its HF/diffusers counterpart
//! (parameter names included) and tested against values PyTorch computes
//! (`fixtures/nn_modules.py`).

pub mod activation;
pub mod attention;
pub mod attention_grad;
pub mod fused;
pub mod layer_norm;
pub mod lora;
pub mod mlp;
pub mod rms_norm;
pub mod rotary;
pub mod timestep;

pub use activation::{gelu_tanh, silu_mul};

use burn::tensor::{DType, Tensor, backend::Backend};

/// `x` in `dtype` (no cast node when it already is): a module casts what it is given to its
/// parameters' dtype, as PyTorch's autocast does at each product, so a bf16 head reads f32
/// actions and times, and an f32 head bf16 states.
pub fn in_dtype<B: Backend, const D: usize>(x: Tensor<B, D>, dtype: DType) -> Tensor<B, D> {
    if x.dtype() == dtype { x } else { x.cast(dtype) }
}
pub use attention::{AttentionMask, attention, attention_masked, repeat_kv};
pub use layer_norm::{LayerNorm, LayerNormConfig};
pub use lora::{LoraAdapter, LoraLinear, attach_lora, is_lora_param, lora_target_matches, merge_lora, unmerge_lora};
pub use mlp::{SwiGluMlp, SwiGluMlpConfig};
pub use rms_norm::{RmsNorm, RmsNormConfig};
pub use rotary::{MropeLayout, RotaryEmbedding, RotaryEmbeddingConfig, apply_partial_rotary, apply_rotary, apply_rotary_f32, rotate_half};
pub use timestep::{TimestepEmbedding, TimestepEmbeddingConfig, Timesteps, timestep_embedding};
