//! # starvla-models
//!
//! Backbones, action heads and the frameworks that compose them, all behind starvla-core's
//! `Backbone` / `ActionHead` / `Framework` traits and built by name from YAML through
//! [`frameworks::registry`].
//!
//! - [`qwen3_vl`]: Qwen3-VL (and Cosmos-Reason2) from HF snapshots, token-for-token with
//!   transformers: vision tower with deepstack, Qwen3 text model with interleaved M-RoPE,
//!   processor, chat template, greedy generation with a KV cache; the same backbone type runs
//!   [`qwen2_5_vl`] (window-attention tower, Qwen2 decoder) and [`qwen3_5`] (hybrid Gated
//!   DeltaNet / gated-attention decoder, the delta rule chunked and recurrent).
//! - [`vit`]: a small real ViT image encoder + byte-level text embedding (the default job's
//!   backbone, and the second backbone every head is tested on).
//! - [`heads`]: action heads: OFT (parallel decoding, L1), GR00T and PI flow matching (DiT,
//!   Euler sampling, real-time chunking), FAST action tokens.
//! - [`frameworks`]: compositions and their registry (`VitOFT`, `VitGR00T`, `VitPI`, `VitPI_v3`,
//!   `QwenOFT`, `QwenFast`, `QwenGR00T`, `QwenPI`, `QwenPI_v3`).
//! - [`policy`]: the one [`policy::Policy`]: a run directory's model with its statistics, raw
//!   examples in, actions in robot units out (the server, the simulator and the trainer's
//!   closed loop all use it).
//!
//! A framework from YAML, asked for an action chunk:
//! ```
//! use burn::backend::NdArray;
//! use starvla_core::{config::TrainConfig, Example, Framework, RgbImage};
//!
//! let cfg = TrainConfig::from_yaml_str(
//!     "framework: {name: VitOFT, vit: {image_size: 16, patch_size: 8, hidden_size: 16, num_layers: 1, \
//!      num_heads: 2, intermediate_size: 32}, action_model: {action_dim: 7, action_horizon: 8}}",
//!     "inline.yaml",
//! )?;
//! let model = starvla_models::frameworks::build::<NdArray<f32>>(&cfg, &Default::default())?;
//! let ex = Example::new(vec![RgbImage::filled(32, 32, [200, 40, 40])], "pick up the red block");
//! assert_eq!(model.predict_action(&[ex])?.dims(), [1, 8, 7]); // normalised [B, T, D]
//! # Ok::<(), starvla_core::Error>(())
//! ```

pub mod backbones;
pub mod cosmos;
pub mod frameworks;
pub mod heads;
pub mod policy;
pub mod qwen2_5_vl;
pub mod qwen3_5;
pub mod qwen3_vl;
pub mod t5;
pub mod vit;
