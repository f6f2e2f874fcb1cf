//! Parameter counts of the GR00T and PI heads at StarVLA's default sizes for Qwen3-VL-4B (hidden
//! 2560, 36 layers), counted from the lazily initialised parameters' shapes (nothing allocated),
//! and checked against the count StarVLA's QwenPI_v3 prints for that model.

use burn::backend::NdArray;
use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::Tensor;
use burn::tensor::backend::Backend;
use starvla_core::config::{ActionModelConfig, FlowConfig, TrainConfig};
use starvla_models::heads::{FlowMatchingHead, PiVariant, gr00t_head_config, pi_head_config};

type B = NdArray<f32>;

const QWEN3_VL_4B_HIDDEN: usize = 2560;
const QWEN3_VL_4B_LAYERS: usize = 36;

/// Counts parameters under each top-level field without materialising them.
struct Count {
    path: Vec<String>,
    total: usize,
    by_module: std::collections::BTreeMap<String, usize>,
}

impl<Bk: Backend> ModuleVisitor<Bk> for Count {
    fn enter_module(&mut self, name: &str, _container: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<Bk, D>>) {
        let n = param.lazy_shape().num_elements();
        self.total += n;
        let top = self.path.iter().find(|p| !p.is_empty() && p.as_str() != "FlowMatchingHead").cloned().unwrap_or_default();
        *self.by_module.entry(top).or_default() += n;
    }
}

fn count(head: &FlowMatchingHead<B>) -> Count {
    let mut c = Count { path: Vec::new(), total: 0, by_module: Default::default() };
    head.visit(&mut c);
    c
}

fn cfg(yaml: &str) -> TrainConfig {
    TrainConfig::from_yaml_str(yaml, "defaults.yaml").unwrap()
}

fn am(cfg: &TrainConfig) -> &ActionModelConfig {
    &cfg.framework.action_model
}

fn flow(cfg: &TrainConfig) -> &FlowConfig {
    cfg.framework.action_model.flow().expect("a flow framework")
}

fn report(label: &str, c: &Count) {
    let parts: Vec<String> = c.by_module.iter().map(|(k, v)| format!("{k} {v}")).collect();
    println!("{label}: {} parameters ({})", c.total, parts.join(", "));
}

#[test]
fn flow_heads_at_starvla_default_sizes() {
    let dev = Default::default();
    // QwenGR00T's defaults: DiT-B, 16 layers, output 1024, hidden 1024, state 7, action 7.
    let gr00t = cfg("framework: {name: QwenGR00T, action_model: {action_model_type: DiT-B, action_dim: 7, state_dim: 7, action_horizon: 8}}");
    let head = gr00t_head_config(am(&gr00t), flow(&gr00t), QWEN3_VL_4B_HIDDEN, "defaults.yaml").unwrap().init::<B>(&dev).unwrap();
    let c = count(&head);
    report("GR00T head (DiT-B, cross_attention_dim 2560)", &c);
    assert_eq!(head.width(), 768);
    assert_eq!(head.model.transformer_blocks.len(), 16);
    assert!(head.model.transformer_blocks[0].cross_attention && !head.model.transformer_blocks[1].cross_attention);

    // QwenPI on Qwen3-VL-4B: DiT at 2560 = 40 x 64, 36 layers.
    let pi = cfg("framework: {name: QwenPI, action_model: {action_model_type: LayerwiseFM, action_dim: 7, state_dim: 7, action_horizon: 16}}");
    let head =
        pi_head_config(am(&pi), flow(&pi), QWEN3_VL_4B_HIDDEN, QWEN3_VL_4B_LAYERS, PiVariant::Layerwise, "defaults.yaml").unwrap().init::<B>(&dev).unwrap();
    let c = count(&head);
    report("PI head (layer-wise, Qwen3-VL-4B)", &c);
    assert_eq!(head.width(), 2560);
    assert!(head.project_layers.is_empty());

    // QwenPI_v3 on Qwen3-VL-4B: StarVLA's docstring prints action_model 538,678,305 and
    // project_layers 94,593,024 for exactly this configuration.
    let v3 = cfg("framework: {name: QwenPI_v3, action_model: {action_model_type: LayerwiseFM, action_dim: 7, state_dim: 7, action_horizon: 16}}");
    let head = pi_head_config(am(&v3), flow(&v3), QWEN3_VL_4B_HIDDEN, QWEN3_VL_4B_LAYERS, PiVariant::V3, "defaults.yaml").unwrap().init::<B>(&dev).unwrap();
    let c = count(&head);
    report("PI_v3 head (projectors to 1024, Qwen3-VL-4B)", &c);
    assert_eq!(c.by_module.get("project_layers").copied(), Some(94_593_024));
    assert_eq!(c.total - 94_593_024, 538_678_305, "StarVLA's QwenPI_v3 action_model count");
    assert!(head.model.transformer_blocks.iter().all(|b| b.cross_attention));
}
