//! # starvla-core
//!
//! The contracts every StarVLA crate shares, written once:
//!
//! - [`example`]: the raw I/O unit ([`Example`]): camera images, instruction, optional state and
//!   action chunk, robot tag. Training and inference take the same type.
//! - [`framework`], [`backbone`], [`head`]: the outer contract (`forward` -> [`Losses`],
//!   `predict_action` -> normalised actions `[B, T, D]`) and the inner one (a [`Backbone`] turns
//!   raw examples into hidden states, an [`ActionHead`] reads them).
//! - [`registry`]: frameworks, backbones and heads are composed by name from YAML.
//! - [`config`]: typed StarVLA YAML schema with `--a.b value` overrides and unknown-key errors.
//! - [`normalize`] and [`statistics`]: per-key action/state normalisation and StarVLA's
//!   `dataset_statistics.json`.
//! - [`checkpoint`]: the StarVLA run layout, safetensors weights with HF/PyTorch names, full resume
//!   state, atomic writes.
//! - [`resize`]: Pillow's `Image.resize` bit for bit (what StarVLA's loader and HF's Qwen
//!   processor call), shared by the data loader and the image processors.
//! - [`rng`]: SplitMix64, the one host-side generator (mixture draws, flow times, batch hashes).
//! - [`nn`]: HF-compatible tensor modules (RMSNorm, rotate-half RoPE incl. multimodal sections,
//!   attention, GELU-tanh, SwiGLU, sinusoidal timesteps) reused by every model.
//!
//! ```
//! use starvla_core::config::TrainConfig;
//! let cfg = TrainConfig::from_yaml_str("framework: {name: QwenOFT}\nseed: 7\n", "inline.yaml").unwrap();
//! assert_eq!(cfg.seed, 7);
//! ```

pub mod atomic;
pub mod backbone;
pub mod checkpoint;
pub mod config;
pub mod conversation;
pub mod error;
pub mod example;
pub mod framework;
pub mod gpu;
pub mod head;
pub mod nn;
pub mod normalize;
pub mod recompute;
pub mod registry;
pub mod resize;
pub mod rng;
pub mod statistics;
pub mod tensor_io;

pub use backbone::{AllowedTokens, Backbone, BackboneOutput, BackboneRequest};
pub use conversation::Conversation;
pub use error::{Error, Result};
pub use example::{Example, Matrix, RgbImage};
pub use framework::{Framework, Losses};
pub use head::ActionHead;
