//! The T5 encoder (Cosmos-Predict2's text encoder) against transformers
//! (fixtures/t5/make_fixtures.py): the tokenizer's ids, padded and truncated; every hidden state
//! and `last_hidden_state` of two tiny random checkpoints (relu with few buckets, f32 single
//! file; gated-gelu, bf16 shards); the relative-position buckets over -300..300.

use std::path::{Path, PathBuf};

use burn::backend::NdArray;
use starvla_models::qwen3_vl::Precision;
use starvla_models::t5::{T5EncoderModel, T5Tokenizer, relative_position_bucket};

use crate::qwen3_vl_parity::{Ref, rel_err, to_vec};

type B = NdArray<f32>;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/t5")
}

fn texts() -> Vec<String> {
    let text = std::fs::read_to_string(fixtures().join("texts.json")).expect("run fixtures/t5/make_fixtures.py");
    serde_json::from_str(&text).expect("texts.json")
}

#[test]
fn relative_position_buckets_match_transformers() {
    let r = Ref::open_at(&fixtures().join("buckets.safetensors"));
    for (buckets, max_distance) in [(32, 128), (8, 12), (16, 40), (6, 7)] {
        for bidirectional in [true, false] {
            let (want, _) = r.i64(&format!("{buckets}_{max_distance}_{}", bidirectional as u8));
            let ours: Vec<i64> = (-300..=300).map(|p| relative_position_bucket(p, bidirectional, buckets, max_distance) as i64).collect();
            assert_eq!(ours, want, "buckets {buckets}, max_distance {max_distance}, bidirectional {bidirectional}");
        }
    }
}

fn check(name: &str) {
    let device = Default::default();
    let model = T5EncoderModel::<B>::from_dir(&fixtures().join(name), Precision::F32, &device).expect("snapshot loads");
    let tokenizer = T5Tokenizer::from_dir(&fixtures().join("tokenizer")).unwrap();
    let r = Ref::open_at(&fixtures().join(name).join("reference.safetensors"));
    let texts = texts();
    let texts: Vec<&str> = texts.iter().map(String::as_str).collect();
    for (tag, max_length, pad_to_max) in [("longest", None, false), ("truncated", Some(24), true)] {
        let tokens = tokenizer.encode(&texts, max_length, pad_to_max).unwrap();
        let (ids, shape) = r.i64(&format!("{tag}.input_ids"));
        assert_eq!(tokens.ids.iter().flatten().map(|&i| i as i64).collect::<Vec<_>>(), ids, "{name} {tag}: input ids");
        let (mask, _) = r.i64(&format!("{tag}.attention_mask"));
        assert_eq!(tokens.mask.iter().flatten().map(|&m| m as i64).collect::<Vec<_>>(), mask, "{name} {tag}: attention mask");
        let (input_ids, attention_mask) = tokens.tensors::<B>(&device);
        let out = model.forward(input_ids, Some(&attention_mask)).unwrap();
        let h = model.hidden_size();
        assert_eq!(out.last_hidden_state.dims(), [shape[0], shape[1], h]);
        // transformers' last hidden state entry is the normed output; the others are the
        // embeddings and each block's output.
        let n = out.block_outputs.len();
        for (i, ours) in out.block_outputs.iter().enumerate().take(n - 1) {
            let (want, _) = r.f32(&format!("{tag}.hidden_states.{i}"));
            let err = rel_err(&to_vec(ours.clone()), &want, &mask, h);
            eprintln!("{name} {tag}: hidden state {i} relative error {err:.2e}");
            assert!(err < 1e-4, "{name} {tag}: hidden state {i} relative error {err}");
        }
        let (want, _) = r.f32(&format!("{tag}.last_hidden_state"));
        let err = rel_err(&to_vec(out.last_hidden_state), &want, &mask, h);
        eprintln!("{name} {tag}: last hidden state relative error {err:.2e}");
        assert!(err < 1e-4, "{name} {tag}: last hidden state relative error {err}");
    }
}

#[test]
fn relu_encoder_matches_transformers() {
    check("model_relu");
}

#[test]
fn gated_gelu_encoder_from_bf16_shards_matches_transformers() {
    check("model_gated");
}

#[test]
fn bad_configs_are_refused_by_key() {
    use starvla_models::t5::T5Config;
    let err = T5Config::from_json(r#"{"feed_forward_proj": "gated-mish"}"#, "config.json").unwrap_err().to_string();
    assert!(err.contains("feed_forward_proj") && err.contains("config.json"), "{err}");
    let err = T5Config::from_json(r#"{"model_type": "bert"}"#, "config.json").unwrap_err().to_string();
    assert!(err.contains("model_type"), "{err}");
    let err = T5Config::from_json(r#"{"relative_attention_num_buckets": 32, "relative_attention_max_distance": 4}"#, "c.json").unwrap_err().to_string();
    assert!(err.contains("relative_attention_max_distance"), "{err}");
    let cfg = T5Config::from_json("{}", "config.json").unwrap();
    assert_eq!((cfg.d_model, cfg.num_layers, cfg.feed_forward_proj.as_str()), (512, 6, "relu"));
}
