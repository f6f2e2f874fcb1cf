//! Frameworks: a backbone and an action head composed behind the one I/O contract. One generic
//! [`Vla`] composes them; [`AnyFramework`] is it over [`AnyBackbone`] and [`AnyHead`], and
//! `framework.name` picks a (backbone, head) pair in one table, [`FRAMEWORKS`]. A new backbone or
//! head is its module, one enum variant and a line in the table.
//!
//! A framework is built from its `framework:` section ([`FrameworkConfig`]) and the few settings
//! StarVLA keeps elsewhere in the file ([`BuildContext`]); each head from its own section of
//! `framework.action_model` and the backbone's sizes. A training run, a checkpoint's saved config
//! and the server all build through [`build_framework`].

use std::marker::PhantomData;

use burn::module::Module;
use burn::module::ModuleDisplay;
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::tensor::backend::AutodiffBackend;
use burn::tensor::{Tensor, backend::Backend};
use starvla_core::config::{ActionModelConfig, FlowConfig, FrameworkConfig, HeadConfig, HeadFamily, TrainConfig};
use starvla_core::example::validate_batch;
use starvla_core::head::ActionBatch;
use starvla_core::recompute::{GradientSink, Objective, RecomputedTraining};
use starvla_core::registry::Registry;
use starvla_core::{ActionHead, Backbone, BackboneRequest, Example, Framework, Losses, Result};

pub use crate::backbones::{AnyBackbone, BackboneKind};
use crate::heads::fast::{FastHead, action_token_names};
use crate::heads::flow::RtcOptions;
use crate::heads::{AnyHead, FlowMatchingHead, OftHeadConfig, PiVariant, gr00t_head_config, pi_head_config};
use crate::qwen3_vl::chat::IM_END;
use crate::qwen3_vl::weights::cast_module;
use crate::qwen3_vl::{Precision, QwenBackbone};
use crate::vit::VitBackboneConfig;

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

    /// What the backbone is asked for `examples`: their prompts with the head's additions and
    /// the tokens whose positions the head reads.
    pub fn backbone_request<'a>(&self, examples: &'a [Example]) -> Result<BackboneRequest<'a>> {
        validate_batch(examples)?;
        let prompt_suffixes = examples.iter().map(|ex| self.action_model.prompt_suffix(ex)).collect::<Result<Vec<_>>>()?;
        Ok(BackboneRequest { examples, prompt_suffixes, named_tokens: self.action_model.named_tokens() })
    }

    /// The backbone's pass over raw examples with the head's prompt additions: what `forward`
    /// and `predict_action` start with (the VLM's prefill).
    pub fn encode(&self, examples: &[Example]) -> Result<starvla_core::BackboneOutput<B>> {
        self.qwen_vl_interface.encode(&self.backbone_request(examples)?)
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
        // A token-answering head (FAST) trains through the backbone's language model.
        if let Some(losses) = self.action_model.token_loss(&self.qwen_vl_interface, examples) {
            return losses;
        }
        let (out, batch) = self.run(examples, true)?;
        self.action_model.loss(&out, &batch)
    }

    fn predict_action(&self, examples: &[Example]) -> Result<Tensor<B, 3>> {
        if let Some(actions) = self.action_model.token_sample(&self.qwen_vl_interface, examples, &self.device()) {
            return actions;
        }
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

/// Every composition, as one module type the trainer and the server can hold.
pub type AnyFramework<B> = Vla<B, AnyBackbone<B>, AnyHead<B>>;

/// Which head a framework puts on its backbone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeadKind {
    /// OpenVLA-OFT (Kim et al. 2025): the prompt ends in `T` placeholders whose last-layer states
    /// go through a per-token MLPResNet to the `T` actions, trained with L1.
    Oft,
    /// GR00T N1.5's flow-matching DiT (NVIDIA 2025), cross-attending the backbone's last layer;
    /// Beta(1.5, 1) flow times, Euler inference.
    Gr00t,
    /// StarVLA's layer-wise cross-DiT (pi0-style flow matching, Black et al. 2024: DiT block `i`
    /// attends backbone layer `i`); `V3` adds per-layer projectors and all-cross attention.
    Pi(PiVariant),
    /// FAST action tokens (Pertsch et al. 2025) answered by the backbone's language model.
    Fast,
}

impl HeadKind {
    /// The section of `framework.action_model` the head reads.
    pub fn family(self) -> HeadFamily {
        match self {
            HeadKind::Oft => HeadFamily::Oft,
            HeadKind::Gr00t | HeadKind::Pi(_) => HeadFamily::Flow,
            HeadKind::Fast => HeadFamily::Fast,
        }
    }
}

/// A framework: its name in the table (what an alias resolves to), backbone and head.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Composition {
    pub name: &'static str,
    pub backbone: BackboneKind,
    pub head: HeadKind,
}

/// Every framework built here by StarVLA's `framework.name`: the one table of compositions.
pub const FRAMEWORKS: &[(&str, BackboneKind, HeadKind)] = &[
    ("VitOFT", BackboneKind::Vit, HeadKind::Oft),
    ("VitGR00T", BackboneKind::Vit, HeadKind::Gr00t),
    ("VitPI", BackboneKind::Vit, HeadKind::Pi(PiVariant::Layerwise)),
    ("VitPI_v3", BackboneKind::Vit, HeadKind::Pi(PiVariant::V3)),
    ("QwenOFT", BackboneKind::QwenVl, HeadKind::Oft),
    ("QwenGR00T", BackboneKind::QwenVl, HeadKind::Gr00t),
    ("QwenPI", BackboneKind::QwenVl, HeadKind::Pi(PiVariant::Layerwise)),
    ("QwenPI_v3", BackboneKind::QwenVl, HeadKind::Pi(PiVariant::V3)),
    ("QwenFast", BackboneKind::QwenVl, HeadKind::Fast),
];

/// StarVLA's other names for the frameworks above.
pub const ALIASES: &[(&str, &str)] = &[("VitFM", "VitPI"), ("QwenFM", "QwenPI")];

/// The registry of frameworks by `framework.name` (from [`FRAMEWORKS`] and [`ALIASES`]).
pub fn registry() -> Registry<Composition> {
    let r = FRAMEWORKS.iter().fold(Registry::new("framework"), |r, &(name, backbone, head)| r.register(name, Composition { name, backbone, head }));
    ALIASES.iter().fold(r, |r, &(alias, target)| r.alias(alias, target))
}

/// What building a framework reads from outside `framework:`: StarVLA keeps these in other
/// sections of its YAML. A run's config gives them ([`BuildContext::of`]); a server takes them
/// from the checkpoint's saved config like the framework section itself.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BuildContext {
    /// The config file the sections came from (errors name it).
    pub file: String,
    /// `datasets.vla_data.CoT_prompt`: the Qwen-VL backbone's prompt template.
    pub cot_prompt: Option<String>,
    /// `datasets.vla_data.include_state`: OFT writes the state into the prompt as text whenever
    /// the data carries one (StarVLA's `"state" in examples[0]`).
    pub include_state: bool,
    /// `trainer.repeated_diffusion_steps`: where StarVLA's QwenPI_v3 reads its repeat count when
    /// `framework.action_model.repeated_diffusion_steps` is absent (only the loss uses it).
    pub trainer_repeated_diffusion_steps: Option<usize>,
}

impl BuildContext {
    /// The settings of a whole config.
    pub fn of(cfg: &TrainConfig) -> Self {
        let vla = cfg.datasets.vla_data.as_ref();
        Self {
            file: if cfg.source.is_empty() { "<config>".into() } else { cfg.source.clone() },
            cot_prompt: vla.and_then(|v| v.cot_prompt.clone()),
            include_state: vla.is_some_and(|v| v.include_state),
            trainer_repeated_diffusion_steps: cfg.trainer.repeated_diffusion_steps,
        }
    }
}

/// Builds the framework `cfg.framework.name` names: [`build_framework`] with the config's
/// [`BuildContext`].
pub fn build<B: Backend>(cfg: &TrainConfig, device: &B::Device) -> Result<AnyFramework<B>> {
    build_framework(&cfg.framework, &BuildContext::of(cfg), device)
}

/// Builds the framework `framework.name` names from its section and `ctx`.
pub fn build_framework<B: Backend>(framework: &FrameworkConfig, ctx: &BuildContext, device: &B::Device) -> Result<AnyFramework<B>> {
    // Named by the table, not by the alias the config used (StarVLA reports QwenFM as QwenPI too).
    let composition = *registry().get(&framework.name).map_err(|e| starvla_core::Error::config(&ctx.file, "framework.name", e.to_string()))?;
    let (wants, holds) = (composition.head.family(), framework.action_model.head.family());
    if wants != holds {
        return Err(starvla_core::Error::config(
            &ctx.file,
            ActionModelConfig::PATH,
            format!("holds the keys of {}, but {} uses {}", holds.describe(), framework.name, wants.describe()),
        ));
    }
    compose(framework, ctx, device, composition)
}

/// The ViT backbone's config from `framework.vit` (presets for absent fields).
fn vit_config(framework: &FrameworkConfig, special_tokens: Vec<String>) -> VitBackboneConfig {
    let v = framework.vit.clone().unwrap_or_default();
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

/// The placeholder StarVLA's QwenOFT repeats `T` times; its first token id marks the positions.
pub const QWEN_OFT_PLACEHOLDER: &str = "🔍";

/// The OFT placeholder on a backbone: StarVLA's "🔍" in a Qwen prompt, the head's default word
/// (a special token of the ViT's tokenizer) elsewhere.
fn oft_placeholder(backbone: BackboneKind) -> String {
    match backbone {
        BackboneKind::QwenVl => QWEN_OFT_PLACEHOLDER.to_string(),
        BackboneKind::Vit => OftHeadConfig::new(0, 0, 0, 0).placeholder,
    }
}

/// Composes the backbone and head of `composition` under its name.
fn compose<B: Backend>(framework: &FrameworkConfig, ctx: &BuildContext, device: &B::Device, composition: Composition) -> Result<AnyFramework<B>> {
    let am = &framework.action_model;
    let Composition { name, backbone: kind, head } = composition;
    let mut fast_ids = None;
    let backbone = match kind {
        BackboneKind::Vit => {
            let specials = if head == HeadKind::Oft { vec![oft_placeholder(kind)] } else { Vec::new() };
            AnyBackbone::Vit(vit_config(framework, specials).init::<B>(device)?)
        }
        BackboneKind::QwenVl => {
            let mut qwen = qwen_backbone::<B>(framework, ctx, device)?;
            if head == HeadKind::Fast {
                let (extended, ids) = add_action_tokens(qwen, name)?;
                qwen = extended;
                fast_ids = Some(ids);
            }
            AnyBackbone::Qwen(qwen)
        }
    };
    let (h, layers) = (backbone.hidden_size(), backbone.num_layers());
    let (head, horizon, action_dim, state_dim) = match (head, &am.head) {
        (HeadKind::Oft, HeadConfig::Oft(oft)) => {
            let config = OftHeadConfig::from_section(am, oft, h).with_placeholder(oft_placeholder(kind)).with_state_as_text(ctx.include_state);
            let (horizon, action_dim) = (config.action_horizon, config.action_dim);
            (AnyHead::Oft(config.init(device)), horizon, action_dim, None)
        }
        (HeadKind::Gr00t | HeadKind::Pi(_), HeadConfig::Flow(flow)) => {
            let file = ctx.file.as_str();
            let config = match head {
                HeadKind::Pi(variant) => pi_head_config(am, &pi_flow_section(flow, variant, ctx), h, layers, variant, file)?,
                _ => gr00t_head_config(am, flow, h, file)?,
            };
            let head = config.init(device)?;
            let s = head.settings.clone();
            let state_dim = head.state_encoder.as_ref().map(|m| m.layer1.weight.dims()[0]);
            (AnyHead::Flow(head), s.action_horizon, s.action_dim, state_dim)
        }
        (HeadKind::Fast, HeadConfig::Fast(section)) => {
            let (base, end) =
                fast_ids.ok_or_else(|| starvla_core::Error::Unsupported(format!("{name}: FAST needs a backbone with a language-model head (Qwen-VL)")))?;
            let fast = FastHead::from_section(am, section, base, end, format!("{IM_END}\n"))?;
            let (horizon, action_dim) = (fast.action_horizon, fast.action_dim);
            (AnyHead::Fast(fast), horizon, action_dim, None)
        }
        (head, section) => unreachable!("build_framework checked that {head:?} reads {:?}", section.family()),
    };
    // Cast before any checkpoint is read: loading converts each tensor to its parameter's dtype.
    let head = match head_precision::<B>(framework, kind, device) {
        Precision::F32 => head,
        low => cast_module(head, low.dtype()),
    };
    Ok(Vla { qwen_vl_interface: backbone, action_model: head, action_horizon: horizon, action_dim, state_dim, name: name.into(), phantom: PhantomData })
}

/// The flow section a PI head reads: QwenPI_v3's repeat count falls back on
/// `trainer.repeated_diffusion_steps`, where StarVLA reads it.
fn pi_flow_section(flow: &FlowConfig, variant: PiVariant, ctx: &BuildContext) -> FlowConfig {
    let mut flow = flow.clone();
    if variant == PiVariant::V3 {
        flow.repeated_diffusion_steps = flow.repeated_diffusion_steps.or(ctx.trainer_repeated_diffusion_steps);
    }
    flow
}

/// Extends a Qwen-VL backbone's vocabulary with FAST's 2048 action tokens; returns it with the
/// id of the first and of the token that ends an answer.
fn add_action_tokens<B: Backend>(qwen: QwenBackbone<B>, name: &str) -> Result<(QwenBackbone<B>, (u32, u32))> {
    if qwen.gradient_checkpointing {
        eprintln!(
            "starvla: note: framework.qwenvl.enable_gradient_checkpointing: {name}'s loss is the language model's own; it trains with every activation kept"
        );
    }
    let (qwen, base) = qwen.add_tokens(&action_token_names())?;
    let end = qwen.tokenizer.im_end_id.ok_or_else(|| starvla_core::Error::Input(format!("{name}: the tokenizer has no `{IM_END}` to end answers with")))?;
    Ok((qwen, (base, end)))
}

/// The Qwen-VL backbone `framework.qwenvl` describes: `base_vlm` is a local HF snapshot
/// directory (Qwen3-VL or Qwen2.5-VL), loaded with its weights, or with random weights when
/// `random_init` is set; `use_bf16` picks bf16 parameters; `vl_hidden_dim` / `num_vl_layers` are
/// taken from the snapshot (a disagreeing value is warned about, as StarVLA overwrites it);
/// `ctx.cot_prompt` (`datasets.vla_data.CoT_prompt`) is the prompt template.
pub fn qwen_backbone<B: Backend>(framework: &FrameworkConfig, ctx: &BuildContext, device: &B::Device) -> Result<QwenBackbone<B>> {
    let file = ctx.file.as_str();
    let q = framework
        .qwenvl
        .as_ref()
        .ok_or_else(|| starvla_core::Error::config(file, "framework.qwenvl", format!("{} needs a Qwen-VL backbone", framework.name)))?;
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
    Ok(backbone.with_cot_prompt(ctx.cot_prompt.clone()).with_gradient_checkpointing(q.enable_gradient_checkpointing.unwrap_or(false)))
}

/// `framework.qwenvl.use_bf16` on a backend that has bf16 (CUDA); f32 elsewhere. Every shipped
/// Qwen config and StarVLA's own keep `use_bf16: true`, so the CPU backend (burn-ndarray has no
/// bf16 tensors) runs them in f32 and says so once per process rather than failing.
pub fn backbone_precision<B: Backend>(use_bf16: bool, device: &B::Device) -> Precision {
    precision_on::<B>(use_bf16, "framework.qwenvl.use_bf16", "the Qwen-VL backbone", device)
}

/// bf16 when asked for (by `key`, for `what`) and the backend has it; f32 otherwise, said once
/// per process and key.
fn precision_on<B: Backend>(use_bf16: bool, key: &'static str, what: &str, device: &B::Device) -> Precision {
    if !use_bf16 {
        return Precision::F32;
    }
    if B::supports_dtype(device, burn::tensor::DType::BF16) {
        return Precision::Bf16;
    }
    static SAID: std::sync::Mutex<Vec<&str>> = std::sync::Mutex::new(Vec::new());
    let mut said = SAID.lock().unwrap_or_else(|e| e.into_inner());
    if !said.contains(&key) {
        said.push(key);
        eprintln!("starvla: note: {key} is true, but this backend has no bf16 tensors; {what} runs in f32");
    }
    Precision::F32
}

/// The action head's precision: `framework.action_model.use_bf16`, else the backbone's
/// (`framework.qwenvl.use_bf16` for a Qwen-VL backbone; the small ViT is f32).
fn head_precision<B: Backend>(framework: &FrameworkConfig, backbone: BackboneKind, device: &B::Device) -> Precision {
    let backbone_bf16 = backbone == BackboneKind::QwenVl && framework.qwenvl.as_ref().and_then(|q| q.use_bf16).unwrap_or(false);
    match framework.action_model.use_bf16 {
        Some(asked) => precision_on::<B>(asked, "framework.action_model.use_bf16", "the action head", device),
        // Following the backbone: what it was told, and the backbone's note covers a backend
        // without bf16.
        None if backbone_bf16 && B::supports_dtype(device, burn::tensor::DType::BF16) => Precision::Bf16,
        None => Precision::F32,
    }
}

impl<B: Backend> AnyFramework<B> {
    /// The backbone this framework is built on.
    pub fn backbone_kind(&self) -> BackboneKind {
        self.qwen_vl_interface.kind()
    }

    /// Whether [`Self::fit_to_data`] has something to learn (a FAST head without a tokenizer).
    pub fn fits_to_data(&self) -> bool {
        self.action_model.fast().is_some_and(|f| f.action_tokenizer.is_none())
    }

    /// Prepares a framework whose tokenisation is learned from the data before training: a FAST
    /// head without a loaded tokenizer fits its BPE on these training examples' action chunks and
    /// saves it under `dir` (the run directory's `fast_tokenizer/`). Others: nothing to do.
    pub fn fit_to_data(mut self, examples: &[Example], dir: &std::path::Path) -> Result<Self> {
        if !self.fits_to_data() {
            return Ok(self);
        }
        let AnyHead::Fast(fast) = self.action_model else { unreachable!("fits_to_data is true only for a FAST head") };
        let fast = fast.fit_action_tokenizer(examples)?;
        fast.save_action_tokenizer(&dir.join("fast_tokenizer"))?;
        self.action_model = AnyHead::Fast(fast);
        Ok(self)
    }

    /// Real-time chunking (StarVLA's `predict_action_realtime`): samples the next chunk
    /// conditioned on `prev` `[B, T' <= T, D]`, the previous chunk in normalised units, whose first
    /// `opts.inference_delay` actions are being executed. A flow head (GR00T, PI) on any backend
    /// runs `RtcMode::SimulatedDelay`; `RtcMode::Guided` (ΠGDM) needs
    /// [`Self::predict_action_realtime_guided`] on an autodiff backend.
    pub fn predict_action_realtime(&self, examples: &[Example], prev: &Tensor<B, 3>, opts: &RtcOptions) -> Result<Tensor<B, 3>> {
        let flow = self.flow_head()?;
        let (out, batch) = self.run(examples, false)?;
        flow.sample_realtime(&out, &batch, prev, opts)
    }

    fn flow_head(&self) -> Result<&FlowMatchingHead<B>> {
        self.action_model
            .flow()
            .ok_or_else(|| starvla_core::Error::Unsupported(format!("{}: real-time chunking needs a flow-matching head (GR00T or PI frameworks)", self.name)))
    }
}

impl<B: AutodiffBackend> AnyFramework<B> {
    /// [`Self::predict_action_realtime`] with ΠGDM guidance available.
    pub fn predict_action_realtime_guided(&self, examples: &[Example], prev: &Tensor<B, 3>, opts: &RtcOptions) -> Result<Tensor<B, 3>> {
        let flow = self.flow_head()?;
        let (out, batch) = self.run(examples, false)?;
        flow.sample_realtime_guided(&out, &batch, prev, opts)
    }
}

/// A Qwen-VL backbone with a head that reads its states recomputes its activations when
/// `framework.qwenvl.enable_gradient_checkpointing` is on; the others (and FAST, whose loss is the
/// language model's) train through one backward pass.
impl<AB: AutodiffBackend> RecomputedTraining<AB> for AnyFramework<AB> {
    fn recomputed_step(&self, examples: &[Example], objective: Objective<'_, AB>) -> Option<Result<(Losses<AB>, GradientsParams)>> {
        let qwen = self.qwen_vl_interface.qwen().filter(|q| q.gradient_checkpointing)?;
        if self.action_model.fast().is_some() {
            return None;
        }
        let mut acc = GradientsAccumulator::<Self>::new();
        let mut sink = |grads: AB::Gradients| acc.accumulate::<AB>(self, GradientsParams::from_grads(grads, self));
        let losses = self.recomputed_loss(qwen, examples, objective, &mut sink);
        Some(losses.map(|l| (l, acc.grads())))
    }
}

impl<AB: AutodiffBackend> AnyFramework<AB> {
    /// [`Framework::forward`] and the backward pass of `objective`, the backbone's activations
    /// recomputed layer by layer (`framework.qwenvl.enable_gradient_checkpointing`).
    fn recomputed_loss(&self, qwen: &QwenBackbone<AB>, examples: &[Example], objective: Objective<'_, AB>, sink: GradientSink<'_, AB>) -> Result<Losses<AB>> {
        let request = self.backbone_request(examples)?;
        let batch = ActionBatch::from_examples(examples, self.action_horizon, self.action_dim, self.state_dim, true, &self.device())?;
        qwen.train_recomputed(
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

#[cfg(test)]
mod tests {
    /// The config refuses every name outside `BUILT_FRAMEWORKS` before the registry is asked, and
    /// types `action_model` by the head family listed there, so the two tables must agree.
    #[test]
    fn the_registry_builds_exactly_the_frameworks_the_config_accepts() {
        let registry = super::registry();
        let built = starvla_core::config::framework::BUILT_FRAMEWORKS;
        let mut names: Vec<String> = built.iter().map(|(n, _)| n.to_string()).collect();
        names.sort();
        assert_eq!(registry.names(), names);
        for (name, family) in built {
            assert_eq!(registry.get(name).unwrap().head.family(), *family, "{name}");
        }
    }
}
