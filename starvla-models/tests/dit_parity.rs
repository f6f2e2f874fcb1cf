//! The DiT building blocks against GR00T/StarVLA's PyTorch modules built from diffusers
//! (`fixtures/dit/make_fixtures.py` -> `fixtures/dit/dit.safetensors`), on the same weights,
//! loaded by their PyTorch names.

use burn::backend::NdArray;
use burn::module::Module;
use burn::tensor::{Bool, Tensor};
use starvla_core::config::AttentionMode;
use starvla_core::tensor_io::{LoadOptions, TensorSource, load_module};
use starvla_models::heads::flow::dit::*;

type B = NdArray<f32>;

const D: usize = 16;
const HEADS: usize = 2;
const DH: usize = 8;
const C: usize = 12;

fn fixture() -> TensorSource {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/dit/dit.safetensors");
    TensorSource::from_file(std::path::Path::new(path)).expect("run fixtures/dit/make_fixtures.py")
}

fn get<const N: usize>(src: &TensorSource, name: &str) -> Tensor<B, N> {
    let t = src.get(name).unwrap_or_else(|| panic!("fixture has no `{name}`"));
    Tensor::from_data(t.data.clone().convert::<f32>(), &Default::default())
}

fn mask(src: &TensorSource, name: &str) -> Tensor<B, 2, Bool> {
    get::<2>(src, name).greater_elem(0.5)
}

/// max |a - b| / max(1, max |b|) <= tol.
fn assert_close<const N: usize>(ours: Tensor<B, N>, reference: Tensor<B, N>, tol: f32, what: &str) {
    assert_eq!(ours.dims(), reference.dims(), "{what}: shape");
    let a = ours.into_data().to_vec::<f32>().unwrap();
    let b = reference.into_data().to_vec::<f32>().unwrap();
    let scale = b.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    let err = a.iter().zip(&b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
    eprintln!("{what}: max abs error {err:.3e}, relative {:.3e} (tolerance {tol:.0e})", err / scale);
    assert!(err / scale <= tol, "{what}: max error {err} (scale {scale}) > {tol}");
}

/// Loads every fixture tensor under `prefix.module.` and demands that nothing is missing or left
/// over (the parameter paths are exactly PyTorch's).
fn load<M: Module<B>>(module: M, src: &TensorSource, prefix: &str) -> M {
    let prefix = format!("{prefix}.module.");
    let opts = LoadOptions { source_prefix: prefix.clone(), ..Default::default() };
    let (m, report) = load_module(module, src, &opts).unwrap();
    assert!(report.missing.is_empty(), "{prefix}: missing {:?}", report.missing);
    let expected = src.names().filter(|n| n.starts_with(&prefix)).count();
    assert_eq!(report.loaded.len(), expected, "{prefix}: loaded {:?}", report.loaded);
    m
}

#[test]
fn ada_layer_norm_matches_gr00t() {
    let src = fixture();
    let m = load(AdaLayerNormConfig::new(D).init::<B>(&Default::default()), &src, "ada_norm");
    let y = m.forward(get(&src, "ada_norm.x"), get(&src, "ada_norm.temb"));
    assert_close(y, get(&src, "ada_norm.y"), 1e-5, "AdaLayerNorm");
}

#[test]
fn cross_attention_matches_diffusers_with_and_without_the_encoder_mask() {
    let src = fixture();
    let cfg = DitAttentionConfig::new(D, HEADS, DH).with_cross_attention_dim(Some(C)).with_bias(true);
    let m = load(cfg.init::<B>(&Default::default()), &src, "cross_attn");
    let (x, enc) = (get::<3>(&src, "cross_attn.x"), get::<3>(&src, "cross_attn.enc"));
    let masked = m.forward(x.clone(), Some(&enc), Some(&mask(&src, "cross_attn.mask")));
    assert_close(masked.clone(), get(&src, "cross_attn.y"), 1e-5, "masked cross-attention");
    let plain = m.forward(x, Some(&enc), None);
    assert_close(plain.clone(), get(&src, "cross_attn.y_nomask"), 1e-5, "cross-attention");
    // The mask matters: example 0 is padded, so its outputs differ without it.
    let diff = (masked - plain).abs().max().into_scalar();
    assert!(diff > 1e-3, "padding mask had no effect ({diff})");
}

#[test]
fn self_attention_matches_diffusers() {
    let src = fixture();
    let m = load(DitAttentionConfig::new(D, HEADS, DH).with_bias(true).init::<B>(&Default::default()), &src, "self_attn");
    let y = m.forward(get(&src, "self_attn.x"), None, None);
    assert_close(y, get(&src, "self_attn.y"), 1e-5, "self-attention");
}

#[test]
fn feed_forward_gelu_tanh_matches_diffusers() {
    let src = fixture();
    let cfg = FeedForwardConfig::new(D).with_dropout(0.2).with_final_dropout(true);
    let m = load(cfg.init::<B>(&Default::default()), &src, "ff");
    assert_close(m.forward(get(&src, "ff.x")), get(&src, "ff.y"), 1e-5, "FeedForward");
}

#[test]
fn timestep_encoder_matches_diffusers_timesteps_and_embedding() {
    let src = fixture();
    let m = TimestepEncoder { timestep_embedder: starvla_core::nn::TimestepEmbeddingConfig::new(256, D).init::<B>(&Default::default()) };
    let m = load(m, &src, "timestep_encoder");
    // Bucket 750: torch's MKL exp misrounds two frequencies (see nn_parity's timesteps test), which
    // moves the sinusoid by < 2e-6 here; the MLP output agrees to ~5e-8.
    assert_close(m.forward(get(&src, "timestep_encoder.t")), get(&src, "timestep_encoder.y"), 1e-5, "TimestepEncoder");
}

#[test]
fn transformer_block_matches_gr00t_with_encoder_mask() {
    let src = fixture();
    let cfg = DitBlockConfig::new(D, HEADS, DH).with_cross_attention_dim(Some(C)).with_dropout(0.2);
    let m = load(cfg.init::<B>(&Default::default()), &src, "block");
    let enc = get::<3>(&src, "block.enc");
    let y = m.forward(get(&src, "block.x"), get(&src, "block.temb"), Some(&enc), Some(&mask(&src, "block.mask")));
    assert_close(y, get(&src, "block.y"), 1e-5, "BasicTransformerBlock");
}

fn small_dit(layers: usize, out: usize, mode: AttentionMode, cross: usize) -> Dit<B> {
    DitConfig::new()
        .with_num_attention_heads(HEADS)
        .with_attention_head_dim(DH)
        .with_output_dim(out)
        .with_num_layers(layers)
        .with_dropout(0.2)
        .with_attention_mode(mode)
        .with_cross_attention_dim(Some(cross))
        .init(&Default::default())
}

#[test]
fn interleaved_dit_matches_gr00t_dit() {
    let src = fixture();
    let m = load(small_dit(4, 10, AttentionMode::Interleaved, C), &src, "dit");
    assert!(m.transformer_blocks[0].cross_attention && !m.transformer_blocks[1].cross_attention);
    let enc = get::<3>(&src, "dit.enc");
    let mask = mask(&src, "dit.mask");
    let run = |pre| m.forward(get(&src, "dit.x"), DitEncoder::Shared(&enc), get(&src, "dit.t"), Some(&mask), pre).unwrap();
    assert_close(run(false), get(&src, "dit.y"), 1e-5, "DiT output");
    assert_close(run(true), get(&src, "dit.y_pre"), 1e-5, "DiT pre-output");
}

#[test]
fn layerwise_all_cross_dit_matches_gr00t_dit_given_a_list() {
    let src = fixture();
    let m = load(small_dit(3, 26, AttentionMode::AllCross, D), &src, "dit_layerwise");
    let layers: Vec<Tensor<B, 3>> = (0..3).map(|i| get(&src, &format!("dit_layerwise.enc{i}"))).collect();
    let mask = mask(&src, "dit_layerwise.mask");
    let y = m.forward(get(&src, "dit_layerwise.x"), DitEncoder::Layerwise(&layers), get(&src, "dit_layerwise.t"), Some(&mask), true).unwrap();
    assert_close(y, get(&src, "dit_layerwise.y_pre"), 1e-5, "layer-wise DiT");
    let err = m.forward(get(&src, "dit_layerwise.x"), DitEncoder::Layerwise(&layers[..2]), get(&src, "dit_layerwise.t"), None, true).unwrap_err().to_string();
    assert!(err.contains("3 blocks") && err.contains("2 encoder layers"), "{err}");
}
