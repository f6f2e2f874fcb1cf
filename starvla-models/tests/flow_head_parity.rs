//! The whole GR00T and PI heads against StarVLA's PyTorch heads on the same weights, noise and
//! times (`fixtures/dit/make_fixtures.py`): predicted velocities and the flow-matching loss.

use burn::backend::NdArray;
use burn::tensor::{Bool, Tensor, TensorData};
use starvla_core::config::AttentionMode;
use starvla_core::tensor_io::{LoadOptions, TensorSource, load_module};
use starvla_models::heads::flow::dit::DitConfig;
use starvla_models::heads::flow::{Condition, Conditioning, FlowMatchingHead, FlowMatchingHeadConfig};

type B = NdArray<f32>;

fn fixture() -> TensorSource {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/dit/dit.safetensors");
    TensorSource::from_file(std::path::Path::new(path)).expect("run fixtures/dit/make_fixtures.py")
}

fn get<const N: usize>(src: &TensorSource, name: &str) -> Tensor<B, N> {
    let t = src.get(name).unwrap_or_else(|| panic!("fixture has no `{name}`"));
    Tensor::from_data(t.data.clone().convert::<f32>(), &Default::default())
}

fn assert_close<const N: usize>(ours: Tensor<B, N>, reference: Tensor<B, N>, tol: f32, what: &str) {
    assert_eq!(ours.dims(), reference.dims(), "{what}: shape");
    let a = ours.into_data().to_vec::<f32>().unwrap();
    let b = reference.into_data().to_vec::<f32>().unwrap();
    let scale = b.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    let err = a.iter().zip(&b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
    eprintln!("{what}: max abs error {err:.3e}, relative {:.3e} (tolerance {tol:.0e})", err / scale);
    assert!(err / scale <= tol, "{what}: max error {err} (scale {scale}) > {tol}");
}

fn head(src: &TensorSource, prefix: &str, cfg: FlowMatchingHeadConfig) -> FlowMatchingHead<B> {
    let prefix = format!("{prefix}.module.");
    let opts = LoadOptions { source_prefix: prefix.clone(), ..Default::default() };
    let (m, report) = load_module(cfg.init::<B>(&Default::default()).unwrap(), src, &opts).unwrap();
    assert!(report.missing.is_empty(), "missing {:?}", report.missing);
    assert_eq!(report.loaded.len(), src.names().filter(|n| n.starts_with(&prefix)).count(), "{:?}", report.unexpected);
    m
}

fn check(src: &TensorSource, prefix: &str, h: &FlowMatchingHead<B>, layers: Vec<Tensor<B, 3>>) {
    let p = |k: &str| format!("{prefix}.{k}");
    let mask: Tensor<B, 2, Bool> = get::<2>(src, &p("mask")).greater_elem(0.5);
    let actions = get::<3>(src, &p("actions"));
    let noise = get::<3>(src, &p("noise"));
    let t: Vec<f32> = get::<1>(src, &p("t")).into_data().to_vec().unwrap();
    let [b, horizon, d] = actions.dims();
    let cond = Condition { layers, mask, state: Some(get(src, &p("state"))), action_mask: Tensor::ones([b, 1, d], &Default::default()) };
    let loss = h.loss_at(actions.clone(), noise.clone(), &t, &cond).unwrap();
    // Buckets 937 and 42: torch's MKL exp rounds 2 of the 128 timestep frequencies the other way
    // (see starvla-core's timestep.rs), which moves the sinusoid by < 3e-5; after the timestep
    // MLP, AdaLN and the DiT the outputs agree to ~1e-7.
    assert_close(loss, get(src, &p("loss")), 1e-5, &p("loss"));
    // Training tiles the batch `r` times: the keys and values of the untiled VLM states, tiled,
    // give the loss of the tiled states (what `flow_loss` relies on).
    let r = 3;
    let (ar, nr) = (actions.clone().repeat_dim(0, r), noise.clone().repeat_dim(0, r));
    let tr = Tensor::<B, 1>::from_data(TensorData::new(t.repeat(r), [b * r]), &Default::default());
    let want = h.loss_at_times(ar.clone(), nr.clone(), tr.clone(), &cond.repeat(r)).unwrap();
    let kv = h.encoder_kv(&cond).unwrap().repeat(r);
    let tiled = cond.repeat_without_states(r);
    assert!(h.encoder_kv(&tiled).is_err(), "a condition without VLM states has no keys and values");
    let got = h.loss_at_times_kv(ar, nr, tr, &tiled, &kv).unwrap();
    assert_close(got, want, 1e-6, &p("loss of the tiled batch from tiled keys and values"));
    let tt = Tensor::<B, 1>::from_data(TensorData::new(t.clone(), [b]), &Default::default()).reshape([b, 1, 1]);
    let x_t = noise * (tt.clone().neg() + 1.0) + actions * tt;
    let buckets: Vec<f32> = t.iter().map(|v| (v * 1000.0).floor()).collect();
    let dit_t = Tensor::<B, 1>::from_data(TensorData::new(buckets, [b]), &Default::default());
    let pred = h.velocity(x_t.clone(), dit_t.clone().reshape([b, 1]).expand([b, horizon]), dit_t.clone(), &cond).unwrap();
    assert_close(pred.clone(), get(src, &p("pred")), 1e-5, &p("pred"));
    // The state token conditions the prediction: another state moves the velocity.
    let state: Tensor<B, 3> = get(src, &p("state"));
    let moved = Condition { state: Some(state.neg() + 0.5), ..cond };
    let other = h.velocity(x_t, dit_t.clone().reshape([b, 1]).expand([b, horizon]), dit_t, &moved).unwrap();
    let change = (other - pred).abs().max().into_scalar();
    eprintln!("{prefix}: max velocity change from another state {change:.3e}");
    assert!(change > 1e-3, "{prefix}: the state does not reach the output ({change})");
}

fn dit(layers: usize, out: usize, cross: usize) -> DitConfig {
    DitConfig::new()
        .with_num_attention_heads(2)
        .with_attention_head_dim(8)
        .with_output_dim(out)
        .with_num_layers(layers)
        .with_dropout(0.2)
        .with_attention_mode(AttentionMode::Interleaved)
        .with_cross_attention_dim(Some(cross))
}

fn cfg(dit: DitConfig, conditioning: Conditioning, backbone: usize) -> FlowMatchingHeadConfig {
    FlowMatchingHeadConfig::new(dit, conditioning, conditioning == Conditioning::Layerwise, 3, 4, backbone)
        .with_state_dim(Some(5))
        .with_hidden_size(24)
        .with_num_target_vision_tokens(6)
        .with_max_seq_len(32)
}

#[test]
fn gr00t_head_matches_starvla_flowmatching_action_head() {
    let src = fixture();
    let h = head(&src, "gr00t_head", cfg(dit(4, 10, 12), Conditioning::LastLayer, 12));
    check(&src, "gr00t_head", &h, vec![get(&src, "gr00t_head.enc")]);
}

#[test]
fn pi_head_matches_starvla_layerwise_flowmatching_action_head() {
    let src = fixture();
    let h = head(&src, "pi_head", cfg(dit(3, 26, 16), Conditioning::Layerwise, 16));
    let layers = (0..3).map(|i| get(&src, &format!("pi_head.enc{i}"))).collect();
    check(&src, "pi_head", &h, layers);
}
