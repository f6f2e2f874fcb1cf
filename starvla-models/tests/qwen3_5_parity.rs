//! Qwen3.5 against transformers (fixtures/qwen3_5/make_fixtures.py): input ids, pixel values,
//! positions, image features, every hidden state, logits and greedy tokens of two tiny random
//! checkpoints (a bf16 file; a sharded f32 one with an `mtp.*` tensor), hybrid decoders of Gated
//! DeltaNet and gated attention layers, a 100-token prompt (two chunks of the delta rule) beside
//! a left-padded one. Generation runs the recurrent delta rule from the cached states.

use std::path::{Path, PathBuf};

use starvla_models::qwen3_vl::config::Family;

use crate::qwen2_5_vl_parity::{check_backbone_encode, check_family_model};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/qwen3_5")
}

#[test]
fn model_a_bf16_file_shared_key_heads() {
    check_family_model(&fixtures(), "a", Family::Qwen3_5);
}

#[test]
fn model_b_sharded_with_mtp_tensors_tied() {
    check_family_model(&fixtures(), "b", Family::Qwen3_5);
}

/// The StarVLA backbone on a Qwen3.5 snapshot: every layer's states and the named positions.
#[test]
fn backbone_encode_on_qwen3_5() {
    check_backbone_encode(&fixtures().join("model_a"));
}
