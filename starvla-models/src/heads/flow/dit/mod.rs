//! The DiT of the flow-matching action heads (GR00T N1.5's `cross_attention_dit.py`, which StarVLA
//! copies), assembled from diffusers' primitives. Parameter paths are those of the PyTorch modules
//! (`transformer_blocks.0.attn1.to_q.weight`, `ff.net.0.proj.weight`, `proj_out_1.weight`, ...),
//! so a GR00T or StarVLA `state_dict` loads by name; parity with diffusers is tested in
//! `starvla-models/tests/dit_parity.rs` (`fixtures/dit/make_fixtures.py`).

pub mod ada_norm;
pub mod attention;
pub mod block;
pub mod feed_forward;
pub mod model;

pub use ada_norm::{AdaLayerNorm, AdaLayerNormConfig};
pub use attention::{DitAttention, DitAttentionConfig};
pub use block::{DitBlock, DitBlockConfig};
pub use feed_forward::{FeedForward, FeedForwardConfig, FeedForwardLayer, GeluProj};
pub use model::{Dit, DitConfig, DitEncoder, EncoderKv, TimestepEncoder};
