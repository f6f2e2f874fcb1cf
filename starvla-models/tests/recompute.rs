//! Per-layer activation recomputation (`framework.qwenvl.enable_gradient_checkpointing`) gives the
//! losses and the gradients of one backward pass through the whole framework, on the tiny
//! Qwen3-VL of fixtures/qwen3_vl/model_a (3 decoder layers, 3 vision blocks, deepstack after
//! blocks 0 and 2, an untied lm_head): every parameter of QwenOFT, QwenGR00T and QwenPI (PI reads
//! every layer, GR00T and OFT the last), and with the VLM frozen only the head's; and on the tiny
//! Qwen2.5-VL of fixtures/qwen2_5_vl/model_a (window attention, no deepstack) and the tiny
//! Qwen3.5 of fixtures/qwen3_5/model_a (Gated DeltaNet and gated attention layers).

use burn::backend::{Autodiff, NdArray};
use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;
use starvla_core::Framework;
use starvla_core::config::TrainConfig;
use starvla_core::framework::IntoScalarF64;
use starvla_core::recompute::RecomputedTraining;
use starvla_models::frameworks::AnyFramework;

use crate::qwen_training::{cfg, flow_cfg, rng_lock, seeded_build, task};

type AB = Autodiff<NdArray<f32>>;
type B = NdArray<f32>;

/// Compares the two paths' gradients parameter by parameter.
struct Compare<'a> {
    whole: &'a GradientsParams,
    recomputed: &'a GradientsParams,
    /// (parameters with a gradient on both sides, on neither side)
    counts: (usize, usize),
    worst: f64,
    mismatched: Vec<String>,
}

impl ModuleVisitor<AB> for Compare<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<AB, D>>) {
        let (a, b) = (self.whole.get::<B, D>(param.id), self.recomputed.get::<B, D>(param.id));
        match (a, b) {
            (Some(a), Some(b)) => {
                let (a, b) = (a.into_data().to_vec::<f32>().unwrap(), b.into_data().to_vec::<f32>().unwrap());
                let scale = a.iter().map(|x| x.abs() as f64).fold(0.0, f64::max).max(1e-12);
                let err = a.iter().zip(&b).map(|(x, y)| (x - y).abs() as f64).fold(0.0, f64::max) / scale;
                self.worst = self.worst.max(err);
                self.counts.0 += 1;
            }
            (None, None) => self.counts.1 += 1,
            (a, b) => self.mismatched.push(format!("{:?}: whole pass {}, recomputed {}", param.id, a.is_some(), b.is_some())),
        }
    }
}

fn with_recompute(mut c: TrainConfig) -> TrainConfig {
    c.framework.qwenvl.as_mut().unwrap().enable_gradient_checkpointing = Some(true);
    c
}

/// Both paths on the same weights, examples and RNG draws; returns (parameters compared, without
/// a gradient on both sides).
fn check(label: &str, model: &AnyFramework<AB>) -> (usize, usize) {
    let examples = task(0);
    let seed = 11;
    <AB as burn::tensor::backend::Backend>::seed(&Default::default(), seed);
    let losses = model.forward(&examples).unwrap();
    let total = losses.weighted_total(|_| 1.0).unwrap();
    let whole_loss = total.clone().into_scalar_f64();
    let whole = GradientsParams::from_grads(total.backward(), model);

    <AB as burn::tensor::backend::Backend>::seed(&Default::default(), seed);
    let (losses, recomputed) =
        model.recomputed_step(&examples, &|l| l.weighted_total(|_| 1.0)).expect("enable_gradient_checkpointing selects the recomputed step").unwrap();
    let loss = losses.weighted_total(|_| 1.0).unwrap().into_scalar_f64();
    assert!((loss - whole_loss).abs() <= 1e-5 * whole_loss.abs().max(1.0), "{label}: loss {loss} vs {whole_loss}");

    let mut cmp = Compare { whole: &whole, recomputed: &recomputed, counts: (0, 0), worst: 0.0, mismatched: Vec::new() };
    model.visit(&mut cmp);
    println!("{label}: {} gradients compared, worst relative difference {:.2e}", cmp.counts.0, cmp.worst);
    assert!(cmp.mismatched.is_empty(), "{label}: {:?}", cmp.mismatched);
    assert!(cmp.worst < 1e-4, "{label}: worst relative difference {}", cmp.worst);
    cmp.counts
}

#[test]
fn recomputed_gradients_equal_one_backward_pass_for_every_qwen_head() {
    let _rng = rng_lock();
    let dit = "    action_model_type: DiT-B\n    diffusion_model_cfg: {num_layers: 2, attention_mode: interleaved, \
               num_attention_heads: 2, attention_head_dim: 16, output_dim: 32, dropout: 0.0}";
    let pi = "    action_model_type: LayerwiseFM\n    diffusion_model_cfg: {attention_head_dim: 16, output_dim: 32, dropout: 0.0}";
    let qwen2_5 = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/qwen2_5_vl/model_a").display().to_string();
    let qwen3_5 = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/qwen3_5/model_a").display().to_string();
    let on = |dir: &str, mut c: TrainConfig| {
        c.framework.qwenvl.as_mut().unwrap().base_vlm = Some(dir.to_string());
        c
    };
    for (label, c) in [
        ("QwenOFT", cfg("QwenOFT", "")),
        ("QwenGR00T", flow_cfg("QwenGR00T", dit)),
        ("QwenPI", flow_cfg("QwenPI", pi)),
        // Qwen2.5-VL: window and full-attention blocks, no deepstack.
        ("QwenOFT on Qwen2.5-VL", on(&qwen2_5, cfg("QwenOFT", ""))),
        ("QwenGR00T on Qwen2.5-VL", on(&qwen2_5, flow_cfg("QwenGR00T", dit))),
        // Qwen3.5: linear-attention layers between the attention ones, no deepstack.
        ("QwenPI on Qwen3.5", on(&qwen3_5, flow_cfg("QwenPI", pi))),
    ] {
        let model = seeded_build(&with_recompute(c), 3);
        let (compared, without) = check(label, &model);
        // The chain reaches the bottom: the vision tower's patch embedding has its gradient (on
        // both sides: `check` found no parameter with a gradient on one side only). Without one
        // on either side: the lm_head (heads do not read the logits), and what a head leaves unused.
        let qwen = model.qwen_vl_interface.qwen().unwrap_or_else(|| panic!("{label} has a Qwen backbone"));
        let patch = qwen.model.model.visual.patch_embed().proj.weight.id;
        let examples = task(0);
        <AB as burn::tensor::backend::Backend>::seed(&Default::default(), 1);
        let (_, grads) = model.recomputed_step(&examples, &|l| l.weighted_total(|_| 1.0)).unwrap().unwrap();
        assert!(grads.get::<B, 5>(patch).is_some(), "{label}: no gradient reached the patch embedding");
        println!("{label}: {without} parameters without a gradient on both sides");
        assert!(compared >= 90, "{label}: {compared} compared");
    }
}

#[test]
fn a_frozen_backbone_gets_no_gradient_and_the_head_the_same() {
    let _rng = rng_lock();
    let mut model = seeded_build(&with_recompute(cfg("QwenOFT", "")), 4);
    model.qwen_vl_interface = model.qwen_vl_interface.no_grad();
    let (compared, _) = check("QwenOFT, VLM frozen", &model);
    let mut head = 0;
    model.action_model.visit(&mut CountFloat(&mut head));
    assert_eq!(compared, head, "only the head's parameters have gradients");
}

#[test]
fn recomputation_off_trains_through_one_backward_pass() {
    let _rng = rng_lock();
    let model = seeded_build(&cfg("QwenOFT", ""), 5);
    assert!(model.recomputed_step(&task(0), &|l| l.weighted_total(|_| 1.0)).is_none());
}

struct CountFloat<'a>(&'a mut usize);

impl ModuleVisitor<AB> for CountFloat<'_> {
    fn visit_float<const D: usize>(&mut self, _: &Param<Tensor<AB, D>>) {
        *self.0 += 1;
    }
}
