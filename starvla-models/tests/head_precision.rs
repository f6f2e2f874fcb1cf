//! An action head whose parameters are in another precision than the backbone's states and the
//! batch (bf16 beside a bf16 Qwen-VL on CUDA; here f64, which the CPU backend has, exercises the
//! same casts): the loss and the sampled actions equal the f32 head's on the same weights, stay
//! f32, and every parameter gets a gradient in its own dtype while the backbone's states get theirs
//! in f32.

use std::collections::BTreeMap;

use burn::backend::{Autodiff, NdArray};
use burn::module::{AutodiffModule, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::{Bool, DType, Distribution, Tensor};
use starvla_core::config::TrainConfig;
use starvla_core::head::ActionBatch;
use starvla_core::{ActionHead, BackboneOutput};
use starvla_models::heads::flow::FlowMatchingHead;
use starvla_models::heads::{OftHead, OftHeadConfig, PiVariant, gr00t_head_config, pi_head_config};
use starvla_models::qwen3_vl::weights::cast_module;

type AB = Autodiff<NdArray<f32>>;
type Inner = NdArray<f32>;

const HIDDEN: usize = 24;
const LAYERS: usize = 3;
const SEQ: usize = 7;
const BATCH: usize = 2;
const ACTION_DIM: usize = 5;
const STATE_DIM: usize = 3;

/// The states of `LAYERS + 1` layers `[B, SEQ, HIDDEN]` (f32, tracked), the second example left
/// padded by two tokens, OFT's placeholder `X` at positions 2..2+horizon.
fn backbone_output(horizon: usize) -> BackboneOutput<AB> {
    let dev = Default::default();
    let hidden_states = (0..=LAYERS).map(|_| Tensor::<AB, 3>::random([BATCH, SEQ, HIDDEN], Distribution::Normal(0.0, 1.0), &dev).require_grad()).collect();
    let mask = Tensor::<AB, 2, Bool>::from_data([[true; SEQ], [false, false, true, true, true, true, true]], &dev);
    let positions = vec![(2..2 + horizon).collect::<Vec<_>>(); BATCH];
    BackboneOutput { hidden_states, attention_mask: mask, named_positions: BTreeMap::from([("X".to_string(), positions)]) }
}

fn batch(horizon: usize, state: bool) -> ActionBatch<AB> {
    let dev = Default::default();
    let mut mask = vec![1.0f32; ACTION_DIM];
    mask[ACTION_DIM - 1] = 0.0; // one padded dimension
    ActionBatch {
        actions: Some(Tensor::random([BATCH, horizon, ACTION_DIM], Distribution::Uniform(-1.0, 1.0), &dev)),
        action_mask: Tensor::<AB, 1>::from_floats(mask.as_slice(), &dev).reshape([1, 1, ACTION_DIM]).repeat_dim(0, BATCH),
        state: state.then(|| Tensor::random([BATCH, 1, STATE_DIM], Distribution::Uniform(-1.0, 1.0), &dev)),
    }
}

fn scalar(t: Tensor<AB, 1>) -> f64 {
    assert_eq!(t.dtype(), DType::F32, "the loss is f32 whatever the head's precision");
    t.into_scalar() as f64
}

fn max_rel(a: Tensor<AB, 3>, b: Tensor<AB, 3>) -> f32 {
    assert_eq!(a.dtype(), DType::F32, "actions come back in f32");
    assert_eq!(b.dtype(), DType::F32, "actions come back in f32");
    let scale = b.clone().abs().max().into_scalar().max(1e-6);
    (a - b).abs().max().into_scalar() / scale
}

/// Checks every float parameter of a module against the gradients of a loss: it is in `dtype`
/// and has a gradient in `dtype`.
struct CheckParams<'a> {
    grads: &'a GradientsParams,
    dtype: DType,
    what: &'a str,
    /// Parameters the loss does not reach (PI decodes before the DiT's output projections).
    unused: &'a [ParamId],
    count: usize,
}

impl ModuleVisitor<AB> for CheckParams<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<AB, D>>) {
        let shape = param.lazy_shape();
        assert_eq!(param.val().dtype(), self.dtype, "{}: a parameter {shape:?} was not cast", self.what);
        if self.unused.contains(&param.id) {
            return;
        }
        let g = self.grads.get::<Inner, D>(param.id).unwrap_or_else(|| panic!("{}: parameter {shape:?} has no gradient", self.what));
        assert_eq!(g.dtype(), self.dtype, "{}: the gradient of {shape:?}", self.what);
        self.count += 1;
    }
}

/// Backpropagates `loss` of `module` (cast to f64): every parameter but `unused` has a gradient
/// in f64, and each of the backbone's states the head read has one in f32.
fn check_gradients<M: AutodiffModule<AB>>(module: &M, loss: Tensor<AB, 1>, out: &BackboneOutput<AB>, read: &[usize], unused: &[ParamId], what: &str) {
    let dtype = DType::F64;
    let grads = loss.backward();
    for &i in read {
        let g = out.hidden_states[i].grad(&grads).unwrap_or_else(|| panic!("{what}: no gradient reached hidden state {i}"));
        assert_eq!(g.dtype(), DType::F32, "{what}: the backbone's gradient is in its own dtype");
        assert!(g.abs().sum().into_scalar() > 0.0, "{what}: zero gradient at hidden state {i}");
    }
    let found = GradientsParams::from_grads::<AB, M>(grads, module);
    let mut check = CheckParams { grads: &found, dtype, what, unused, count: 0 };
    module.visit(&mut check);
    assert!(check.count > 4, "{what}: {} parameters", check.count);
}

fn flow_heads() -> Vec<(&'static str, FlowMatchingHead<AB>, usize)> {
    let dev = Default::default();
    let dit =
        "diffusion_model_cfg: {num_attention_heads: 2, attention_head_dim: 8, output_dim: 16, dropout: 0.0}, hidden_size: 32, num_target_vision_tokens: 3";
    let yaml = |name: &str, ty: &str| {
        format!(
            "framework: {{name: {name}, action_model: {{action_model_type: {ty}, action_dim: {ACTION_DIM}, state_dim: {STATE_DIM}, action_horizon: 4, {dit}}}}}"
        )
    };
    let gr00t = TrainConfig::from_yaml_str(&yaml("QwenGR00T", "DiT-B").replace("output_dim: 16", "output_dim: 16, num_layers: 2"), "gr00t.yaml").unwrap();
    let am = &gr00t.framework.action_model;
    let gr00t_head = gr00t_head_config(am, am.flow().unwrap(), HIDDEN, "gr00t.yaml").unwrap().init::<AB>(&dev).unwrap();
    // QwenPI_v3 at a DiT width other than the backbone's: the per-layer projectors run too.
    let v3 = TrainConfig::from_yaml_str(
        &yaml("QwenPI_v3", "LayerwiseFM").replace("attention_head_dim: 8", "attention_head_dim: 8, action_dit_hidden_dim: 16"),
        "v3.yaml",
    )
    .unwrap();
    let am = &v3.framework.action_model;
    let v3_head = pi_head_config(am, am.flow().unwrap(), HIDDEN, LAYERS, PiVariant::V3, "v3.yaml").unwrap().init::<AB>(&dev).unwrap();
    assert!(!v3_head.project_layers.is_empty());
    vec![("GR00T", gr00t_head, 1), ("PI_v3", v3_head, LAYERS)]
}

#[test]
fn flow_heads_in_another_precision_match_the_f32_head() {
    for (what, head, read) in flow_heads() {
        let horizon = head.settings.action_horizon;
        let out = backbone_output(horizon);
        let batch = batch(horizon, true);
        // Cast first: a parameter initialises lazily, so a clone taken before would draw its own.
        let wide = cast_module(head, DType::F64);
        let head = cast_module(wide.clone(), DType::F32);
        assert_eq!((wide.dtype(), head.dtype()), (DType::F64, DType::F32));
        let actions = batch.actions.clone().unwrap();
        let noise = Tensor::<AB, 3>::random(actions.shape(), Distribution::Normal(0.0, 1.0), &Default::default());
        let t = [0.25f32, 0.875];
        let loss = |h: &FlowMatchingHead<AB>| {
            let cond = h.condition(&out, &batch).unwrap();
            h.loss_at(actions.clone(), noise.clone(), &t, &cond).unwrap()
        };
        let (narrow_loss, wide_loss) = (scalar(loss(&head)), scalar(loss(&wide)));
        eprintln!("{what}: loss f32 head {narrow_loss:.7}, f64 head {wide_loss:.7}");
        assert!((narrow_loss - wide_loss).abs() <= 1e-5 * narrow_loss.abs().max(1.0), "{what}: {narrow_loss} vs {wide_loss}");
        let sample = |h: &FlowMatchingHead<AB>| h.euler_from(noise.clone(), &h.condition(&out, &batch).unwrap()).unwrap();
        let rel = max_rel(sample(&wide), sample(&head));
        eprintln!("{what}: sampled actions, max relative difference {rel:.2e}");
        assert!(rel < 1e-4, "{what}: sampled actions differ by {rel}");
        let first_read = LAYERS + 1 - read;
        let unused: Vec<ParamId> = if wide.settings.pre_output {
            let (p1, p2) = (&wide.model.proj_out_1, &wide.model.proj_out_2);
            [p1, p2].into_iter().flat_map(|l| [Some(l.weight.id), l.bias.as_ref().map(|b| b.id)]).flatten().collect()
        } else {
            Vec::new()
        };
        check_gradients(&wide, loss(&wide), &out, &(first_read..=LAYERS).collect::<Vec<_>>(), &unused, what);
        // The training loss (the backend's noise and times, repeated copies) runs too.
        let cond = wide.condition(&out, &batch).unwrap();
        let l = wide.flow_loss(&cond, &actions).unwrap();
        assert!(scalar(l).is_finite());
    }
}

#[test]
fn oft_head_in_another_precision_matches_the_f32_head() {
    let dev = Default::default();
    let horizon = 3;
    let head: OftHead<AB> = OftHeadConfig::new(HIDDEN, 2 * HIDDEN, ACTION_DIM, horizon).with_placeholder("X".into()).init(&dev);
    let wide = cast_module(head, DType::F64);
    let head = cast_module(wide.clone(), DType::F32);
    let out = backbone_output(horizon);
    let batch = batch(horizon, false);
    let loss = |h: &OftHead<AB>| -> Tensor<AB, 1> { h.loss(&out, &batch).unwrap().action_loss().unwrap().clone() };
    let (narrow_loss, wide_loss) = (scalar(loss(&head)), scalar(loss(&wide)));
    assert!((narrow_loss - wide_loss).abs() <= 1e-5 * narrow_loss.abs().max(1.0), "OFT: {narrow_loss} vs {wide_loss}");
    let rel = max_rel(wide.sample(&out, &batch).unwrap(), head.sample(&out, &batch).unwrap());
    assert!(rel < 1e-5, "OFT: actions differ by {rel}");
    check_gradients(&wide, loss(&wide), &out, &[LAYERS], &[], "OFT");
    // An f32 head reading states of another dtype (a bf16 backbone's, here f64) casts them too.
    let f64_out = BackboneOutput { hidden_states: out.hidden_states.iter().map(|h| h.clone().cast(DType::F64)).collect(), ..out.clone() };
    let rel = max_rel(head.sample(&f64_out, &batch).unwrap(), head.sample(&out, &batch).unwrap());
    assert!(rel < 1e-6, "OFT on f64 states: {rel}");
}

/// `framework.action_model.use_bf16` is a shared key of every head; on a backend without bf16 the
/// head stays f32 (as the backbone does), so a shipped config runs on the CPU unchanged.
#[test]
fn use_bf16_is_a_key_of_every_head_and_falls_back_to_f32_here() {
    for (name, ty) in [("QwenOFT", "MLP"), ("QwenGR00T", "DiT-B"), ("QwenPI", "LayerwiseFM"), ("QwenFast", "FAST")] {
        let yaml = format!("framework: {{name: {name}, action_model: {{action_model_type: {ty}, use_bf16: true}}}}");
        let cfg = TrainConfig::from_yaml_str(&yaml, "bf16.yaml").unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(cfg.framework.action_model.use_bf16, Some(true), "{name}");
    }
    let vit = "framework: {name: VitOFT, vit: {image_size: 16, patch_size: 8, hidden_size: 16, num_layers: 1, num_heads: 2, intermediate_size: 32}, action_model: {action_dim: 4, action_horizon: 2, use_bf16: true}}";
    let cfg = TrainConfig::from_yaml_str(vit, "vit.yaml").unwrap();
    let ctx = starvla_models::frameworks::BuildContext::of(&cfg);
    let fw = starvla_models::frameworks::build_framework::<AB>(&cfg.framework, &ctx, &Default::default()).unwrap();
    assert_eq!(fw.action_model.oft().unwrap().fc1.weight.val().dtype(), DType::F32, "NdArray has no bf16: the head stays f32");
}
