//! Each framework builds from its `framework:` section alone (what a server keeps of a run's
//! config), each head from its own section of `framework.action_model`: the same model as from
//! the whole config, a section of another head refused, and the heads' errors naming the file and
//! the key at fault.

use burn::backend::NdArray;
use starvla_core::config::{ActionModelConfig, FrameworkConfig, HeadConfig, OftConfig, TrainConfig, VitConfig};
use starvla_core::tensor_io::param_shapes;
use starvla_models::frameworks::{BuildContext, build, build_framework};

type B = NdArray<f32>;

const VIT: &str = "vit: {hidden_size: 32, num_layers: 2, num_heads: 2, intermediate_size: 64, num_cameras: 1}";

fn cfg(name: &str, action_model: &str, rest: &str) -> TrainConfig {
    let text = format!("framework: {{name: {name}, {VIT}, action_model: {{action_dim: 3, action_horizon: 4, {action_model}}}}}\n{rest}");
    TrainConfig::from_yaml_str(&text, "run/config.yaml").unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn a_framework_builds_from_its_section_without_a_training_config() {
    let _rng = crate::qwen_training::rng_lock();
    let device = Default::default();
    let dit =
        "hidden_size: 16, num_target_vision_tokens: 4, diffusion_model_cfg: {num_layers: 2, num_attention_heads: 2, attention_head_dim: 8, output_dim: 16}";
    let whole = cfg("VitGR00T", dit, "trainer: {max_train_steps: 5}\ndatasets: {vla_data: {data_mix: demo}}\n");
    let framework: FrameworkConfig = whole.framework.clone();
    let alone = build_framework::<B>(&framework, &BuildContext::default(), &device).unwrap();
    assert_eq!(param_shapes::<B, _>(&alone), param_shapes::<B, _>(&build::<B>(&whole, &device).unwrap()));
    assert_eq!(alone.action_model.flow().unwrap().settings.repeated_diffusion_steps, 8, "GR00T's default repeat");

    // A section built in code, no YAML at all.
    let mut am = ActionModelConfig::new(HeadConfig::Oft(OftConfig { action_hidden_dim: Some(24) }));
    (am.action_dim, am.action_horizon) = (2, Some(3));
    let vit = VitConfig { hidden_size: Some(32), num_layers: Some(1), num_heads: Some(2), intermediate_size: Some(64), ..Default::default() };
    let oft = FrameworkConfig { name: "VitOFT".into(), qwenvl: None, action_model: am, vit: Some(vit) };
    let model = build_framework::<B>(&oft, &BuildContext::default(), &device).unwrap();
    assert_eq!((model.action_horizon, model.action_dim), (3, 2));
    assert_eq!(model.action_model.oft().unwrap().fc1.weight.dims(), [32, 24]);

    // The head named must be the head whose section the config holds.
    let mut wrong = oft.clone();
    wrong.name = "VitGR00T".into();
    let ctx = BuildContext { file: "x.yaml".into(), ..Default::default() };
    let err = build_framework::<B>(&wrong, &ctx, &device).unwrap_err().to_string();
    assert!(err.contains("x.yaml") && err.contains("`framework.action_model`") && err.contains("OFT head") && err.contains("flow-matching"), "{err}");
}

/// StarVLA's QwenPI_v3 reads its repeat count from `trainer.repeated_diffusion_steps`; an
/// `action_model` value wins; the other flow frameworks read `action_model` only.
#[test]
fn pi_v3_takes_its_repeat_count_where_starvla_does() {
    let _rng = crate::qwen_training::rng_lock();
    let device = Default::default();
    let v3 = "hidden_size: 16, diffusion_model_cfg: {action_dit_hidden_dim: 32, attention_head_dim: 8, output_dim: 16}";
    let pi = "hidden_size: 16, diffusion_model_cfg: {attention_head_dim: 8, output_dim: 16}";
    for (name, head, rest, repeat) in [
        ("VitPI_v3", v3.to_string(), "", 16),
        ("VitPI_v3", v3.to_string(), "trainer: {repeated_diffusion_steps: 3}\n", 3),
        ("VitPI_v3", format!("{v3}, repeated_diffusion_steps: 5"), "trainer: {repeated_diffusion_steps: 3}\n", 5),
        ("VitPI", pi.to_string(), "trainer: {repeated_diffusion_steps: 3}\n", 2),
    ] {
        let model = build::<B>(&cfg(name, &head, rest), &device).unwrap();
        assert_eq!(model.action_model.flow().unwrap().settings.repeated_diffusion_steps, repeat, "{name} {rest}");
    }
}

#[test]
fn head_errors_name_the_file_and_the_key() {
    let _rng = crate::qwen_training::rng_lock();
    let device = Default::default();
    let dm = "diffusion_model_cfg: {num_layers: 2, num_attention_heads: 2, attention_head_dim: 8, output_dim: 16}";
    for (name, head, key) in [
        ("VitGR00T", format!("action_model_type: DiT-XL, {dm}"), "framework.action_model.action_model_type"),
        (
            "VitGR00T",
            "diffusion_model_cfg: {num_layers: 2, num_attention_heads: 2, attention_head_dim: 8, cross_attention_dim: 5}".into(),
            "framework.action_model.diffusion_model_cfg.cross_attention_dim",
        ),
        ("VitGR00T", "diffusion_model_cfg: {num_layers: 2, norm_type: layer_norm}".into(), "framework.action_model.diffusion_model_cfg.norm_type"),
        ("VitGR00T", format!("num_inference_timesteps: 0, {dm}"), "framework.action_model.num_inference_timesteps"),
        ("VitPI", "diffusion_model_cfg: {attention_head_dim: 7}".into(), "framework.action_model.diffusion_model_cfg.attention_head_dim"),
        ("VitPI", "action_model_type: DiT-B, diffusion_model_cfg: {attention_head_dim: 8}".into(), "framework.action_model.action_model_type"),
    ] {
        let err = build::<B>(&cfg(name, &head, ""), &device).unwrap_err().to_string();
        assert!(err.contains("run/config.yaml") && err.contains(&format!("`{key}`")), "{name} {head}: {err}");
    }
}
