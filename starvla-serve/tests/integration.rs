//! The integration tests of this crate, one module per concern, built as one test binary:
//! one link and one instantiation of the generic model code instead of one per file, which
//! is most of what a clean `cargo test --release --workspace` spends. Run one module with
//! `cargo test --release -p starvla-serve --test integration <module>::`.

mod common;
mod fuzz_replay;
mod libero_episode;
mod python_clients;
mod server;
