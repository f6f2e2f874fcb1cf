//! LoRA (Hu et al., 2021, "LoRA: Low-Rank Adaptation of Large Language Models"), as PEFT does it:
//! `y = W x + b + (alpha / r) * B(A(dropout(x)))` with `A` initialised like `nn.Linear`
//! (uniform +-1/sqrt(in)) and `B` at zero, so an adapted model starts equal to its base.
//!
//! [`LoraLinear`] is the projection every model uses where adapters may go. Without an adapter
//! it is exactly a burn `Linear` with the same parameter paths (`q_proj.weight`, `q_proj.bias`);
//! with one it adds `q_proj.lora_A.weight` `[r, in]` and `q_proj.lora_B.weight` `[out, r]`
//! (PyTorch layout, PEFT's names without its `default` adapter name).
//!
//! Adapters are attached after a model is built (and after its base weights are loaded) by
//! [`attach_lora`], which walks the module tree and matches each projection's dotted path
//! against `target_modules`, so no model has to know about LoRA. [`merge_lora`] folds adapters
//! into the base weights and removes them.

#![allow(non_snake_case)] // PEFT's parameter names `lora_A` / `lora_B`.

use std::cell::RefCell;

use burn::module::{AutodiffModule, Content, Devices, HasAutodiffModule, Module, ModuleDisplay, ModuleDisplayDefault, ModuleMapper, ModuleVisitor, Param};
use burn::nn::{Dropout, DropoutConfig, Linear, LinearConfig};
use burn::tensor::backend::{AutodiffBackend, Backend};
use burn::tensor::{Distribution, Tensor};

use crate::config::LoraConfig;
use crate::error::{Error, Result};
use crate::tensor_io::ModulePath;

/// The low-rank update of one projection.
#[derive(Module, Debug)]
#[allow(non_snake_case)]
pub struct LoraAdapter<B: Backend> {
    /// `in -> r`, no bias.
    pub lora_A: Linear<B>,
    /// `r -> out`, no bias, zero at creation.
    pub lora_B: Linear<B>,
    pub dropout: Dropout,
    /// `alpha / r` (or `alpha / sqrt(r)` with rsLoRA).
    pub scaling: f64,
}

impl<B: Backend> LoraAdapter<B> {
    /// `[.., in] -> [.., out]`: the update alone.
    pub fn forward<const D: usize>(&self, x: Tensor<B, D>) -> Tensor<B, D> {
        self.lora_B.forward(self.lora_A.forward(self.dropout.forward(x))).mul_scalar(self.scaling)
    }

    /// The update as a burn-layout weight delta `[in, out]`.
    pub fn delta_weight(&self) -> Tensor<B, 2> {
        self.lora_A.weight.val().matmul(self.lora_B.weight.val()).mul_scalar(self.scaling)
    }
}

/// What is stored: the base projection and, optionally, its adapter.
#[derive(Module, Debug)]
pub struct LoraLinearParts<B: Backend> {
    pub base: Linear<B>,
    pub adapter: Option<LoraAdapter<B>>,
}

/// A `Linear` that may carry a LoRA adapter. Its parameter paths are the base `Linear`'s
/// (`weight`, `bias`) plus `lora_A.weight`, `lora_B.weight` when adapted.
#[derive(Debug)]
pub struct LoraLinear<B: Backend> {
    pub parts: LoraLinearParts<B>,
}

impl<B: Backend> From<Linear<B>> for LoraLinear<B> {
    fn from(base: Linear<B>) -> Self {
        Self { parts: LoraLinearParts { base, adapter: None } }
    }
}

impl<B: Backend> LoraLinear<B> {
    /// A plain projection from a `LinearConfig`.
    pub fn new(config: &LinearConfig, device: &B::Device) -> Self {
        config.init(device).into()
    }

    /// `[.., in] -> [.., out]`.
    pub fn forward<const D: usize>(&self, x: Tensor<B, D>) -> Tensor<B, D> {
        match &self.parts.adapter {
            None => self.parts.base.forward(x),
            Some(a) => self.parts.base.forward(x.clone()) + a.forward(x),
        }
    }

    /// The base projection.
    pub fn base(&self) -> &Linear<B> {
        &self.parts.base
    }

    /// The adapter, when attached.
    pub fn adapter(&self) -> Option<&LoraAdapter<B>> {
        self.parts.adapter.as_ref()
    }

    /// Folds the adapter into the base weight (`W + scaling * B A`) and drops it.
    pub fn merged(self) -> Self {
        let LoraLinearParts { mut base, adapter } = self.parts;
        if let Some(a) = adapter {
            let w = base.weight.val() + a.delta_weight();
            base.weight = Param::initialized(base.weight.id, w.detach().require_grad());
        }
        base.into()
    }

    /// Subtracts the adapter's update from the base weight, keeping the adapter.
    pub fn unmerged(self) -> Self {
        let LoraLinearParts { mut base, adapter } = self.parts;
        if let Some(a) = &adapter {
            let w = base.weight.val() - a.delta_weight();
            base.weight = Param::initialized(base.weight.id, w.detach().require_grad());
        }
        Self { parts: LoraLinearParts { base, adapter } }
    }

    fn with_adapter(self, spec: &LoraConfig) -> Self {
        let base = self.parts.base;
        let [d_in, d_out] = base.weight.dims();
        let device = base.weight.device();
        let r = spec.r;
        // `nn.Linear`'s default (kaiming_uniform with a = sqrt(5)) = U(-1/sqrt(in), 1/sqrt(in)).
        let bound = 1.0 / (d_in as f64).sqrt();
        let dtype = base.weight.val().dtype();
        let a = Tensor::<B, 2>::random([d_in, r], Distribution::Uniform(-bound, bound), &device).cast(dtype);
        let b = Tensor::<B, 2>::zeros([r, d_out], &device).cast(dtype);
        let adapter = LoraAdapter {
            lora_A: Linear { weight: Param::from_tensor(a), bias: None },
            lora_B: Linear { weight: Param::from_tensor(b), bias: None },
            dropout: DropoutConfig::new(spec.lora_dropout).init(),
            scaling: spec.scaling(),
        };
        Self { parts: LoraLinearParts { base, adapter: Some(adapter) } }
    }
}

/// What [`LoraLinear::map`] does when a LoRA walk is running on this thread.
enum Op {
    Attach(LoraConfig),
    Merge,
    Unmerge,
}

enum Action {
    Attach(LoraConfig),
    Merge,
    Unmerge,
}

struct Walk {
    op: Op,
    path: ModulePath,
    /// Dotted paths of the projections that were changed.
    touched: Vec<String>,
    /// Dotted paths of every LoRA-capable projection seen.
    seen: Vec<String>,
}

thread_local! {
    static WALK: RefCell<Option<Walk>> = const { RefCell::new(None) };
}

/// The mapper that drives a walk: it only keeps the path current (parameters pass unchanged);
/// the work happens in `LoraLinear::map`, which reads the walk.
struct PathTracker;

impl<B: Backend> ModuleMapper<B> for PathTracker {
    fn enter_module(&mut self, name: &str, container_type: &str) {
        WALK.with(|w| {
            if let Some(w) = w.borrow_mut().as_mut() {
                w.path.enter(name, container_type);
            }
        });
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        WALK.with(|w| {
            if let Some(w) = w.borrow_mut().as_mut() {
                w.path.exit();
            }
        });
    }
}

/// Clears the walk even if the closure panics, so a later walk starts clean.
struct WalkGuard;
impl Drop for WalkGuard {
    fn drop(&mut self) {
        WALK.with(|w| w.borrow_mut().take());
    }
}

fn run_walk<B: Backend, M: Module<B>>(module: M, op: Op) -> (M, Walk) {
    WALK.with(|w| *w.borrow_mut() = Some(Walk { op, path: ModulePath::default(), touched: Vec::new(), seen: Vec::new() }));
    let guard = WalkGuard;
    let module = module.map(&mut PathTracker);
    let walk = WALK.with(|w| w.borrow_mut().take()).expect("walk state");
    drop(guard);
    (module, walk)
}

/// Whether `path` is selected by `target_modules`, as PEFT matches a list: an entry selects a
/// projection whose path equals it or ends with `.entry`; an entry with `*` is a glob over the
/// whole dotted path (`*` matches any run of characters, dots included).
pub fn lora_target_matches(path: &str, targets: &[String]) -> bool {
    targets.iter().any(|t| if t.contains('*') { glob(t.as_bytes(), path.as_bytes()) } else { path == t || path.ends_with(&format!(".{t}")) })
}

fn glob(p: &[u8], s: &[u8]) -> bool {
    match p.split_first() {
        None => s.is_empty(),
        Some((b'*', rest)) => (0..=s.len()).any(|i| glob(rest, &s[i..])),
        Some((c, rest)) => s.first() == Some(c) && glob(rest, &s[1..]),
    }
}

/// Attaches an adapter to every projection whose path `target_modules` selects; returns the model
/// and the paths adapted. A target list that selects nothing is an error listing what exists.
pub fn attach_lora<B: Backend, M: Module<B>>(module: M, spec: &LoraConfig) -> Result<(M, Vec<String>)> {
    spec.validate()?;
    let (module, walk) = run_walk::<B, M>(module, Op::Attach(spec.clone()));
    if walk.touched.is_empty() {
        let mut names: Vec<String> = walk.seen.iter().map(|p| p.rsplit('.').next().unwrap_or(p).to_string()).collect();
        names.sort();
        names.dedup();
        return Err(Error::config(
            "config",
            "lora.target_modules",
            format!("{:?} selects no LoRA-capable projection; this model has projections named {:?}", spec.target_modules, names),
        ));
    }
    Ok((module, walk.touched))
}

/// Folds every adapter into its base weight and removes it; returns the paths merged.
pub fn merge_lora<B: Backend, M: Module<B>>(module: M) -> (M, Vec<String>) {
    let (module, walk) = run_walk::<B, M>(module, Op::Merge);
    (module, walk.touched)
}

/// The inverse of [`merge_lora`] for a model whose base weights hold merged values and whose
/// adapters are attached: `W - scaling * B A`, adapters kept (resuming from a merged checkpoint).
pub fn unmerge_lora<B: Backend, M: Module<B>>(module: M) -> (M, Vec<String>) {
    let (module, walk) = run_walk::<B, M>(module, Op::Unmerge);
    (module, walk.touched)
}

/// Whether a parameter path belongs to a LoRA adapter.
pub fn is_lora_param(path: &str) -> bool {
    path.contains(".lora_A.") || path.contains(".lora_B.") || path.starts_with("lora_A.") || path.starts_with("lora_B.")
}

impl<B: Backend> Clone for LoraLinear<B> {
    fn clone(&self) -> Self {
        Self { parts: self.parts.clone() }
    }
}

impl<B: Backend> Module<B> for LoraLinear<B> {
    type Record = <LoraLinearParts<B> as Module<B>>::Record;

    fn collect_devices(&self, devices: Devices<B>) -> Devices<B> {
        self.parts.collect_devices(devices)
    }

    fn fork(self, device: &B::Device) -> Self {
        Self { parts: self.parts.fork(device) }
    }

    fn to_device(self, device: &B::Device) -> Self {
        Self { parts: self.parts.to_device(device) }
    }

    // The base's parameters sit directly under this module's path (`q_proj.weight`), the
    // adapter's as `q_proj.lora_A.weight`: HF and PEFT names, no extra path component.
    fn visit<V: ModuleVisitor<B>>(&self, visitor: &mut V) {
        self.parts.base.visit(visitor);
        if let Some(a) = &self.parts.adapter {
            a.visit(visitor);
        }
    }

    fn map<Mm: ModuleMapper<B>>(self, mapper: &mut Mm) -> Self {
        let LoraLinearParts { base, adapter } = self.parts;
        let base = base.map(mapper);
        let adapter = adapter.map(|a| a.map(mapper));
        let this = Self { parts: LoraLinearParts { base, adapter } };
        // A LoRA walk in progress on this thread decides what happens to this projection.
        let action = WALK.with(|w| {
            let mut w = w.borrow_mut();
            let w = w.as_mut()?;
            let path = w.path.path();
            w.seen.push(path.clone());
            match &w.op {
                Op::Attach(spec) => (this.parts.adapter.is_none() && lora_target_matches(&path, &spec.target_modules)).then(|| {
                    w.touched.push(path);
                    Action::Attach(spec.clone())
                }),
                Op::Merge => this.parts.adapter.is_some().then(|| {
                    w.touched.push(path);
                    Action::Merge
                }),
                Op::Unmerge => this.parts.adapter.is_some().then(|| {
                    w.touched.push(path);
                    Action::Unmerge
                }),
            }
        });
        match action {
            None => this,
            Some(Action::Attach(spec)) => this.with_adapter(&spec),
            Some(Action::Merge) => this.merged(),
            Some(Action::Unmerge) => this.unmerged(),
        }
    }

    fn load_record(self, record: Self::Record) -> Self {
        Self { parts: self.parts.load_record(record) }
    }

    fn into_record(self) -> Self::Record {
        self.parts.into_record()
    }
}

impl<B: AutodiffBackend> AutodiffModule<B> for LoraLinear<B> {
    type InnerModule = LoraLinear<B::InnerBackend>;

    fn valid(&self) -> Self::InnerModule {
        LoraLinear { parts: self.parts.valid() }
    }

    fn from_inner(module: Self::InnerModule) -> Self {
        Self { parts: LoraLinearParts::from_inner(module.parts) }
    }
}

impl<B: AutodiffBackend> HasAutodiffModule<B> for LoraLinear<B::InnerBackend> {
    type TrainModule = LoraLinear<B>;
}

impl<B: Backend> ModuleDisplayDefault for LoraLinear<B> {
    fn content(&self, content: Content) -> Option<Content> {
        self.parts.base.content(content)
    }
    fn num_params(&self) -> usize {
        Module::<B>::num_params(&self.parts)
    }
}

impl<B: Backend> ModuleDisplay for LoraLinear<B> {}

impl<B: Backend> core::fmt::Display for LoraLinear<B> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let [d_in, d_out] = self.parts.base.weight.dims();
        match &self.parts.adapter {
            None => write!(f, "LoraLinear {{ d_input: {d_in}, d_output: {d_out} }}"),
            Some(a) => write!(f, "LoraLinear {{ d_input: {d_in}, d_output: {d_out}, r: {}, scaling: {} }}", a.lora_A.weight.dims()[1], a.scaling),
        }
    }
}
