//! Every framework's parameter paths and shapes, against the ones its code produced before the
//! backbone/head composition was redesigned (fixtures/frameworks/param_paths.json): checkpoints
//! load strictly by path, so equal paths and shapes mean every checkpoint written before loads
//! unchanged. A real checkpoint written then (fixtures/frameworks/vit_gr00t_before.safetensors)
//! loads strictly too. `STARVLA_WRITE_FIXTURES=1` rewrites both from the current code.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::backend::NdArray;
use starvla_core::config::TrainConfig;
use starvla_core::tensor_io::{LoadOptions, TensorSource, load_module, param_shapes, save_module};
use starvla_models::frameworks::{AnyFramework, build, registry};

type B = NdArray<f32>;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures")
}

/// A small config of `name` (the tiny Qwen3-VL fixture for the Qwen frameworks).
fn config(name: &str) -> TrainConfig {
    let dit =
        "diffusion_model_cfg: {num_layers: 2, num_attention_heads: 2, attention_head_dim: 8, output_dim: 16}, hidden_size: 16, num_target_vision_tokens: 4";
    let pi = "diffusion_model_cfg: {attention_head_dim: 8, output_dim: 16}, hidden_size: 16";
    let pi3 = "diffusion_model_cfg: {action_dit_hidden_dim: 32, attention_head_dim: 8, output_dim: 16}, hidden_size: 16";
    let head = match name {
        n if n.ends_with("GR00T") => dit,
        n if n.ends_with("_v3") => pi3,
        n if n.ends_with("PI") || n.ends_with("FM") => pi,
        _ => "action_hidden_dim: 32",
    };
    let backbone = if name.starts_with("Qwen") {
        format!("  qwenvl: {{base_vlm: '{}', random_init: true}}\n", fixtures().join("qwen3_vl/model_a").display())
    } else {
        "  vit: {hidden_size: 32, num_layers: 2, num_heads: 2, intermediate_size: 64, num_cameras: 1}\n".to_string()
    };
    let text = format!("framework:\n  name: {name}\n{backbone}  action_model: {{action_dim: 3, action_horizon: 4, state_dim: 2, {head}}}\n");
    TrainConfig::from_yaml_str(&text, &format!("{name}.yaml")).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn shapes(model: &AnyFramework<B>) -> BTreeMap<String, Vec<usize>> {
    param_shapes::<B, _>(model)
}

#[test]
fn every_framework_keeps_its_parameter_paths() {
    let _rng = crate::qwen_training::rng_lock();
    let path = fixtures().join("frameworks/param_paths.json");
    let device = Default::default();
    let mut now: BTreeMap<String, BTreeMap<String, Vec<usize>>> = BTreeMap::new();
    for name in registry().names() {
        let model = build::<B>(&config(&name), &device).unwrap_or_else(|e| panic!("{name}: {e}"));
        now.insert(name, shapes(&model));
    }
    if std::env::var("STARVLA_WRITE_FIXTURES").is_ok() {
        std::fs::write(&path, serde_json::to_string_pretty(&now).unwrap()).unwrap();
    }
    let before: BTreeMap<String, BTreeMap<String, Vec<usize>>> = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(before.keys().collect::<Vec<_>>(), now.keys().collect::<Vec<_>>(), "the registry's names");
    for (name, paths) in &before {
        let got = &now[name];
        let missing: Vec<_> = paths.keys().filter(|k| !got.contains_key(*k)).collect();
        let new: Vec<_> = got.keys().filter(|k| !paths.contains_key(*k)).collect();
        assert!(missing.is_empty() && new.is_empty(), "{name}: paths gone {missing:?}, paths new {new:?}");
        for (k, s) in paths {
            assert_eq!(&got[k], s, "{name}: shape of {k}");
        }
        assert!(paths.keys().any(|k| k.starts_with("qwen_vl_interface.")), "{name}: StarVLA's backbone attribute");
    }
}

#[test]
fn a_checkpoint_written_before_loads_strictly() {
    let _rng = crate::qwen_training::rng_lock();
    let path = fixtures().join("frameworks/vit_gr00t_before.safetensors");
    let device = Default::default();
    let model = build::<B>(&config("VitGR00T"), &device).unwrap();
    if std::env::var("STARVLA_WRITE_FIXTURES").is_ok() {
        save_module(&model, &path, None, None).unwrap();
    }
    let source = TensorSource::from_file(&path).unwrap();
    let fresh = build::<B>(&config("VitGR00T"), &device).unwrap();
    let (loaded, report) = load_module(fresh, &source, &LoadOptions::default()).unwrap();
    report.strict(&source.origin).unwrap();
    // The loaded values are the file's.
    let back = starvla_core::tensor_io::collect_params(&loaded, None);
    for name in source.names() {
        let (a, b) = (source.get(name).unwrap(), &back[name]);
        assert_eq!(a.shape, b.shape, "{name}");
        assert_eq!(a.data.iter::<f32>().collect::<Vec<_>>(), b.data.iter::<f32>().collect::<Vec<_>>(), "{name}");
    }
}
