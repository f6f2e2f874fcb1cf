//! Qwen2.5-VL against transformers (fixtures/qwen2_5_vl/make_fixtures.py): input ids, pixel
//! values, positions, image features, every hidden state, logits and greedy tokens of two tiny
//! random checkpoints (a bf16 file in the 5.x layout; a sharded f32 one in the released hub
//! layout), both with windows that are full, ragged and empty.

use std::path::{Path, PathBuf};

use burn::backend::NdArray;
use burn::tensor::Tensor;
use starvla_core::{Backbone, BackboneRequest, Example};
use starvla_models::qwen3_vl::config::Family;
use starvla_models::qwen3_vl::generate::{GenerateOptions, greedy};
use starvla_models::qwen3_vl::{Precision, Qwen3Vl, QwenBackbone};

use crate::qwen3_vl_parity::{Ref, load_png, prompts_in, rel_err, to_vec};

type B = NdArray<f32>;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/qwen2_5_vl")
}

/// One snapshot `root/model_{kind}` of a Qwen-VL `family` against its reference
/// `root/ref_{kind}.safetensors` (the prompts and images of `root`): ids, mask, grids, pixel values,
/// image features, positions, every hidden state, logits and greedy tokens. Shared by the
/// Qwen2.5-VL and Qwen3.5 fixtures, whose scripts save the same names.
pub(crate) fn check_family_model(root: &Path, kind: &str, family: Family) {
    let dir = root.join(format!("model_{kind}"));
    let device = Default::default();
    let vlm = Qwen3Vl::<B>::from_dir(&dir, Precision::F32, &device).expect("snapshot loads");
    assert_eq!(vlm.config.family, family);
    let r = Ref::open_at(&root.join(format!("ref_{kind}.safetensors")));
    let batch = vlm.prepare(&prompts_in(root)).unwrap();

    let (ids, shape) = r.i64("input_ids");
    let ours: Vec<i64> = batch.input_ids.iter().flatten().map(|&x| x as i64).collect();
    assert_eq!(ours, ids, "input ids of model {kind} (chat template, image pads)");
    let (mask, _) = r.i64("attention_mask");
    let ours_mask: Vec<i64> = batch.attention_mask.iter().flatten().map(|&m| m as i64).collect();
    assert_eq!(ours_mask, mask);
    let (grids, _) = r.i64("image_grid_thw");
    let ours_grids: Vec<i64> = batch.images.iter().flat_map(|i| i.grid_thw.map(|x| x as i64)).collect();
    assert_eq!(ours_grids, grids, "smart_resize grids");
    let (pv, pv_shape) = r.f32("pixel_values");
    let (ours_pv, row_len, grid_list) = batch.pixel_values();
    assert_eq!(ours_pv.len(), pv.len());
    let max_pv = ours_pv.iter().zip(&pv).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    assert!(max_pv <= 1e-6, "pixel values differ by {max_pv} (the processor's mean/std)");

    // The vision tower alone.
    let pixels = Tensor::<B, 2>::from_data(burn::tensor::TensorData::new(ours_pv, [pv_shape[0], row_len]), &device);
    let feats = vlm.model.model.visual.forward(pixels, &grid_list).embeds;
    let (feats_ref, fs) = r.f32("image_features");
    let err = rel_err(&to_vec(feats), &feats_ref, &vec![1; fs[0]], fs[1]);
    assert!(err < 1e-4, "model {kind} image features: relative error {err}");

    let out = vlm.model.forward(&vlm.config, &batch, true, None).unwrap();
    let (pos, _) = r.i64("position_ids");
    assert_eq!(out.rope.flat(), pos, "rope positions of model {kind}");
    let (b, l) = (shape[0], shape[1]);
    assert_eq!(out.hidden_states.len(), vlm.model.num_layers() + 1);
    for (i, hs) in out.hidden_states.iter().enumerate() {
        let (reference, s) = r.f32(&format!("hidden.{i}"));
        let err = rel_err(&to_vec(hs.clone()), &reference, &mask, s[2]);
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
    let (last_ref, _) = r.f32("logits_last");
    let err = rel_err(&to_vec(logits.narrow(1, l - 1, 1)), &last_ref, &vec![1; b], v);
    assert!(err < 1e-4, "model {kind} last logits: relative error {err}");

    let (gen_ref, gshape) = r.i64("generated_ids");
    let opts = GenerateOptions { max_new_tokens: gshape[1], eos_token_ids: Vec::new(), pad_token_id: vlm.tokenizer.pad_id };
    let generated = greedy(&vlm.model, &vlm.config, &batch, &opts).unwrap();
    let ours_gen: Vec<i64> = generated.iter().flatten().map(|&x| x as i64).collect();
    assert_eq!(ours_gen, gen_ref, "greedy tokens of model {kind}");
}

#[test]
fn model_a_bf16_file_v5_layout_untied() {
    check_family_model(&fixtures(), "a", Family::Qwen2_5Vl);
}

#[test]
fn model_b_sharded_hub_layout_tied() {
    check_family_model(&fixtures(), "b", Family::Qwen2_5Vl);
}

/// The StarVLA backbone on `dir`: every layer's states and the named positions.
pub(crate) fn check_backbone_encode(dir: &Path) {
    let device = Default::default();
    let backbone = QwenBackbone::<B>::from_dir(dir, Precision::F32, &device).unwrap();
    let img = load_png("img_128x128.png");
    let examples = vec![Example::new(vec![img.clone(), img], "put the bowl on the plate")];
    let request = BackboneRequest { examples: &examples, prompt_suffixes: vec![" <|box_start|>".into()], named_tokens: vec!["<|box_start|>".into()] };
    let out = backbone.encode(&request).unwrap();
    assert_eq!(out.hidden_states.len(), backbone.num_layers() + 1);
    assert_eq!(out.hidden_states[0].dims()[2], backbone.hidden_size());
    assert_eq!(out.positions("<|box_start|>").unwrap()[0].len(), 1);
}

/// The StarVLA backbone on a Qwen2.5-VL snapshot.
#[test]
fn backbone_encode_on_qwen2_5_vl() {
    check_backbone_encode(&fixtures().join("model_a"));
}
