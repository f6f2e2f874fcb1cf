//! Action heads behind starvla-core's `ActionHead` trait, and [`AnyHead`], the one type the
//! frameworks hold (FAST answers through the backbone's language-model head). Each head is built
//! from the shared keys of `framework.action_model` and its own section of them
//! ([`starvla_core::config::HeadConfig`]) plus the sizes of the backbone it reads.

pub mod any;
pub mod fast;
pub mod flow;
pub mod gather;
pub mod gr00t;
pub mod oft;
pub mod pi;

pub use any::AnyHead;
pub use flow::{FlowMatchingHead, FlowMatchingHeadConfig};
pub use gr00t::gr00t_head_config;
pub use oft::{OftHead, OftHeadConfig};
pub use pi::{PiVariant, pi_head_config};
