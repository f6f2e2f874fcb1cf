//! Action heads behind starvla-core's `ActionHead` trait (FAST: a framework of its own, since its
//! head is the VLM's language-model head).

pub mod fast;
pub mod gather;
pub mod oft;

pub use oft::{OftHead, OftHeadConfig};
