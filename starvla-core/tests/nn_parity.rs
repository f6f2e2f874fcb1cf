//! Shared tensor modules against values PyTorch, transformers and diffusers compute
//! (`fixtures/nn_modules.py` -> `fixtures/nn_modules.safetensors`).

use burn::backend::NdArray;
use burn::tensor::{Bool, Int, Tensor, TensorData};
use starvla_core::nn::*;
use starvla_core::tensor_io::{LoadOptions, TensorSource, load_module};

type B = NdArray<f32>;

fn fixture() -> TensorSource {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/nn_modules.safetensors");
    TensorSource::from_file(std::path::Path::new(path)).expect("run fixtures/nn_modules.py")
}

fn get<const D: usize>(src: &TensorSource, name: &str) -> Tensor<B, D> {
    let t = src.get(name).unwrap_or_else(|| panic!("fixture has no `{name}`"));
    Tensor::from_data(t.data.clone().convert::<f32>(), &Default::default())
}

fn get_int<const D: usize>(src: &TensorSource, name: &str) -> Tensor<B, D, Int> {
    get::<D>(src, name).int()
}

/// max |a - b| / max(1, max |b|).
fn assert_close<const D: usize>(ours: Tensor<B, D>, reference: Tensor<B, D>, tol: f32, what: &str) {
    assert_eq!(ours.dims(), reference.dims(), "{what}: shape");
    let a = ours.into_data().to_vec::<f32>().unwrap();
    let b = reference.into_data().to_vec::<f32>().unwrap();
    let scale = b.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    let err = a.iter().zip(&b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
    eprintln!("{what}: max abs error {err:.3e}, relative {:.3e} (tolerance {tol:.0e})", err / scale);
    assert!(err / scale <= tol, "{what}: max error {err} (scale {scale}) > {tol}");
}

fn load<M: burn::module::Module<B>>(module: M, src: &TensorSource, prefix: &str) -> M {
    let opts = LoadOptions { source_prefix: prefix.into(), ..Default::default() };
    let (m, report) = load_module(module, src, &opts).unwrap();
    assert!(report.missing.is_empty(), "missing {:?}", report.missing);
    assert!(!report.loaded.is_empty());
    m
}

#[test]
fn rms_norm_matches_qwen3_rmsnorm() {
    let src = fixture();
    let dev = Default::default();
    let norm = load(RmsNormConfig::new(24).with_eps(1e-6).init::<B>(&dev), &src, "rms_norm.norm.");
    let y = norm.forward(get::<3>(&src, "rms_norm.x"));
    assert_close(y, get(&src, "rms_norm.y"), 1e-6, "rms_norm");
}

#[test]
fn layer_norm_matches_torch_with_and_without_affine() {
    let src = fixture();
    let dev = Default::default();
    let ln = load(LayerNormConfig::new(24).with_eps(1e-6).init::<B>(&dev), &src, "layer_norm.ln.");
    assert_close(ln.forward(get::<3>(&src, "layer_norm.x")), get(&src, "layer_norm.y"), 1e-5, "affine");
    let plain = LayerNormConfig::new(24).with_eps(1e-6).with_affine(false).init::<B>(&dev);
    assert_close(plain.forward(get::<3>(&src, "layer_norm.x")), get(&src, "layer_norm.y_plain"), 1e-5, "plain");
}

#[test]
fn swiglu_matches_qwen3_mlp_with_hf_weights() {
    let src = fixture();
    let dev = Default::default();
    let mlp = load(SwiGluMlpConfig::new(24, 40).init::<B>(&dev), &src, "mlp.mlp.");
    let y = mlp.forward(get::<3>(&src, "mlp.x"));
    assert_close(y, get(&src, "mlp.y"), 1e-5, "swiglu");
}

#[test]
fn gelu_tanh_matches_torch() {
    let src = fixture();
    assert_close(gelu_tanh(get::<2>(&src, "gelu_tanh.x")), get(&src, "gelu_tanh.y"), 1e-6, "gelu_tanh");
}

#[test]
fn rotary_matches_qwen3_rotate_half() {
    let src = fixture();
    let dev = Default::default();
    let rope = RotaryEmbeddingConfig::new(16).with_theta(10000.0).init::<B>(&dev);
    let (cos, sin) = rope.cos_sin_1d(get_int::<2>(&src, "rope.positions"));
    assert_close(cos.clone(), get(&src, "rope.cos"), 1e-5, "cos");
    assert_close(sin.clone(), get(&src, "rope.sin"), 1e-5, "sin");
    let q = apply_rotary(get::<4>(&src, "rope.q"), &cos, &sin);
    assert_close(q, get(&src, "rope.q_rot"), 1e-5, "q_rot");
}

#[test]
fn multimodal_rotary_matches_qwen3_vl_interleaved() {
    let src = fixture();
    let dev = Default::default();
    let rope =
        RotaryEmbeddingConfig::new(32).with_theta(5_000_000.0).with_mrope_section(Some([6, 5, 5])).with_mrope_layout(MropeLayout::Interleaved).init::<B>(&dev);
    let (cos, sin) = rope.cos_sin(get_int::<3>(&src, "mrope3.positions"));
    assert_close(cos.clone(), get(&src, "mrope3.cos"), 1e-5, "cos");
    assert_close(sin.clone(), get(&src, "mrope3.sin"), 1e-5, "sin");
    let q = apply_rotary(get::<4>(&src, "mrope3.q"), &cos, &sin);
    assert_close(q, get(&src, "mrope3.q_rot"), 1e-5, "q_rot");
}

#[test]
fn multimodal_rotary_matches_qwen2_5_vl_chunked() {
    let src = fixture();
    let dev = Default::default();
    let rope =
        RotaryEmbeddingConfig::new(32).with_theta(1_000_000.0).with_mrope_section(Some([4, 6, 6])).with_mrope_layout(MropeLayout::Chunked).init::<B>(&dev);
    let (cos, sin) = rope.cos_sin(get_int::<3>(&src, "mrope25.positions"));
    let q = apply_rotary(get::<4>(&src, "mrope25.q"), &cos, &sin);
    assert_close(q, get(&src, "mrope25.q_rot"), 1e-5, "q_rot");
}

#[test]
fn attention_matches_sdpa_with_gqa_padding_and_causal_masks() {
    let src = fixture();
    let q = get::<4>(&src, "attn.q");
    let k = repeat_kv(get::<4>(&src, "attn.k"), 2);
    let v = repeat_kv(get::<4>(&src, "attn.v"), 2);
    let mask: Tensor<B, 2, Bool> = get::<2>(&src, "attn.key_mask").greater_elem(0.5);
    let y = attention(q.clone(), k.clone(), v.clone(), Some(&mask), false, None);
    assert_close(y, get(&src, "attn.y_pad"), 1e-5, "padding mask");
    let y = attention(q, k, v, Some(&mask), true, None);
    assert_close(y, get(&src, "attn.y_causal"), 1e-5, "padding + causal");
}

#[test]
fn grouped_attention_reads_kv_heads_without_repeating_them() {
    let src = fixture();
    let (q, k, v) = (get::<4>(&src, "attn.q"), get::<4>(&src, "attn.k"), get::<4>(&src, "attn.v"));
    assert_eq!(q.dims()[1], 2 * k.dims()[1], "the fixture is grouped-query");
    let mask: Tensor<B, 2, Bool> = get::<2>(&src, "attn.key_mask").greater_elem(0.5);
    let y = attention(q.clone(), k.clone(), v.clone(), Some(&mask), false, None);
    assert_close(y, get(&src, "attn.y_pad"), 1e-5, "grouped, padding mask");
    let y = attention(q, k, v, Some(&mask), true, None);
    assert_close(y, get(&src, "attn.y_causal"), 1e-5, "grouped, padding + causal");
}

/// Under autodiff, attention is one node with its own backward: its output and the gradients of
/// q, k and v equal burn's autodiff through `module::attention` on repeated keys and values.
#[test]
fn attention_node_gradients_equal_burns_autodiff() {
    use burn::backend::Autodiff;
    use burn::tensor::Distribution;
    use burn::tensor::module;
    use burn::tensor::ops::AttentionModuleOptions;
    type AB = Autodiff<B>;
    let src = fixture();
    let dev = Default::default();
    let leaf = |name: &str| Tensor::<AB, 4>::from_data(src.get(name).unwrap().data.clone().convert::<f32>(), &dev).require_grad();
    let mask_b: Tensor<B, 2, Bool> = get::<2>(&src, "attn.key_mask").greater_elem(0.5);
    let mask: Tensor<AB, 2, Bool> = Tensor::from_data(mask_b.clone().into_data(), &dev);
    for causal in [false, true] {
        let (q, k, v) = (leaf("attn.q"), leaf("attn.k"), leaf("attn.v"));
        let [b, h, lq, _] = q.dims();
        let lk = k.dims()[2];
        let weights = Tensor::<AB, 4>::random([b, h, lq, v.dims()[3]], Distribution::Uniform(-1.0, 1.0), &dev);
        let nodes = starvla_core::nn::attention_grad::nodes_built();
        let ours = attention(q.clone(), k.clone(), v.clone(), Some(&mask), causal, None);
        assert_eq!(starvla_core::nn::attention_grad::nodes_built(), nodes + 1, "ran as one autodiff node");
        let g = (ours.clone() * weights.clone()).sum().backward();
        let (q2, k2, v2) = (leaf("attn.q"), leaf("attn.k"), leaf("attn.v"));
        let burn_mask = mask.clone().bool_not().reshape([b, 1, 1, lk]).expand([b, h, lq, lk]);
        let opts = AttentionModuleOptions { scale: None, softcap: None, is_causal: causal };
        let theirs = module::attention(q2.clone(), repeat_kv(k2.clone(), 2), repeat_kv(v2.clone(), 2), Some(burn_mask), None, opts);
        let g2 = (theirs.clone() * weights).sum().backward();
        let what = if causal { "causal" } else { "padding" };
        // Left-padded rows that see no key are zeros for us and for burn alike.
        assert_close(ours.inner(), theirs.inner(), 1e-5, &format!("{what}: output"));
        for (name, a, b) in [("dq", q.grad(&g), q2.grad(&g2)), ("dk", k.grad(&g), k2.grad(&g2)), ("dv", v.grad(&g), v2.grad(&g2))] {
            assert_close(a.expect("grad"), b.expect("grad"), 1e-5, &format!("{what}: {name}"));
        }
    }
}

#[test]
fn cross_attention_with_custom_scale_matches_sdpa() {
    let src = fixture();
    let y = attention(get::<4>(&src, "attn_cross.q"), get::<4>(&src, "attn_cross.k"), get::<4>(&src, "attn_cross.v"), None, false, Some(0.3));
    assert_close(y, get(&src, "attn_cross.y"), 1e-5, "cross attention");
}

#[test]
fn timesteps_match_diffusers() {
    let src = fixture();
    let t = get::<1>(&src, "timesteps.t");
    // Same f32 op order as diffusers, but torch's CPU exp (MKL vmsExp, VML_HA) rounds 2 of the
    // 128 frequencies (i = 10, 52; both within 0.007 ulp of a rounding tie) the other way from
    // the correctly rounded ones we compute. One ulp of f_10 (3.0e-8) times t moves the sinusoid
    // argument by t * 3.0e-8: below 1e-5 for t <= 250, 3.0e-5 at t = 999 (measured 3.04e-5).
    let y = Timesteps::new(256).forward(t.clone());
    let reference = get::<2>(&src, "timesteps.y");
    assert_eq!(t.clone().into_data().to_vec::<f32>().unwrap(), vec![0.0, 1.0, 17.0, 250.0, 999.0]);
    assert_close(y.clone().slice([0..4, 0..256]), reference.clone().slice([0..4, 0..256]), 1e-5, "Timesteps(256), t <= 250");
    assert_close(y.slice([4..5, 0..256]), reference.slice([4..5, 0..256]), 4e-5, "Timesteps(256), t = 999");
    let y = timestep_embedding(t, 33, false, 0.0, 2.0, 10000.0);
    assert_close(y, get(&src, "timesteps_odd.y"), 1e-5, "odd width");
}

#[test]
fn timestep_embedding_mlp_matches_diffusers_with_its_weights() {
    let src = fixture();
    let dev = Default::default();
    let emb = load(TimestepEmbeddingConfig::new(256, 48).init::<B>(&dev), &src, "timestep_embedding.emb.");
    let y = emb.forward(get::<2>(&src, "timestep_embedding.x"));
    assert_close(y, get(&src, "timestep_embedding.y"), 1e-5, "TimestepEmbedding");
}

#[test]
fn rotate_half_pairs_halves_not_neighbours() {
    let x = Tensor::<B, 1>::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0, 4.0], [4]), &Default::default());
    let y = rotate_half(x).into_data().to_vec::<f32>().unwrap();
    assert_eq!(y, vec![-3.0, -4.0, 1.0, 2.0]);
}
