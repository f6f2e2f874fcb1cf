//! A small real vision-language backbone: a ViT over every camera's image patches and a byte-level
//! text embedding, run through one bidirectional transformer.
//!
//! It is what the CPU default job trains from scratch in minutes, and the second backbone that
//! proves every action head runs on any `Backbone`. The sequence is
//! `[cam 0 patches | cam 1 patches | ... | prompt tokens]`, left-padded per batch; images are
//! resized (bilinear) to `image_size` and scaled to `[-1, 1]`.

mod config;
mod model;
mod tokenizer;

pub use config::VitBackboneConfig;
pub use model::{VitBackbone, VitBlock};
pub use tokenizer::ByteTokenizer;
