//! The Qwen3-VL backbone as StarVLA uses it, against transformers
//! (fixtures/qwen_frameworks/make_fixtures.py): the prompt (CoT template + OFT suffix, chat
//! template, left padding), every hidden state and the placeholder positions; the causal-LM loss of
//! chat conversations; the vocabulary extension; and the config paths that build the frameworks.

use std::path::{Path, PathBuf};

use burn::backend::NdArray;
use starvla_core::config::TrainConfig;
use starvla_core::conversation::{Conversation, Segment};
use starvla_core::framework::IntoScalarF64;
use starvla_core::tensor_io::TensorSource;
use starvla_core::{Backbone, BackboneRequest, Example, RgbImage};
use starvla_models::frameworks::{AnyFramework, BuildContext, build, qwen_backbone};
use starvla_models::qwen3_vl::{Precision, QwenBackbone};

type B = NdArray<f32>;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures")
}

fn meta() -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(root().join("qwen_frameworks/meta.json")).unwrap()).unwrap()
}

fn png(name: &str) -> RgbImage {
    let img = image::open(root().join("qwen3_vl").join(name)).unwrap().to_rgb8();
    RgbImage::new(img.width() as usize, img.height() as usize, img.into_raw()).unwrap()
}

fn model_a() -> QwenBackbone<B> {
    QwenBackbone::from_dir(&root().join("qwen3_vl/model_a"), Precision::F32, &Default::default()).unwrap()
}

fn rel_err(ours: &[f32], reference: &[f32]) -> f64 {
    let (mut num, mut den) = (0f64, 0f64);
    for (a, b) in ours.iter().zip(reference) {
        num += (*a as f64 - *b as f64).powi(2);
        den += (*b as f64).powi(2);
    }
    (num / den).sqrt()
}

#[test]
fn starvla_prompt_ids_hidden_states_and_placeholders_match_transformers() {
    let m = meta();
    let bm = &m["backbone"];
    let backbone = model_a().with_cot_prompt(Some(bm["cot_prompt"].as_str().unwrap().to_string()));
    let examples: Vec<Example> = bm["examples"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            let imgs = e["images"].as_array().unwrap().iter().map(|n| png(n.as_str().unwrap())).collect();
            Example::new(imgs, e["instruction"].as_str().unwrap())
        })
        .collect();
    let horizon = bm["horizon"].as_u64().unwrap() as usize;
    let suffix = format!(" Please predict the next {horizon} robot actions: <action>{}<action>.", "🔍".repeat(horizon));
    let request = BackboneRequest { examples: &examples, prompt_suffixes: vec![suffix; examples.len()], named_tokens: vec!["🔍".into()] };
    // Rendered prompts equal transformers' apply_chat_template.
    let turns = backbone.user_turns(&request).unwrap();
    for (ours, theirs) in turns.iter().zip(bm["texts"].as_array().unwrap()) {
        assert_eq!(ours.1, theirs.as_str().unwrap());
    }
    let r = TensorSource::from_file(&root().join("qwen_frameworks/backbone.safetensors")).unwrap();
    let batch = backbone.prepare_rendered(&turns).unwrap();
    let ids: Vec<i64> = batch.input_ids.iter().flatten().map(|&x| x as i64).collect();
    assert_eq!(ids, r.get("input_ids").unwrap().data.iter::<i64>().collect::<Vec<_>>());
    let out = backbone.encode(&request).unwrap();
    let mask: Vec<i64> = r.get("attention_mask").unwrap().data.iter::<i64>().collect();
    let ours_mask: Vec<i64> = out.attention_mask.clone().into_data().iter::<bool>().map(|b| b as i64).collect();
    assert_eq!(ours_mask, mask, "left padding");
    assert!(mask[0] == 0, "the shorter prompt is left-padded");
    assert_eq!(out.hidden_states.len(), backbone.num_layers() + 1);
    for (i, hs) in out.hidden_states.iter().enumerate() {
        let reference: Vec<f32> = r.get(&format!("hidden.{i}")).unwrap().data.iter::<f32>().collect();
        let h = hs.dims()[2];
        // Padding rows are unspecified in both: compare real tokens only.
        let ours: Vec<f32> = hs.clone().into_data().iter::<f32>().collect();
        let keep = |v: &[f32]| -> Vec<f32> { v.chunks(h).zip(&mask).filter(|(_, m)| **m == 1).flat_map(|(c, _)| c.to_vec()).collect() };
        let err = rel_err(&keep(&ours), &keep(&reference));
        assert!(err < 1e-4, "hidden.{i}: relative error {err}");
    }
    let want: Vec<Vec<usize>> = serde_json::from_value(bm["placeholder_positions"].clone()).unwrap();
    assert_eq!(out.positions("🔍").unwrap(), &want);
}

#[test]
fn lm_loss_of_conversations_matches_transformers() {
    let m = meta();
    let samples: Vec<Conversation> = m["lm_loss"]["samples"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| Conversation {
            images: s["images"].as_array().unwrap().iter().map(|n| png(n.as_str().unwrap())).collect(),
            segments: s["segments"]
                .as_array()
                .unwrap()
                .iter()
                .map(|g| Segment { text: g["text"].as_str().unwrap().to_string(), loss: g["loss"].as_bool().unwrap() })
                .collect(),
        })
        .collect();
    let backbone = model_a();
    let r = TensorSource::from_file(&root().join("qwen_frameworks/lm_loss.safetensors")).unwrap();
    let (batch, labels) = backbone.tokenize_chats(&samples).unwrap();
    let ids: Vec<i64> = batch.input_ids.iter().flatten().map(|&x| x as i64).collect();
    assert_eq!(ids, r.get("input_ids").unwrap().data.iter::<i64>().collect::<Vec<_>>());
    let flat: Vec<i64> = labels.iter().flatten().copied().collect();
    assert_eq!(flat, r.get("labels").unwrap().data.iter::<i64>().collect::<Vec<_>>());
    let loss = backbone.lm_loss(&samples).unwrap().into_scalar_f64();
    let want = m["lm_loss"]["loss"].as_f64().unwrap();
    // The framework-level entry the trainer co-trains with: QwenOFT built from the snapshot.
    let oft = build::<B>(&cfg(""), &Default::default()).unwrap();
    let framework_loss = starvla_core::Framework::vlm_loss(&oft, &samples).unwrap().into_scalar_f64();
    assert!((framework_loss - want).abs() < 1e-4 * want.abs(), "{framework_loss} vs {want}");
    println!("lm_loss: ours {loss:.6}, transformers {want:.6}");
    assert!((loss - want).abs() < 1e-4 * want.abs(), "{loss} vs {want}");
    // A conversation whose placeholders do not match its images is a named error.
    let mut bad = samples[0].clone();
    bad.images.push(png("img_64x96.png"));
    let err = backbone.lm_loss(&[bad]).unwrap_err().to_string();
    assert!(err.contains("conversation 0 has 1 image placeholders for 2 images"), "{err}");
}

#[test]
fn added_tokens_get_new_rows_and_leave_the_old_model_unchanged() {
    let backbone = model_a();
    let examples = vec![Example::new(vec![png("img_128x128.png")], "put the bowl on the plate")];
    let before = backbone.encode(&BackboneRequest::plain(&examples)).unwrap();
    let logits_before = backbone.model.logits(before.last_hidden());
    let old_rows = backbone.model.vocab_rows();
    let names: Vec<String> = (0..5).map(|k| format!("<robot_action_{k}>")).collect();
    let (backbone, first) = backbone.add_tokens(&names).unwrap();
    assert_eq!(first as usize, old_rows, "new ids follow the tokenizer's vocabulary");
    assert_eq!(backbone.model.vocab_rows(), old_rows + 5);
    assert_eq!(backbone.config.text_config.vocab_size, old_rows + 5);
    assert_eq!(backbone.tokenizer.encode("<robot_action_3><robot_action_0>").unwrap(), vec![first + 3, first]);
    let after = backbone.encode(&BackboneRequest::plain(&examples)).unwrap();
    let logits_after = backbone.model.logits(after.last_hidden());
    let [b, l, v] = logits_after.dims();
    let old: Vec<f32> = logits_after.clone().narrow(2, 0, old_rows).into_data().iter::<f32>().collect();
    let reference: Vec<f32> = logits_before.into_data().iter::<f32>().collect();
    assert_eq!(old, reference, "old logits unchanged");
    assert_eq!([b, l, v], [1, l, old_rows + 5]);
    // New rows are small (N(0, 0.02)), in the embedding and in the untied lm_head.
    let emb = backbone.model.model.language_model.embed_tokens.weight.val();
    let new_rows: Vec<f32> = emb.narrow(0, old_rows, 5).into_data().iter::<f32>().collect();
    let std = (new_rows.iter().map(|x| x * x).sum::<f32>() / new_rows.len() as f32).sqrt();
    assert!(std > 0.005 && std < 0.05, "std of new rows {std}");
    // Adding the same tokens again (a checkpoint extended before) reuses them.
    let (backbone, again) = backbone.add_tokens(&names).unwrap();
    assert_eq!(again, first);
    assert_eq!(backbone.model.vocab_rows(), old_rows + 5);
}

fn cfg(extra: &str) -> TrainConfig {
    let dir = root().join("qwen3_vl/model_a");
    let text =
        format!("framework:\n  name: QwenOFT\n  qwenvl: {{base_vlm: '{}'{extra}}}\n  action_model: {{action_dim: 2, action_horizon: 4}}\n", dir.display());
    TrainConfig::from_yaml_str(&text, "test.yaml").unwrap()
}

/// The Qwen-VL backbone of a config's framework section.
fn qwen(cfg: &TrainConfig) -> QwenBackbone<B> {
    qwen_backbone::<B>(&cfg.framework, &BuildContext::of(cfg), &Default::default()).unwrap()
}

#[test]
fn qwen_frameworks_build_from_snapshots_or_random_weights() {
    let device = Default::default();
    // From the snapshot's weights: the same numbers as the snapshot.
    let loaded = qwen(&cfg(""));
    let random = qwen(&cfg(", random_init: true"));
    let w = |b: &QwenBackbone<B>| -> Vec<f32> { b.model.model.language_model.embed_tokens.weight.val().into_data().iter::<f32>().take(64).collect() };
    assert_eq!(w(&loaded), w(&model_a()));
    assert_ne!(w(&random), w(&model_a()));
    assert_eq!(random.hidden_size(), 64);
    let f: AnyFramework<B> = build::<B>(&cfg(", random_init: true"), &device).unwrap();
    assert!(f.qwen_vl_interface.qwen().is_some() && f.action_model.oft().is_some(), "QwenOFT is the Qwen-VL backbone with the OFT head");
    let names: Vec<String> = starvla_core::tensor_io::param_shapes::<B, _>(&f).into_keys().collect();
    assert!(names.iter().any(|n| n == "qwen_vl_interface.model.model.language_model.layers.0.self_attn.q_proj.weight"));
    assert!(names.iter().any(|n| n == "action_model.fc1.weight"));
    // A disagreeing `vl_hidden_dim` is overwritten by the snapshot's size, as StarVLA does
    // (its own LIBERO config says 2048 for the 4B model); a missing directory and unknown keys
    // are named.
    let b = qwen(&cfg(", vl_hidden_dim: 32"));
    assert_eq!(b.hidden_size(), 64);
    let missing = TrainConfig::from_yaml_str("framework: {name: QwenFast, qwenvl: {base_vlm: /no/such/Qwen3-VL-4B}}", "t.yaml").unwrap();
    let err = build::<B>(&missing, &device).unwrap_err().to_string();
    assert!(err.contains("/no/such/Qwen3-VL-4B") && err.contains("cannot be downloaded"), "{err}");
    let err = TrainConfig::from_yaml_str("framework: {name: QwenOFT, qwenvl: {random_int: true}}", "t.yaml").unwrap_err().to_string();
    assert!(err.contains("random_int"), "{err}");
    let none = TrainConfig::from_yaml_str("framework: {name: QwenOFT}", "t.yaml").unwrap();
    let err = build::<B>(&none, &device).unwrap_err().to_string();
    assert!(err.contains("framework.qwenvl"), "{err}");
}

/// The flow heads compose with Qwen3-VL as they do with the ViT backbone: QwenGR00T reads the
/// last layer, QwenPI one layer per DiT block (as many blocks as the LLM has layers), QwenPI_v3
/// through its projectors; each gives a finite loss and an action chunk of the configured shape.
#[test]
fn flow_frameworks_run_on_the_qwen_backbone() {
    use starvla_core::Framework;
    let device = Default::default();
    let dir = root().join("qwen3_vl/model_a");
    let img = RgbImage::new(32, 32, vec![128; 32 * 32 * 3]).unwrap();
    let ex = |i: usize| {
        let mut e = Example::new(vec![img.clone()], format!("move the block {i}"));
        e.action = Some(starvla_core::Matrix::new(4, 2, vec![0.1 * i as f32; 8]).unwrap());
        e
    };
    let batch = vec![ex(1), ex(2)];
    for (name, dit) in [
        ("QwenGR00T", "num_layers: 2, num_attention_heads: 2, attention_head_dim: 8, output_dim: 16"),
        ("QwenPI", "attention_head_dim: 16, output_dim: 16"),
        ("QwenFM", "attention_head_dim: 16, output_dim: 16"),
        ("QwenPI_v3", "action_dit_hidden_dim: 32, attention_head_dim: 16, output_dim: 16"),
    ] {
        let text = format!(
            "framework:\n  name: {name}\n  qwenvl: {{base_vlm: '{}', random_init: true}}\n  action_model: {{action_dim: 2, action_horizon: 4, num_inference_timesteps: 2, repeated_diffusion_steps: 1, diffusion_model_cfg: {{{dit}}}}}\ntrainer: {{repeated_diffusion_steps: 1}}\n",
            dir.display()
        );
        let cfg = TrainConfig::from_yaml_str(&text, "flow.yaml").unwrap_or_else(|e| panic!("{name}: {e}"));
        let f: AnyFramework<B> = build(&cfg, &device).unwrap_or_else(|e| panic!("{name}: {e}"));
        let loss = f.forward(&batch).unwrap().action_loss().unwrap().clone().into_scalar_f64();
        assert!(loss.is_finite() && loss > 0.0, "{name}: loss {loss}");
        let a = f.predict_action(&batch).unwrap();
        assert_eq!(a.dims(), [2, 4, 2], "{name}");
    }
}
