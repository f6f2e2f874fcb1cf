//! The integration tests of this crate, one module per concern, built as one test binary:
//! one link and one instantiation of the generic model code instead of one per file, which
//! is most of what a clean `cargo test --release --workspace` spends. Run one module with
//! `cargo test --release -p starvla-core --test integration <module>::`.

mod checkpoint;
mod config;
#[cfg(feature = "wgpu")]
mod gpu_kernels;
#[cfg(feature = "wgpu")]
mod gpu_modules;
mod lora;
mod nn_parity;
mod normalize_and_statistics;
