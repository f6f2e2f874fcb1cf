//! Frameworks: a backbone and an action head composed behind the one I/O contract, chosen by
//! `framework.name` through [`registry`]. A new composition is one builder function and one
//! registry line.

use std::marker::PhantomData;

use burn::module::Module;
use burn::module::ModuleDisplay;
use burn::tensor::{Device, Tensor, backend::Backend};
use starvla_core::config::TrainConfig;
use starvla_core::example::validate_batch;
use starvla_core::head::ActionBatch;
use starvla_core::registry::Registry;
use starvla_core::{ActionHead, Backbone, BackboneRequest, Example, Framework, Losses, Result};

use crate::heads::flow::RtcOptions;
use crate::heads::{FlowMatchingHead, OftHead, OftHeadConfig, PiVariant, gr00t_head_config, pi_head_config};
use crate::vit::{VitBackbone, VitBackboneConfig};

/// A backbone (`qwen_vl_interface`, StarVLA's attribute name, so its `learning_rate` and
/// `freeze_modules` paths apply unchanged) plus an action head (`action_model`).
#[derive(Module, Debug)]
pub struct Vla<B: Backend, V, H> {
    pub qwen_vl_interface: V,
    pub action_model: H,
    pub action_horizon: usize,
    pub action_dim: usize,
    pub state_dim: Option<usize>,
    pub name: String,
    pub phantom: PhantomData<B>,
}

impl<B: Backend, V: Backbone<B> + Module<B> + ModuleDisplay, H: ActionHead<B> + Module<B> + ModuleDisplay> Vla<B, V, H> {
    fn device(&self) -> B::Device {
        self.devices().into_iter().next().unwrap_or_default()
    }

    fn run(&self, examples: &[Example], training: bool) -> Result<(starvla_core::BackboneOutput<B>, ActionBatch<B>)> {
        validate_batch(examples)?;
        let prompt_suffixes = examples
            .iter()
            .map(|ex| self.action_model.prompt_suffix(ex))
            .collect::<Result<Vec<_>>>()?;
        let request = BackboneRequest {
            examples,
            prompt_suffixes,
            named_tokens: self.action_model.named_tokens(),
        };
        let out = self.qwen_vl_interface.encode(&request)?;
        let batch = ActionBatch::from_examples(
            examples,
            self.action_horizon,
            self.action_dim,
            self.state_dim,
            training,
            &self.device(),
        )?;
        Ok((out, batch))
    }
}

impl<B: Backend, V: Backbone<B> + Module<B> + ModuleDisplay, H: ActionHead<B> + Module<B> + ModuleDisplay> Framework<B> for Vla<B, V, H> {
    fn name(&self) -> &str {
        &self.name
    }

    fn action_horizon(&self) -> usize {
        self.action_horizon
    }

    fn action_dim(&self) -> usize {
        self.action_dim
    }

    fn forward(&self, examples: &[Example]) -> Result<Losses<B>> {
        let (out, batch) = self.run(examples, true)?;
        self.action_model.loss(&out, &batch)
    }

    fn predict_action(&self, examples: &[Example]) -> Result<Tensor<B, 3>> {
        let (out, batch) = self.run(examples, false)?;
        self.action_model.sample(&out, &batch)
    }
}

/// Every composition, as one module type the trainer and the server can hold.
#[derive(Module, Debug)]
pub enum AnyFramework<B: Backend> {
    /// `VitOFT`: the small ViT backbone with the OFT head.
    VitOft(Vla<B, VitBackbone<B>, OftHead<B>>),
    /// `VitGR00T`: the small ViT backbone with the GR00T flow-matching DiT head (GR00T N1.5).
    VitGr00t(Vla<B, VitBackbone<B>, FlowMatchingHead<B>>),
    /// `VitPI` (alias `VitFM`) and `VitPI_v3`: the small ViT backbone with StarVLA's layer-wise
    /// cross-DiT flow-matching head (pi0-style flow matching).
    VitPi(Vla<B, VitBackbone<B>, FlowMatchingHead<B>>),
}

macro_rules! delegate {
    ($self:ident, $f:ident => $body:expr) => {
        match $self {
            AnyFramework::VitOft($f) => $body,
            AnyFramework::VitGr00t($f) => $body,
            AnyFramework::VitPi($f) => $body,
        }
    };
}

impl<B: Backend> Framework<B> for AnyFramework<B> {
    fn name(&self) -> &str {
        delegate!(self, f => f.name())
    }
    fn action_horizon(&self) -> usize {
        delegate!(self, f => f.action_horizon())
    }
    fn action_dim(&self) -> usize {
        delegate!(self, f => f.action_dim())
    }
    fn forward(&self, examples: &[Example]) -> Result<Losses<B>> {
        delegate!(self, f => f.forward(examples))
    }
    fn predict_action(&self, examples: &[Example]) -> Result<Tensor<B, 3>> {
        delegate!(self, f => f.predict_action(examples))
    }
}

/// Builds a framework from the config on a device.
pub type Builder<B> = fn(&TrainConfig, &Device<B>) -> Result<AnyFramework<B>>;

/// The registry of frameworks by `framework.name`.
pub fn registry<B: Backend>() -> Registry<Builder<B>> {
    Registry::new("framework")
        .register("VitOFT", build_vit_oft::<B> as Builder<B>)
        .register("VitGR00T", build_vit_gr00t::<B> as Builder<B>)
        .register("VitPI", build_vit_pi::<B> as Builder<B>)
        .register("VitPI_v3", build_vit_pi_v3::<B> as Builder<B>)
        .alias("VitFM", "VitPI")
}

/// Builds the framework `cfg.framework.name` names.
pub fn build<B: Backend>(cfg: &TrainConfig, device: &B::Device) -> Result<AnyFramework<B>> {
    (registry::<B>().get(&cfg.framework.name)?)(cfg, device)
}

/// The ViT backbone's config from `framework.vit` (presets for absent fields).
fn vit_config(cfg: &TrainConfig, special_tokens: Vec<String>) -> VitBackboneConfig {
    let v = cfg.framework.vit.clone().unwrap_or_default();
    let d = VitBackboneConfig::tiny();
    VitBackboneConfig::new()
        .with_image_size(v.image_size.unwrap_or(d.image_size))
        .with_patch_size(v.patch_size.unwrap_or(d.patch_size))
        .with_num_cameras(v.num_cameras.unwrap_or(d.num_cameras))
        .with_hidden_size(v.hidden_size.unwrap_or(d.hidden_size))
        .with_num_layers(v.num_layers.unwrap_or(d.num_layers))
        .with_num_heads(v.num_heads.unwrap_or(d.num_heads))
        .with_intermediate_size(v.intermediate_size.unwrap_or(d.intermediate_size))
        .with_max_text_len(v.max_text_len.unwrap_or(d.max_text_len))
        .with_special_tokens(special_tokens)
}

fn build_vit_oft<B: Backend>(cfg: &TrainConfig, device: &B::Device) -> Result<AnyFramework<B>> {
    let am = &cfg.framework.action_model;
    let horizon = am.horizon_or(8);
    let action_dim = am.padded_action_dim();
    let head_cfg = OftHeadConfig::new(0, 0, action_dim, horizon);
    let backbone = vit_config(cfg, vec![head_cfg.placeholder.clone()]).init::<B>(device)?;
    let h = backbone.hidden_size();
    let head = OftHeadConfig::new(h, am.action_hidden_dim.unwrap_or(2 * h), action_dim, horizon).init(device);
    Ok(AnyFramework::VitOft(Vla {
        qwen_vl_interface: backbone,
        action_model: head,
        action_horizon: horizon,
        action_dim,
        state_dim: None,
        name: "VitOFT".into(),
        phantom: PhantomData,
    }))
}

/// A backbone + flow head framework from the head's config.
fn flow_vla<B: Backend, V>(backbone: V, head: FlowMatchingHead<B>, name: &str) -> Vla<B, V, FlowMatchingHead<B>> {
    let s = head.settings.clone();
    let state_dim = head.state_encoder.as_ref().map(|m| m.layer1.weight.dims()[0]);
    Vla {
        qwen_vl_interface: backbone,
        action_model: head,
        action_horizon: s.action_horizon,
        action_dim: s.action_dim,
        state_dim,
        name: name.into(),
        phantom: PhantomData,
    }
}

/// **VitGR00T**: GR00T N1.5's flow-matching DiT expert (StarVLA's `QwenGR00T` head) on the small
/// ViT backbone: the DiT cross-attends the backbone's last layer; see [`crate::heads::gr00t`].
fn build_vit_gr00t<B: Backend>(cfg: &TrainConfig, device: &B::Device) -> Result<AnyFramework<B>> {
    let backbone = vit_config(cfg, Vec::new()).init::<B>(device)?;
    let head = gr00t_head_config(cfg, backbone.hidden_size())?.init(device)?;
    Ok(AnyFramework::VitGr00t(flow_vla(backbone, head, "VitGR00T")))
}

fn build_vit_pi_variant<B: Backend>(cfg: &TrainConfig, device: &B::Device, variant: PiVariant, name: &str) -> Result<AnyFramework<B>> {
    let backbone = vit_config(cfg, Vec::new()).init::<B>(device)?;
    let head = pi_head_config(cfg, backbone.hidden_size(), backbone.num_layers(), variant)?.init(device)?;
    Ok(AnyFramework::VitPi(flow_vla(backbone, head, name)))
}

/// **VitPI**: StarVLA's layer-wise cross-DiT (`QwenPI`/`QwenFM`; pi0-style flow matching) on the
/// small ViT backbone: DiT block `i` attends backbone layer `i`; see [`crate::heads::pi`].
fn build_vit_pi<B: Backend>(cfg: &TrainConfig, device: &B::Device) -> Result<AnyFramework<B>> {
    build_vit_pi_variant(cfg, device, PiVariant::Layerwise, "VitPI")
}

/// **VitPI_v3**: `QwenPI_v3`'s head (per-layer projectors, all-cross-attention DiT) on the small
/// ViT backbone.
fn build_vit_pi_v3<B: Backend>(cfg: &TrainConfig, device: &B::Device) -> Result<AnyFramework<B>> {
    build_vit_pi_variant(cfg, device, PiVariant::V3, "VitPI_v3")
}

impl<B: Backend, V: Backbone<B> + Module<B> + ModuleDisplay> Vla<B, V, FlowMatchingHead<B>> {
    /// Real-time chunking (StarVLA's `predict_action_realtime`): samples the next chunk
    /// conditioned on `prev` `[B, T' <= T, D]`, the previous chunk in normalised units, whose first
    /// `opts.inference_delay` actions are being executed. Any backend runs
    /// `RtcMode::SimulatedDelay`; `RtcMode::Guided` (ΠGDM) needs
    /// [`Self::predict_action_realtime_guided`] on an autodiff backend.
    pub fn predict_action_realtime(&self, examples: &[Example], prev: &Tensor<B, 3>, opts: &RtcOptions) -> Result<Tensor<B, 3>> {
        let (out, batch) = self.run(examples, false)?;
        self.action_model.sample_realtime(&out, &batch, prev, opts)
    }
}

impl<B: burn::tensor::backend::AutodiffBackend, V: Backbone<B> + Module<B> + ModuleDisplay> Vla<B, V, FlowMatchingHead<B>> {
    /// [`Self::predict_action_realtime`] with ΠGDM guidance available.
    pub fn predict_action_realtime_guided(&self, examples: &[Example], prev: &Tensor<B, 3>, opts: &RtcOptions) -> Result<Tensor<B, 3>> {
        let (out, batch) = self.run(examples, false)?;
        self.action_model.sample_realtime_guided(&out, &batch, prev, opts)
    }
}
