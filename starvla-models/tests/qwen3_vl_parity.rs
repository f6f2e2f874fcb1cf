//! Qwen3-VL against transformers (fixtures/qwen3_vl/make_fixtures.py): input ids, pixel values,
//! positions, every hidden state, logits and greedy tokens of two tiny random checkpoints.

use std::path::{Path, PathBuf};

use burn::backend::NdArray;
use burn::tensor::Tensor;
use starvla_core::tensor_io::TensorSource;
use starvla_core::{Backbone, BackboneRequest, Example, RgbImage};
use starvla_models::qwen3_vl::generate::{GenerateOptions, greedy};
use starvla_models::qwen3_vl::processor::{ImageProcessor, ImageProcessorConfig};
use starvla_models::qwen3_vl::{Precision, Qwen3Vl};

type B = NdArray<f32>;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/qwen3_vl")
}

/// A fixture image (the Qwen2.5-VL fixtures use these too).
pub(crate) fn load_png(name: &str) -> RgbImage {
    let img = image::open(fixtures().join(name)).expect("fixture image").to_rgb8();
    RgbImage::new(img.width() as usize, img.height() as usize, img.into_raw()).unwrap()
}

/// A reference file of transformers' values.
pub(crate) struct Ref(TensorSource);

impl Ref {
    fn open(name: &str) -> Self {
        Self::open_at(&fixtures().join(name))
    }
    pub(crate) fn open_at(path: &Path) -> Self {
        Ref(TensorSource::from_file(path).expect("reference file"))
    }
    pub(crate) fn f32(&self, name: &str) -> (Vec<f32>, Vec<usize>) {
        let t = self.0.get(name).unwrap_or_else(|| panic!("reference has no `{name}`"));
        (t.data.iter::<f32>().collect(), t.shape.clone())
    }
    pub(crate) fn i64(&self, name: &str) -> (Vec<i64>, Vec<usize>) {
        let t = self.0.get(name).unwrap_or_else(|| panic!("reference has no `{name}`"));
        (t.data.iter::<i64>().collect(), t.shape.clone())
    }
}

fn prompts() -> Vec<(Vec<RgbImage>, String)> {
    prompts_in(&fixtures())
}

/// The prompts of a fixture folder's `meta.json` (images by name, text).
pub(crate) fn prompts_in(dir: &Path) -> Vec<(Vec<RgbImage>, String)> {
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).unwrap()).unwrap();
    meta["prompts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let imgs = p["images"].as_array().unwrap().iter().map(|n| load_png(n.as_str().unwrap())).collect();
            (imgs, p["text"].as_str().unwrap().to_string())
        })
        .collect()
}

pub(crate) fn to_vec<const D: usize>(t: Tensor<B, D>) -> Vec<f32> {
    t.into_data().iter::<f32>().collect()
}

/// ||ours - ref|| / ||ref|| over the real tokens of `[B, L, H]` tensors.
pub(crate) fn rel_err(ours: &[f32], reference: &[f32], mask: &[i64], h: usize) -> f64 {
    let (mut num, mut den) = (0f64, 0f64);
    for (tok, &m) in mask.iter().enumerate() {
        if m == 0 {
            continue;
        }
        for j in tok * h..(tok + 1) * h {
            let d = ours[j] as f64 - reference[j] as f64;
            num += d * d;
            den += (reference[j] as f64).powi(2);
        }
    }
    (num / den).sqrt()
}

fn check_model(kind: &str) {
    let dir = fixtures().join(format!("model_{kind}"));
    let device = Default::default();
    let vlm = Qwen3Vl::<B>::from_dir(&dir, Precision::F32, &device).expect("snapshot loads");
    let r = Ref::open(&format!("ref_{kind}.safetensors"));
    let batch = vlm.prepare(&prompts()).unwrap();

    // Inputs: ids, mask, pixel values, grids.
    let (ids, shape) = r.i64("input_ids");
    let ours: Vec<i64> = batch.input_ids.iter().flatten().map(|&x| x as i64).collect();
    assert_eq!(ours, ids, "input ids of model {kind}");
    let (mask, _) = r.i64("attention_mask");
    let ours_mask: Vec<i64> = batch.attention_mask.iter().flatten().map(|&m| m as i64).collect();
    assert_eq!(ours_mask, mask);
    let (grids, _) = r.i64("image_grid_thw");
    let ours_grids: Vec<i64> = batch.images.iter().flat_map(|i| i.grid_thw.map(|x| x as i64)).collect();
    assert_eq!(ours_grids, grids);
    let (pv, _) = Ref::open("ref_a.safetensors").f32("pixel_values");
    let (ours_pv, _, _) = batch.pixel_values();
    assert_eq!(ours_pv.len(), pv.len());
    let max_pv = ours_pv.iter().zip(&pv).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    assert!(max_pv <= 1e-6, "pixel values differ by {max_pv}");

    // Forward: positions, hidden states, logits.
    let out = vlm.model.forward(&vlm.config, &batch, true, None).unwrap();
    let (pos, _) = r.i64("position_ids");
    assert_eq!(out.rope.flat(), pos, "rope positions of model {kind}");
    let (b, l) = (shape[0], shape[1]);
    assert_eq!(out.hidden_states.len(), vlm.model.num_layers() + 1);
    for (i, hs) in out.hidden_states.iter().enumerate() {
        let (reference, s) = r.f32(&format!("hidden.{i}"));
        let h = s[2];
        let ours_h = to_vec(hs.clone());
        let err = rel_err(&ours_h, &reference, &mask, h);
        if err >= 1e-4 && std::env::var("QWEN_DEBUG").is_ok() {
            for t in 0..mask.len() {
                if mask[t] == 1 {
                    let e = rel_err(&ours_h[t * h..(t + 1) * h], &reference[t * h..(t + 1) * h], &[1], h);
                    eprintln!("tok {t} id {} err {e:.2e}", ids[t]);
                }
            }
        }
        assert!(err < 1e-4, "model {kind} hidden.{i}: relative error {err}");
    }
    let logits = vlm.model.logits(out.hidden_states.last().unwrap().clone());
    let v = logits.dims()[2];
    let (argmax_ref, _) = r.i64("logits_argmax");
    let argmax: Vec<i64> = logits.clone().argmax(2).into_data().iter::<i64>().collect();
    for t in 0..b * l {
        if mask[t] == 1 {
            assert_eq!(argmax[t], argmax_ref[t], "model {kind}: argmax at flat token {t}");
        }
    }
    let last = to_vec(logits.narrow(1, l - 1, 1));
    let (last_ref, _) = r.f32("logits_last");
    let err = rel_err(&last, &last_ref, &vec![1; b], v);
    assert!(err < 1e-4, "model {kind} last logits: relative error {err}");

    // Greedy generation with the KV cache.
    let (gen_ref, gshape) = r.i64("generated_ids");
    let opts = GenerateOptions { max_new_tokens: gshape[1], eos_token_ids: Vec::new(), pad_token_id: vlm.tokenizer.pad_id };
    let generated = greedy(&vlm.model, &vlm.config, &batch, &opts).unwrap();
    let ours_gen: Vec<i64> = generated.iter().flatten().map(|&x| x as i64).collect();
    assert_eq!(ours_gen, gen_ref, "greedy tokens of model {kind}");
}

#[test]
fn model_a_bf16_file_v5_layout_untied() {
    check_model("a");
}

#[test]
fn model_b_sharded_v4_layout_tied() {
    check_model("b");
}

#[test]
fn processor_default_settings_match_transformers() {
    let r = Ref::open("processor_default.safetensors");
    let proc = ImageProcessor::new(ImageProcessorConfig::default());
    let mut rows = Vec::new();
    let mut grids = Vec::new();
    for name in ["img_224x224.png", "img_64x96.png"] {
        let p = proc.process(&load_png(name)).unwrap();
        let row_len = p.row_len();
        rows.extend(p.patches.chunks(row_len).map(|c| c.to_vec()));
        grids.extend(p.grid_thw.map(|x| x as i64));
    }
    assert_eq!(grids, r.i64("image_grid_thw").0);
    let (every16, shape) = r.f32("pixel_values_every16");
    let row_len = shape[1];
    let ours: Vec<f32> = rows.iter().step_by(16).flatten().copied().collect();
    assert_eq!(ours.len(), every16.len());
    for (i, (a, b)) in ours.iter().zip(&every16).enumerate() {
        assert!((a - b).abs() <= 1e-6, "pixel {} of row {}: {a} vs {b}", i % row_len, 16 * (i / row_len));
    }
}

#[test]
fn backbone_encode_returns_every_layer_and_named_positions() {
    let device = Default::default();
    let vlm = starvla_models::qwen3_vl::QwenBackbone::<B>::from_dir(&fixtures().join("model_a"), Precision::F32, &device).unwrap();
    // Same camera count per example (a StarVLA batch); different prompt lengths.
    let cams = || vec![load_png("img_128x128.png"), load_png("img_64x96.png")];
    let examples =
        vec![Example::new(cams(), "Put the bowl on the plate."), Example::new(cams(), "Your task is to pick up the red block. Locate their bounding boxes.")];
    let mut req = BackboneRequest::plain(&examples);
    req.named_tokens = vec!["<|im_end|>".into()];
    let out = vlm.encode(&req).unwrap();
    assert_eq!(out.hidden_states.len(), vlm.num_layers() + 1);
    assert_eq!(out.last_hidden().dims()[2], vlm.hidden_size());
    let pos = out.positions("<|im_end|>").unwrap();
    // Left padding: both prompts end with the same `<|im_end|>\n<|im_start|>assistant\n`.
    assert!(pos.iter().all(|p| p.len() == 1) && pos[0] == pos[1], "{pos:?}");
    let mask: Vec<bool> = out.attention_mask.into_data().iter::<bool>().collect();
    let l = mask.len() / 2;
    assert!(!mask[0] && mask[l - 1] && mask[l], "the shorter prompt is left-padded");
}

#[test]
fn missing_and_unexpected_tensors_are_named() {
    use starvla_models::qwen3_vl::Qwen3VlForConditionalGeneration;
    use starvla_models::qwen3_vl::config::Qwen3VlConfig;
    let dir = fixtures().join("model_a");
    let config = Qwen3VlConfig::from_dir(&dir).unwrap();
    let source = starvla_models::qwen3_vl::weights::load_snapshot_tensors(&dir).unwrap();
    let mut tensors = std::collections::BTreeMap::new();
    for name in source.names() {
        if name != "model.visual.blocks.0.norm1.weight" {
            tensors.insert(name.to_string(), source.get(name).unwrap().clone());
        }
    }
    let extra = source.get("lm_head.weight").unwrap().clone();
    tensors.insert("model.visual.extra.weight".to_string(), extra);
    let broken = TensorSource::from_map(tensors, "broken");
    let model = Qwen3VlForConditionalGeneration::<B>::init(&config, &Default::default());
    let err = model.load(&broken, config.tied_embeddings()).unwrap_err().to_string();
    assert!(err.contains("model.visual.blocks.0.norm1.weight"), "{err}");
    assert!(err.contains("model.visual.extra.weight"), "{err}");
}

#[test]
fn video_tokens_are_a_clear_error() {
    let vlm = Qwen3Vl::<B>::from_dir(&fixtures().join("model_b"), Precision::F32, &Default::default()).unwrap();
    let batch = vlm.prepare(&[(vec![], "look: <|video_pad|>".to_string())]).unwrap();
    let err = vlm.model.forward(&vlm.config, &batch, false, None).unwrap_err().to_string();
    assert!(err.contains("video"), "{err}");
}

#[test]
fn chat_templates_render_as_transformers_does() {
    use starvla_models::qwen3_vl::chat::ChatTemplate;
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(fixtures().join("meta.json")).unwrap()).unwrap();
    let templates = meta["templates"].as_array().unwrap();
    assert!(templates.len() >= 3);
    for (i, t) in templates.iter().enumerate() {
        let tmpl = ChatTemplate::from_source(t["template"].as_str().unwrap(), format!("template {i}"));
        let n = t["num_images"].as_u64().unwrap() as usize;
        let ours = tmpl.render_user_turn(n, t["text"].as_str().unwrap()).unwrap();
        assert_eq!(ours, t["rendered"].as_str().unwrap(), "template {i}");
    }
    // The built-in prompt equals the Qwen3-VL-style template's rendering.
    let builtin = ChatTemplate::builtin().render_user_turn(2, templates[0]["text"].as_str().unwrap()).unwrap();
    assert_eq!(builtin, templates[0]["rendered"].as_str().unwrap());
}

/// The dtype plumbing bf16 relies on (every host-made tensor cast to the parameters' dtype),
/// exercised on the CPU through f64 parameters: same hidden states and greedy tokens.
#[test]
fn non_f32_parameters_run_end_to_end() {
    let dir = fixtures().join("model_b");
    let mut vlm = Qwen3Vl::<B>::from_dir(&dir, Precision::F32, &Default::default()).unwrap();
    vlm.model = starvla_models::qwen3_vl::weights::cast_module(vlm.model, burn::tensor::DType::F64);
    let r = Ref::open("ref_b.safetensors");
    let batch = vlm.prepare(&prompts()).unwrap();
    let out = vlm.model.forward(&vlm.config, &batch, true, None).unwrap();
    let (mask, _) = r.i64("attention_mask");
    for (i, hs) in out.hidden_states.iter().enumerate() {
        assert_eq!(hs.dtype(), burn::tensor::DType::F64);
        let (reference, s) = r.f32(&format!("hidden.{i}"));
        let ours = to_vec(hs.clone().cast(burn::tensor::DType::F32));
        let err = rel_err(&ours, &reference, &mask, s[2]);
        assert!(err < 1e-4, "hidden.{i}: {err}");
    }
    let opts = GenerateOptions { max_new_tokens: 4, eos_token_ids: Vec::new(), pad_token_id: 0 };
    let generated = greedy(&vlm.model, &vlm.config, &batch, &opts).unwrap();
    let (gen_ref, _) = r.i64("generated_ids");
    assert_eq!(generated[0].iter().map(|&x| x as i64).collect::<Vec<_>>(), gen_ref[..4].to_vec());
}

/// Equal-size images take the batched vision attention; it must equal image-by-image.
#[test]
fn batched_vision_attention_equals_per_image() {
    let vlm = Qwen3Vl::<B>::from_dir(&fixtures().join("model_a"), Precision::F32, &Default::default()).unwrap();
    let a = vlm.processor.process(&load_png("img_128x128.png")).unwrap();
    let b = vlm.processor.process(&load_png("img_224x224.png")).unwrap();
    assert_eq!(a.grid_thw, b.grid_thw);
    let rows = |p: &starvla_models::qwen3_vl::processor::ProcessedImage| {
        Tensor::<B, 2>::from_data(burn::tensor::TensorData::new(p.patches.clone(), [p.patches.len() / p.row_len(), p.row_len()]), &Default::default())
    };
    let visual = &vlm.model.model.visual;
    let both = visual.forward(Tensor::cat(vec![rows(&a), rows(&b)], 0), &[a.grid_thw, b.grid_thw]);
    let one = visual.forward(rows(&a), &[a.grid_thw]);
    let two = visual.forward(rows(&b), &[b.grid_thw]);
    let sep: Vec<f32> = Tensor::cat(vec![one.embeds, two.embeds], 0).into_data().iter::<f32>().collect();
    let bat: Vec<f32> = both.embeds.into_data().iter::<f32>().collect();
    let err = rel_err(&bat, &sep, &vec![1; sep.len()], 1);
    assert!(err < 1e-6, "batched vs per-image: {err}");
}

/// A prompt without images (no vision tower, text positions only) runs and generates.
#[test]
fn text_only_prompt_generates() {
    let vlm = Qwen3Vl::<B>::from_dir(&fixtures().join("model_a"), Precision::F32, &Default::default()).unwrap();
    let batch = vlm.prepare(&[(vec![], "Put the bowl on the plate.".to_string())]).unwrap();
    let out = vlm.model.forward(&vlm.config, &batch, true, None).unwrap();
    let l = batch.seq_len() as i64;
    assert_eq!(out.rope.flat(), (0..3).flat_map(|_| 0..l).collect::<Vec<_>>());
    assert_eq!(out.rope.deltas, vec![0]);
    let opts = GenerateOptions { max_new_tokens: 3, eos_token_ids: Vec::new(), pad_token_id: 0 };
    assert_eq!(greedy(&vlm.model, &vlm.config, &batch, &opts).unwrap()[0].len(), 3);
}
