//! The integration tests of this crate, one module per concern, built as one test binary:
//! one link and one instantiation of the generic model code instead of one per file, which
//! is most of what a clean `cargo test --release --workspace` spends. Run one module with
//! `cargo test --release -p starvla-models --test integration <module>::`.

mod cosmos_parity;
mod dit_parity;
mod fast_tokenizer;
mod flow_head_parity;
mod flow_head_sizes;
mod head_precision;
mod head_sections;
mod param_paths;
mod qwen2_5_vl_parity;
mod qwen3_5_parity;
mod qwen3_vl_parity;
mod qwen_frameworks;
mod qwen_training;
mod recompute;
mod starvla_vlm_cli;
mod t5_parity;
