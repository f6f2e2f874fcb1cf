//! Cosmos-Predict2's DiT against diffusers 0.43 (fixtures/cosmos/make_fixtures.py): every block's
//! output and the sample of two tiny random `CosmosTransformer3DModel`s (video-to-world: condition
//! mask, learnable positions, per-frame timesteps, fps, a resized padding mask, a text mask;
//! text-to-world: the text projection, per-example timesteps, non-square latents, bf16 shards).

use std::path::{Path, PathBuf};

use burn::backend::NdArray;
use burn::tensor::{Bool, Tensor, TensorData};
use starvla_core::tensor_io::TensorSource;
use starvla_models::cosmos::{CosmosTransformer3DModel, CosmosTransformerConfig};
use starvla_models::qwen3_vl::Precision;

type B = NdArray<f32>;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/cosmos")
}

fn tensor<const D: usize>(src: &TensorSource, name: &str) -> Tensor<B, D> {
    let t = src.get(name).unwrap_or_else(|| panic!("reference has no `{name}`"));
    Tensor::from_data(TensorData::new(t.data.iter::<f32>().collect::<Vec<_>>(), t.shape.clone()), &Default::default())
}

fn rel<const D: usize>(ours: Tensor<B, D>, want: Tensor<B, D>) -> f32 {
    assert_eq!(ours.dims(), want.dims());
    let num = (ours - want.clone()).powi_scalar(2).sum().sqrt().into_scalar();
    num / want.powi_scalar(2).sum().sqrt().into_scalar()
}

fn check(name: &str, fps: Option<f64>) {
    let dir = fixtures().join(name);
    let device = Default::default();
    let model = CosmosTransformer3DModel::<B>::from_dir(&dir, Precision::F32, &device).expect("snapshot loads");
    let r = TensorSource::from_file(&dir.join("reference.safetensors")).unwrap();
    let latents: Tensor<B, 5> = tensor(&r, "hidden_states");
    let b = latents.dims()[0];
    let ts = r.get("timestep").unwrap();
    let per_frame = ts.shape.len() == 5;
    let timestep: Tensor<B, 2> = if per_frame { tensor::<5>(&r, "timestep").reshape([b, ts.shape[2]]) } else { tensor::<1>(&r, "timestep").reshape([b, 1]) };
    let text: Tensor<B, 3> = tensor(&r, "encoder_hidden_states");
    let mask: Option<Tensor<B, 2, Bool>> = r.get("attention_mask").map(|m| {
        let v: Vec<bool> = m.data.iter::<i64>().map(|x| x != 0).collect();
        Tensor::from_data(TensorData::new(v, m.shape.clone()), &device)
    });
    let condition = r.get("condition_mask").map(|_| tensor::<5>(&r, "condition_mask"));
    // dit_t2w's padding mask is zeros: ours is given none (the same, as the pipelines pass).
    let padding = if name == "dit_v2w" { Some(tensor::<4>(&r, "padding_mask")) } else { None };
    let out = model.forward(latents, timestep, text, mask.as_ref(), condition, padding, fps).unwrap();
    for (i, h) in out.block_outputs.iter().enumerate() {
        let err = rel(h.clone(), tensor(&r, &format!("block_outputs.{i}")));
        eprintln!("{name}: block {i} relative error {err:.2e}");
        assert!(err < 1e-4, "{name}: block {i} relative error {err}");
    }
    assert_eq!(out.block_outputs.len(), model.transformer_blocks.len());
    let err = rel(out.sample, tensor(&r, "sample"));
    eprintln!("{name}: sample relative error {err:.2e}");
    assert!(err < 1e-4, "{name}: sample relative error {err}");
}

#[test]
fn video_to_world_dit_matches_diffusers() {
    check("dit_v2w", Some(10.0));
}

#[test]
fn text_to_world_dit_from_bf16_shards_matches_diffusers() {
    check("dit_t2w", None);
}

#[test]
fn configs_the_dit_cannot_run_are_refused_by_key() {
    for (json, key) in [
        (r#"{"img_context_dim_in": 1152}"#, "img_context_dim_in"),
        (r#"{"extra_pos_embed_type": "sincos"}"#, "extra_pos_embed_type"),
        (r#"{"patch_size": [2, 2, 2]}"#, "patch_size"),
    ] {
        let err = CosmosTransformerConfig::from_json(json, "transformer/config.json").unwrap_err().to_string();
        assert!(err.contains(key) && err.contains("transformer/config.json"), "{err}");
    }
    let dir = fixtures().join("dit_v2w");
    let model = CosmosTransformer3DModel::<B>::from_dir(&dir, Precision::F32, &Default::default()).unwrap();
    // Latents without the condition-mask channel this model's patch embedding counts.
    let dev = Default::default();
    let err = model
        .forward(Tensor::zeros([1, 4, 1, 4, 4], &dev), Tensor::zeros([1, 1], &dev), Tensor::zeros([1, 2, 16], &dev), None, None, None, None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("input channels"), "{err}");
}
