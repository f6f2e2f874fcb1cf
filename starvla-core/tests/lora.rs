//! LoRA against PEFT 0.18 (`fixtures/lora/make_fixtures.py`): parameter names and layout, the
//! adapted forward, merging; plus the properties the trainer relies on.

use std::path::PathBuf;

use burn::backend::NdArray;
use burn::tensor::{Distribution, Tensor};
use starvla_core::config::LoraConfig;
use starvla_core::nn::{SwiGluMlp, SwiGluMlpConfig, attach_lora, merge_lora};
use starvla_core::tensor_io::{HostTensor, LoadOptions, TensorSource, collect_params, load_module, param_shapes};

type B = NdArray<f32>;

fn fixture() -> TensorSource {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/lora/swiglu_lora.safetensors");
    TensorSource::from_file(&p).unwrap()
}

/// The fixture's tensors under `prefix.`, with the prefix removed.
fn part(src: &TensorSource, prefix: &str) -> TensorSource {
    let map = src.names().filter_map(|n| n.strip_prefix(&format!("{prefix}.")).map(|s| (s.to_string(), src.get(n).unwrap().clone()))).collect();
    TensorSource::from_map(map, prefix)
}

fn tensor<const D: usize>(t: &HostTensor) -> Tensor<B, D> {
    Tensor::from_data(t.data.clone(), &Default::default())
}

fn max_abs_diff<const D: usize>(a: Tensor<B, D>, b: Tensor<B, D>) -> f32 {
    (a - b).abs().max().into_scalar()
}

fn spec() -> LoraConfig {
    LoraConfig::new(4, 8.0, &["gate_proj", "down_proj"])
}

fn mlp() -> SwiGluMlp<B> {
    SwiGluMlpConfig::new(12, 20).init::<B>(&Default::default())
}

#[test]
fn adapter_paths_and_shapes_are_pefts() {
    let (m, adapted) = attach_lora::<B, _>(mlp(), &spec()).unwrap();
    assert_eq!(adapted, vec!["gate_proj", "down_proj"]);
    let shapes = param_shapes::<B, _>(&m);
    let src = fixture();
    for (name, shape) in &shapes {
        let key = if name.contains("lora_") { format!("adapter.{name}") } else { format!("base.{name}") };
        let t = src.get(&key).unwrap_or_else(|| panic!("PEFT has no {key}"));
        assert_eq!(&t.shape, shape, "{name}");
    }
    assert_eq!(shapes.len(), 3 + 4);
}

#[test]
fn adapted_forward_and_merge_match_peft() {
    let src = fixture();
    let (m, _) = attach_lora::<B, _>(mlp(), &spec()).unwrap();
    let (m, report) = load_module(m, &part(&src, "base"), &LoadOptions::default()).unwrap();
    assert_eq!(report.loaded.len(), 3);
    let (m, report) = load_module(m, &part(&src, "adapter"), &LoadOptions::default()).unwrap();
    assert_eq!(report.loaded.len(), 4);
    assert!(report.unexpected.is_empty());
    let x: Tensor<B, 3> = tensor(src.get("x").unwrap());
    let y: Tensor<B, 3> = tensor(src.get("y").unwrap());
    let ours = m.forward(x.clone());
    assert!(max_abs_diff(ours.clone(), y.clone()) < 1e-5);

    let (merged, paths) = merge_lora::<B, _>(m);
    assert_eq!(paths.len(), 2);
    assert!(merged.gate_proj.adapter().is_none());
    let params = collect_params::<B, _>(&merged, None);
    assert_eq!(params.len(), 3, "merging removes the adapters");
    for (name, t) in &params {
        let want = src.get(&format!("merged.{name}")).unwrap();
        let d = max_abs_diff::<2>(tensor(t), tensor(want));
        assert!(d < 1e-5, "{name}: {d}");
    }
    // Merged and unmerged models give the same outputs.
    assert!(max_abs_diff(merged.forward(x), ours) < 1e-5);
}

#[test]
fn a_fresh_adapter_leaves_the_model_unchanged() {
    let base = mlp();
    let x = Tensor::<B, 3>::random([2, 5, 12], Distribution::Normal(0.0, 1.0), &Default::default());
    let before = base.forward(x.clone());
    let (m, _) = attach_lora::<B, _>(base, &spec()).unwrap();
    assert_eq!(m.forward(x).into_data(), before.into_data());
}

#[test]
fn targets_are_matched_by_suffix_or_glob_and_a_miss_is_an_error() {
    use starvla_core::nn::lora_target_matches as m;
    let t = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    assert!(m("model.layers.0.self_attn.q_proj", &t(&["q_proj"])));
    assert!(m("model.layers.0.self_attn.q_proj", &t(&["self_attn.q_proj"])));
    assert!(!m("model.layers.0.self_attn.xq_proj", &t(&["q_proj"])));
    assert!(m("qwen_vl_interface.model.language_model.layers.3.mlp.up_proj", &t(&["qwen_vl_interface.*.mlp.*"])));
    assert!(!m("qwen_vl_interface.model.visual.blocks.0.attn.qkv", &t(&["*.language_model.*"])));

    let err = attach_lora::<B, _>(mlp(), &LoraConfig::new(4, 8.0, &["q_proj"])).unwrap_err().to_string();
    assert!(err.contains("lora.target_modules") && err.contains("gate_proj"), "{err}");
    let mut bad = spec();
    bad.r = 0;
    assert!(attach_lora::<B, _>(mlp(), &bad).unwrap_err().to_string().contains("lora.r"));
}

#[test]
fn rslora_scales_by_the_square_root_of_the_rank() {
    let mut s = LoraConfig::new(16, 8.0, &["gate_proj"]);
    assert_eq!(s.scaling(), 0.5);
    s.use_rslora = true;
    assert_eq!(s.scaling(), 2.0);
}
