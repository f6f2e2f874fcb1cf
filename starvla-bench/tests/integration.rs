//! The integration tests of this crate, one module per concern, built as one test binary:
//! one link and one instantiation of the generic model code instead of one per file, which
//! is most of what a clean `cargo test --release --workspace` spends. Run one module with
//! `cargo test --release -p starvla-bench --test integration <module>::`.

mod table;
mod tiny_cpu;
