//! The integration tests of this crate, one module per concern, built as one test binary:
//! one link and one instantiation of the generic model code instead of one per file, which
//! is most of what a clean `cargo test --release --workspace` spends. Run one module with
//! `cargo test --release -p starvla-data --test integration <module>::`.

mod common;
mod corrupt;
mod lerobot_parity;
mod libero_expert;
mod pipeline;
mod stats_sketch;
mod video_codecs;
