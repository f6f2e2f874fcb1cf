//! Frameworks: a backbone and an action head composed behind the one I/O contract, chosen by
//! `framework.name` through [`registry`]. A new composition is one builder function and one
//! registry line.

use std::marker::PhantomData;

use burn::module::Module;
use burn::module::ModuleDisplay;
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::tensor::backend::AutodiffBackend;
use burn::tensor::{Device, Tensor, backend::Backend};
use starvla_core::config::TrainConfig;
use starvla_core::example::validate_batch;
use starvla_core::head::ActionBatch;
use starvla_core::recompute::{GradientSink, Objective, RecomputedTraining};
use starvla_core::registry::Registry;
use starvla_core::{ActionHead, Backbone, BackboneRequest, Example, Framework, Losses, Result};

use crate::heads::fast::{FastTokenizer, QwenFast};
use crate::heads::flow::RtcOptions;
use crate::heads::{FlowMatchingHead, OftHead, OftHeadConfig, PiVariant, gr00t_head_config, pi_head_config};
use crate::qwen3_vl::{Precision, QwenBackbone};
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

    /// The backbone's pass over raw examples with the head's prompt additions: what `forward`
    /// and `predict_action` start with (the VLM's prefill).
    pub fn encode(&self, examples: &[Example]) -> Result<starvla_core::BackboneOutput<B>> {
        validate_batch(examples)?;
        let prompt_suffixes = examples.iter().map(|ex| self.action_model.prompt_suffix(ex)).collect::<Result<Vec<_>>>()?;
        let request = BackboneRequest { examples, prompt_suffixes, named_tokens: self.action_model.named_tokens() };
        self.qwen_vl_interface.encode(&request)
    }

    fn run(&self, examples: &[Example], training: bool) -> Result<(starvla_core::BackboneOutput<B>, ActionBatch<B>)> {
        let out = self.encode(examples)?;
        let batch = ActionBatch::from_examples(examples, self.action_horizon, self.action_dim, self.state_dim, training, &self.device())?;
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

    fn vlm_loss(&self, conversations: &[starvla_core::Conversation]) -> Result<Tensor<B, 1>> {
        self.qwen_vl_interface.lm_loss(conversations).map_err(|e| match e {
            starvla_core::Error::Unsupported(m) => starvla_core::Error::Unsupported(format!("framework `{}`: {m}", self.name)),
            other => other,
        })
    }
}

impl<AB: AutodiffBackend, H: ActionHead<AB> + Module<AB> + ModuleDisplay> Vla<AB, QwenBackbone<AB>, H> {
    /// [`Framework::forward`] and the backward pass of `objective`, the backbone's activations
    /// recomputed layer by layer (`framework.qwenvl.enable_gradient_checkpointing`).
    fn recomputed_loss(&self, examples: &[Example], objective: Objective<'_, AB>, sink: GradientSink<'_, AB>) -> Result<Losses<AB>> {
        validate_batch(examples)?;
        let prompt_suffixes = examples.iter().map(|ex| self.action_model.prompt_suffix(ex)).collect::<Result<Vec<_>>>()?;
        let request = BackboneRequest { examples, prompt_suffixes, named_tokens: self.action_model.named_tokens() };
        let batch = ActionBatch::from_examples(examples, self.action_horizon, self.action_dim, self.state_dim, true, &self.device())?;
        self.qwen_vl_interface.train_recomputed(
            &request,
            |out| {
                let losses = self.action_model.loss(out, &batch)?;
                let total = objective(&losses)?;
                Ok((losses, total))
            },
            sink,
        )
    }
}

/// Every composition, as one module type the trainer and the server can hold.
#[derive(Module, Debug)]
pub enum AnyFramework<B: Backend> {
    /// `VitOFT`: the small ViT backbone with the OFT head (OpenVLA-OFT, Kim et al. 2025: parallel
    /// decoding of the chunk from placeholder tokens, L1 regression); the same head code as
    /// `QwenOFT`, proving it runs on any backbone.
    VitOft(Vla<B, VitBackbone<B>, OftHead<B>>),
    /// `QwenOFT`: Qwen3-VL with the OFT head (OpenVLA-OFT, Kim et al. 2025): the prompt ends in
    /// `T` copies of StarVLA's placeholder "🔍"; the last layer's hidden states there go through
    /// the per-token MLPResNet to the `T` actions, trained with L1. With
    /// `datasets.vla_data.include_state` the state is written into the prompt as 256-bin text
    /// (pi0.5 style, [`crate::heads::oft::state_text`]). The same head code as `VitOFT`.
    QwenOft(Vla<B, QwenBackbone<B>, OftHead<B>>),
    /// `QwenFast`: Qwen3-VL answering with FAST action tokens (Pertsch et al. 2025, pi0-FAST);
    /// see [`crate::heads::fast::qwen_fast`].
    QwenFast(QwenFast<B>),
    /// `VitGR00T`: the small ViT backbone with the GR00T flow-matching DiT head (NVIDIA GR00T N1 /
    /// N1.5, 2025: a DiT action expert denoising the chunk by flow matching while cross-attending
    /// the backbone's last layer); the same head code as `QwenGR00T`.
    VitGr00t(Vla<B, VitBackbone<B>, FlowMatchingHead<B>>),
    /// `VitPI` (alias `VitFM`) and `VitPI_v3`: the small ViT backbone with StarVLA's layer-wise
    /// cross-DiT flow-matching head (pi0-style flow matching, Black et al. 2024: DiT block `i`
    /// attends backbone layer `i`); the same head code as `QwenPI`.
    VitPi(Vla<B, VitBackbone<B>, FlowMatchingHead<B>>),
    /// `QwenGR00T`: Qwen3-VL with the GR00T flow-matching DiT head (GR00T N1.5's dual system:
    /// the VLM is System 2, the DiT action expert System 1 cross-attending its last layer). Tokens
    /// `[state? | 32 future tokens | T action tokens]`, Beta(1.5, 1) flow times, Euler inference
    /// (NVIDIA, "GR00T N1: An Open Foundation Model for Generalist Humanoid Robots", 2025).
    QwenGr00t(Vla<B, QwenBackbone<B>, FlowMatchingHead<B>>),
    /// `QwenPI` (alias `QwenFM`) and `QwenPI_v3`: Qwen3-VL with StarVLA's layer-wise cross-DiT
    /// (pi0-style flow matching, Black et al. 2024, "pi0: A Vision-Language-Action Flow Model
    /// for General Robot Control"; DiT block `i` attends LLM layer `i`, width = the LLM's). The v3
    /// variant adds per-layer LayerNorm+Linear projectors and all-cross attention. Real-time
    /// chunking (Black et al. 2025) is an inference option.
    QwenPi(Vla<B, QwenBackbone<B>, FlowMatchingHead<B>>),
}

macro_rules! delegate {
    ($self:ident, $f:ident => $body:expr) => {
        match $self {
            AnyFramework::VitOft($f) => $body,
            AnyFramework::QwenOft($f) => $body,
            AnyFramework::QwenFast($f) => $body,
            AnyFramework::VitGr00t($f) => $body,
            AnyFramework::VitPi($f) => $body,
            AnyFramework::QwenGr00t($f) => $body,
            AnyFramework::QwenPi($f) => $body,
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
    fn vlm_loss(&self, conversations: &[starvla_core::Conversation]) -> Result<Tensor<B, 1>> {
        delegate!(self, f => f.vlm_loss(conversations))
    }
}

/// Which backbone a framework is built on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackboneKind {
    /// Qwen3-VL: any number of images per example, placed in the prompt.
    Qwen3Vl,
    /// The small ViT: a fixed number of camera views (`framework.vit.num_cameras`).
    Vit,
}

impl<B: Backend> AnyFramework<B> {
    /// The backbone this framework is built on (from its variant, not its name).
    pub fn backbone_kind(&self) -> BackboneKind {
        match self {
            AnyFramework::VitOft(_) | AnyFramework::VitGr00t(_) | AnyFramework::VitPi(_) => BackboneKind::Vit,
            AnyFramework::QwenOft(_) | AnyFramework::QwenFast(_) | AnyFramework::QwenGr00t(_) | AnyFramework::QwenPi(_) => BackboneKind::Qwen3Vl,
        }
    }
}

/// The Qwen frameworks with an action head recompute their backbone's activations when
/// `framework.qwenvl.enable_gradient_checkpointing` is on; the others (and QwenFast, whose loss
/// is the language model's) train through one backward pass.
impl<AB: AutodiffBackend> RecomputedTraining<AB> for AnyFramework<AB> {
    fn recomputed_step(&self, examples: &[Example], objective: Objective<'_, AB>) -> Option<Result<(Losses<AB>, GradientsParams)>> {
        let mut acc = GradientsAccumulator::<Self>::new();
        let mut sink = |grads: AB::Gradients| acc.accumulate::<AB>(self, GradientsParams::from_grads(grads, self));
        let losses = match self {
            AnyFramework::QwenOft(f) if f.qwen_vl_interface.gradient_checkpointing => f.recomputed_loss(examples, objective, &mut sink),
            AnyFramework::QwenGr00t(f) | AnyFramework::QwenPi(f) if f.qwen_vl_interface.gradient_checkpointing => {
                f.recomputed_loss(examples, objective, &mut sink)
            }
            _ => return None,
        };
        Some(losses.map(|l| (l, acc.grads())))
    }
}

/// Builds a framework from the config on a device.
pub type Builder<B> = fn(&TrainConfig, &Device<B>) -> Result<AnyFramework<B>>;

/// The registry of frameworks by `framework.name`.
pub fn registry<B: Backend>() -> Registry<Builder<B>> {
    Registry::new("framework")
        .register("VitOFT", build_vit_oft::<B> as Builder<B>)
        .register("QwenOFT", build_qwen_oft::<B> as Builder<B>)
        .register("QwenFast", build_qwen_fast::<B> as Builder<B>)
        .register("VitGR00T", build_vit_gr00t::<B> as Builder<B>)
        .register("VitPI", build_vit_pi::<B> as Builder<B>)
        .register("VitPI_v3", build_vit_pi_v3::<B> as Builder<B>)
        .alias("VitFM", "VitPI")
        .register("QwenGR00T", build_qwen_gr00t::<B> as Builder<B>)
        .register("QwenPI", build_qwen_pi::<B> as Builder<B>)
        .register("QwenPI_v3", build_qwen_pi_v3::<B> as Builder<B>)
        .alias("QwenFM", "QwenPI")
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

/// OFT writes the state into the prompt as text whenever the data carries one (StarVLA's
/// `"state" in examples[0]`), i.e. when `datasets.vla_data.include_state` is on.
fn oft_state_as_text(cfg: &TrainConfig) -> bool {
    cfg.datasets.vla_data.as_ref().is_some_and(|v| v.include_state)
}

fn build_vit_oft<B: Backend>(cfg: &TrainConfig, device: &B::Device) -> Result<AnyFramework<B>> {
    let am = &cfg.framework.action_model;
    let horizon = am.horizon_or(8);
    let action_dim = am.padded_action_dim();
    let head_cfg = OftHeadConfig::new(0, 0, action_dim, horizon);
    let backbone = vit_config(cfg, vec![head_cfg.placeholder.clone()]).init::<B>(device)?;
    let h = backbone.hidden_size();
    let head = OftHeadConfig::new(h, am.action_hidden_dim.unwrap_or(2 * h), action_dim, horizon).with_state_as_text(oft_state_as_text(cfg)).init(device);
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

/// The placeholder StarVLA's QwenOFT repeats `T` times; its first token id marks the positions.
pub const QWEN_OFT_PLACEHOLDER: &str = "🔍";

/// The Qwen3-VL backbone `framework.qwenvl` describes: `base_vlm` is a local HF snapshot
/// directory, loaded with its weights, or with random weights when `random_init` is set;
/// `use_bf16` picks bf16 parameters; `vl_hidden_dim` / `num_vl_layers` are taken from the snapshot (a
/// disagreeing value is warned about, as StarVLA overwrites it); `datasets.vla_data.CoT_prompt` is the prompt template.
pub fn qwen_backbone<B: Backend>(cfg: &TrainConfig, device: &B::Device) -> Result<QwenBackbone<B>> {
    let file = "config";
    let q = cfg
        .framework
        .qwenvl
        .as_ref()
        .ok_or_else(|| starvla_core::Error::config(file, "framework.qwenvl", format!("{} needs a Qwen-VL backbone", cfg.framework.name)))?;
    let dir = q
        .base_vlm
        .as_ref()
        .ok_or_else(|| starvla_core::Error::config(file, "framework.qwenvl.base_vlm", "is missing: set it to a local HF snapshot directory"))?;
    let precision = backbone_precision::<B>(q.use_bf16.unwrap_or(false), device);
    let dir = std::path::Path::new(dir);
    let backbone =
        if q.random_init.unwrap_or(false) { QwenBackbone::random_from_dir(dir, precision, device)? } else { QwenBackbone::from_dir(dir, precision, device)? };
    // StarVLA overwrites these keys with the loaded model's sizes (its own LIBERO config says
    // 2048 for the 4B model's 2560), so a disagreeing value is reported, not fatal.
    for (key, given, actual) in [
        ("framework.qwenvl.vl_hidden_dim", q.vl_hidden_dim, backbone.hidden_size()),
        ("framework.qwenvl.num_vl_layers", q.num_vl_layers, backbone.num_layers()),
    ] {
        if let Some(g) = given
            && g != actual
        {
            eprintln!("starvla: warning: {key} is {g}, the snapshot `{}` has {actual}; using {actual} as StarVLA does", dir.display());
        }
    }
    let cot = cfg.datasets.vla_data.as_ref().and_then(|v| v.cot_prompt.clone());
    Ok(backbone.with_cot_prompt(cot).with_gradient_checkpointing(q.enable_gradient_checkpointing.unwrap_or(false)))
}

/// `framework.qwenvl.use_bf16` on a backend that has bf16 (CUDA); f32 elsewhere. Every shipped
/// Qwen config and StarVLA's own keep `use_bf16: true`, so the CPU backend (burn-ndarray has no
/// bf16 tensors) runs them in f32 and says so once per process rather than failing.
pub fn backbone_precision<B: Backend>(use_bf16: bool, device: &B::Device) -> Precision {
    if !use_bf16 {
        return Precision::F32;
    }
    if B::supports_dtype(device, burn::tensor::DType::BF16) {
        return Precision::Bf16;
    }
    static SAID: std::sync::Once = std::sync::Once::new();
    SAID.call_once(|| eprintln!("starvla: note: framework.qwenvl.use_bf16 is true, but this backend has no bf16 tensors; the Qwen-VL backbone runs in f32"));
    Precision::F32
}

fn build_qwen_oft<B: Backend>(cfg: &TrainConfig, device: &B::Device) -> Result<AnyFramework<B>> {
    let am = &cfg.framework.action_model;
    let horizon = am.horizon_or(8);
    let action_dim = am.padded_action_dim();
    let backbone = qwen_backbone::<B>(cfg, device)?;
    let h = backbone.hidden_size();
    let head = OftHeadConfig::new(h, am.action_hidden_dim.unwrap_or(2 * h), action_dim, horizon)
        .with_placeholder(QWEN_OFT_PLACEHOLDER.to_string())
        .with_state_as_text(oft_state_as_text(cfg))
        .init(device);
    Ok(AnyFramework::QwenOft(Vla {
        qwen_vl_interface: backbone,
        action_model: head,
        action_horizon: horizon,
        action_dim,
        state_dim: None,
        name: "QwenOFT".into(),
        phantom: PhantomData,
    }))
}

fn build_qwen_fast<B: Backend>(cfg: &TrainConfig, device: &B::Device) -> Result<AnyFramework<B>> {
    let am = &cfg.framework.action_model;
    // StarVLA's QwenFast default chunk.
    let horizon = am.horizon_or(16);
    let action_dim = am.padded_action_dim();
    let backbone = qwen_backbone::<B>(cfg, device)?;
    if backbone.gradient_checkpointing {
        eprintln!(
            "starvla: note: framework.qwenvl.enable_gradient_checkpointing: QwenFast's loss is the language model's own; it trains with every activation kept"
        );
    }
    let mut fast = QwenFast::new(backbone, horizon, action_dim)?;
    if let Some(dir) = &am.fast_tokenizer {
        let tok = FastTokenizer::from_dir(std::path::Path::new(dir), horizon, action_dim)?;
        fast = fast.with_action_tokenizer(tok)?;
    }
    Ok(AnyFramework::QwenFast(fast))
}

impl<B: Backend> AnyFramework<B> {
    /// Prepares a framework whose tokenisation is learned from the data before training: QwenFast
    /// without a loaded tokenizer fits its BPE on these training examples' action chunks and
    /// saves it under `dir` (the run directory's `fast_tokenizer/`). Others: nothing to do.
    pub fn fit_to_data(self, examples: &[Example], dir: &std::path::Path) -> Result<Self> {
        match self {
            AnyFramework::QwenFast(f) if f.action_tokenizer.is_none() => {
                let f = f.fit_action_tokenizer(examples)?;
                f.save_action_tokenizer(&dir.join("fast_tokenizer"))?;
                Ok(AnyFramework::QwenFast(f))
            }
            other => Ok(other),
        }
    }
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

/// **QwenGR00T**: GR00T N1.5's flow-matching DiT expert on Qwen3-VL's last layer.
fn build_qwen_gr00t<B: Backend>(cfg: &TrainConfig, device: &B::Device) -> Result<AnyFramework<B>> {
    let backbone = qwen_backbone::<B>(cfg, device)?;
    let head = gr00t_head_config(cfg, backbone.hidden_size())?.init(device)?;
    Ok(AnyFramework::QwenGr00t(flow_vla(backbone, head, "QwenGR00T")))
}

fn build_qwen_pi_variant<B: Backend>(cfg: &TrainConfig, device: &B::Device, variant: PiVariant, name: &str) -> Result<AnyFramework<B>> {
    let backbone = qwen_backbone::<B>(cfg, device)?;
    let head = pi_head_config(cfg, backbone.hidden_size(), backbone.num_layers(), variant)?.init(device)?;
    Ok(AnyFramework::QwenPi(flow_vla(backbone, head, name)))
}

/// **QwenPI** / **QwenFM**: StarVLA's layer-wise cross-DiT on Qwen3-VL (block `i` attends LLM
/// layer `i` of the last `L`).
fn build_qwen_pi<B: Backend>(cfg: &TrainConfig, device: &B::Device) -> Result<AnyFramework<B>> {
    build_qwen_pi_variant(cfg, device, PiVariant::Layerwise, "QwenPI")
}

/// **QwenPI_v3**: per-layer LayerNorm+Linear projectors to 1024, all-cross-attention DiT.
fn build_qwen_pi_v3<B: Backend>(cfg: &TrainConfig, device: &B::Device) -> Result<AnyFramework<B>> {
    build_qwen_pi_variant(cfg, device, PiVariant::V3, "QwenPI_v3")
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

#[cfg(test)]
mod tests {
    /// The config refuses every name outside `BUILT_FRAMEWORKS` before the registry is asked, so the
    /// two lists must be the same.
    #[test]
    fn the_registry_builds_exactly_the_frameworks_the_config_accepts() {
        let names = super::registry::<burn::backend::NdArray<f32>>().names();
        let mut built: Vec<String> = starvla_core::config::framework::BUILT_FRAMEWORKS.iter().map(|s| s.to_string()).collect();
        built.sort();
        assert_eq!(names, built);
    }
}
