//! The optimizer StarVLA trains with, with every trainer key honoured:
//! parameter groups by module path (`learning_rate.<path>`, everything else `base`), frozen
//! modules (`freeze_modules`: no gradient is applied, values stay bit-identical), AdamW exactly as
//! `torch.optim.AdamW` (decoupled weight decay, bias-corrected moments, eps after the square
//! root), and clipping by the *global* L2 norm over all trained gradients
//! (`torch.nn.utils.clip_grad_norm_`; burn's own clipping is per tensor).
//!
//! Moments are kept per parameter *path*, so a checkpoint's optimizer state loads into a freshly
//! built model (burn's `ParamId`s change between runs; paths do not).

use std::collections::{BTreeMap, HashMap};

use burn::module::{AutodiffModule, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::backend::{AutodiffBackend, Backend};
use burn::tensor::{DType, Tensor, TensorData};
use starvla_core::config::{LoraConfig, TrainerConfig};
use starvla_core::nn::is_lora_param;
use starvla_core::tensor_io::{HostTensor, ModulePath};
use starvla_core::{Error, Result, gpu};

/// Where each parameter goes: a group index, or frozen.
#[derive(Debug, Clone)]
pub struct ParamGroups {
    /// Group names in order (`base` last); `lrs[i]` is group `i`'s peak learning rate.
    pub names: Vec<String>,
    pub lrs: Vec<f64>,
    /// Parameter path -> group index, `None` when frozen.
    pub assignment: BTreeMap<String, Option<usize>>,
    /// Parameter counts per group, and frozen.
    pub counts: Vec<usize>,
    pub frozen_count: usize,
}

fn under(path: &str, module: &str) -> bool {
    path == module || path.starts_with(&format!("{module}."))
}

/// Paths and sizes of every float parameter.
pub fn param_paths<B: Backend, M: burn::module::Module<B>>(model: &M) -> Vec<(String, ParamId, usize)> {
    struct V {
        stack: ModulePath,
        out: Vec<(String, ParamId, usize)>,
    }
    impl<B: Backend> ModuleVisitor<B> for V {
        fn enter_module(&mut self, name: &str, container_type: &str) {
            self.stack.enter(name, container_type);
        }
        fn exit_module(&mut self, _: &str, _: &str) {
            self.stack.exit();
        }
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
            let n = param.val().dims().iter().product();
            self.out.push((self.stack.path(), param.id, n));
        }
    }
    let mut v = V { stack: ModulePath::default(), out: Vec::new() };
    model.visit(&mut v);
    v.out
}

impl ParamGroups {
    /// Assigns parameters as StarVLA's `build_param_lr_groups` does, except that a module path
    /// that matches no parameter is an error (StarVLA silently ignores it).
    pub fn new<B: Backend, M: burn::module::Module<B>>(model: &M, cfg: &TrainerConfig) -> Result<Self> {
        Self::with_lora::<B, M>(model, cfg, None)
    }

    /// As [`new`](Self::new); with LoRA, the base weights under `lora.base_modules` are frozen
    /// as well, except the adapters and `lora.modules_to_save`.
    pub fn with_lora<B: Backend, M: burn::module::Module<B>>(model: &M, cfg: &TrainerConfig, lora: Option<&LoraConfig>) -> Result<Self> {
        let params = param_paths::<B, M>(model);
        if let Some(l) = lora {
            for (key, list) in [("lora.base_modules", &l.base_modules), ("lora.modules_to_save", &l.modules_to_save)] {
                for m in list {
                    if !params.iter().any(|(p, _, _)| under(p, m)) {
                        return Err(Error::config("config", key, format!("no parameters under module path `{m}`")));
                    }
                }
            }
        }
        let lora_frozen = |path: &str| {
            lora.is_some_and(|l| l.base_modules.iter().any(|b| under(path, b)) && !is_lora_param(path) && !l.modules_to_save.iter().any(|m| under(path, m)))
        };
        for f in &cfg.freeze_modules {
            if !params.iter().any(|(p, _, _)| under(p, f)) {
                return Err(Error::config("trainer", "trainer.freeze_modules", format!("no parameters under module path `{f}`")));
            }
        }
        let mut names: Vec<String> = Vec::new();
        let mut lrs = Vec::new();
        for (name, lr) in cfg.lr_groups() {
            if !params.iter().any(|(p, _, _)| under(p, name)) {
                return Err(Error::config("trainer", format!("trainer.learning_rate.{name}"), format!("no parameters under module path `{name}`")));
            }
            names.push(name.to_string());
            lrs.push(lr);
        }
        names.push("base".into());
        lrs.push(cfg.base_lr());
        let base = names.len() - 1;
        let mut assignment = BTreeMap::new();
        let mut counts = vec![0; names.len()];
        let mut frozen_count = 0;
        for (path, _, n) in &params {
            let group = if cfg.freeze_modules.iter().any(|f| under(path, f)) || lora_frozen(path) {
                None
            } else {
                Some(names[..base].iter().position(|g| under(path, g)).unwrap_or(base))
            };
            match group {
                Some(g) => counts[g] += n,
                None => frozen_count += n,
            }
            assignment.insert(path.clone(), group);
        }
        Ok(Self { names, lrs, assignment, counts, frozen_count })
    }

    /// Whether the parameter at `path` trains.
    pub fn trains(&self, path: &str) -> bool {
        matches!(self.assignment.get(path), Some(Some(_)))
    }

    /// Marks frozen parameters as not requiring gradients, so backward neither computes nor keeps
    /// their gradients (what makes LoRA and frozen backbones cheap in memory).
    pub fn stop_frozen_gradients<B: Backend, M: burn::module::Module<B>>(&self, model: M) -> M {
        struct Stop<'a> {
            stack: ModulePath,
            groups: &'a ParamGroups,
        }
        impl<B: Backend> ModuleMapper<B> for Stop<'_> {
            fn enter_module(&mut self, name: &str, container_type: &str) {
                self.stack.enter(name, container_type);
            }
            fn exit_module(&mut self, _: &str, _: &str) {
                self.stack.exit();
            }
            fn map_float<const D: usize>(&mut self, param: Param<Tensor<B, D>>) -> Param<Tensor<B, D>> {
                if self.groups.trains(&self.stack.path()) { param } else { param.set_require_grad(false) }
            }
        }
        model.map(&mut Stop { stack: ModulePath::default(), groups: self })
    }

    /// Number of trained parameters.
    pub fn trainable(&self) -> usize {
        self.counts.iter().sum()
    }
}

/// AdamW moments of one parameter (flattened).
#[derive(Debug, Clone)]
struct Moments<B: Backend> {
    m: Tensor<B, 1>,
    v: Tensor<B, 1>,
    t: u64,
    /// The f32 master copy of a parameter stored in a lower precision (bf16 training): updates
    /// accumulate here and the parameter is this, rounded.
    master: Option<Tensor<B, 1>>,
}

/// What a step did, on the device: reading it is a host synchronisation, so the trainer does so
/// only at logging steps.
#[derive(Debug, Clone)]
pub struct StepStats<B: Backend> {
    /// Global L2 norm of the trained gradients before clipping, `[1]`.
    pub grad_norm: Tensor<B, 1>,
    /// The factor gradients were scaled by (1 when not clipped), `[1]`; non-finite when the
    /// norm was, and the step was then skipped.
    pub clip_coef: Tensor<B, 1>,
}

impl<B: Backend> StepStats<B> {
    /// `(grad_norm, clip_coef)` on the host.
    pub fn read(&self) -> (f64, f64) {
        let v = Tensor::cat(vec![self.grad_norm.clone(), self.clip_coef.clone()], 0).into_data().convert::<f64>().to_vec::<f64>().unwrap_or_default();
        (v.first().copied().unwrap_or(f64::NAN), v.get(1).copied().unwrap_or(f64::NAN))
    }
}

/// AdamW over parameter groups; see the module docs.
#[derive(Debug)]
pub struct GroupedAdamW<B: AutodiffBackend> {
    pub groups: ParamGroups,
    beta1: f64,
    beta2: f64,
    eps: f64,
    weight_decay: f64,
    clip_norm: Option<f64>,
    state: HashMap<String, Moments<B::InnerBackend>>,
}

impl<B: AutodiffBackend> GroupedAdamW<B> {
    pub fn new(groups: ParamGroups, cfg: &TrainerConfig) -> Result<Self> {
        Ok(Self {
            groups,
            beta1: cfg.optimizer.betas[0],
            beta2: cfg.optimizer.betas[1],
            eps: cfg.optimizer.eps,
            weight_decay: cfg.optimizer.weight_decay,
            clip_norm: cfg.clip_norm()?,
            state: HashMap::new(),
        })
    }

    /// The L2 norm over every gradient in `grads` that [`step`](Self::step) would apply (those of
    /// parameters in a group), as an f32 `[1]` tensor on the device (zero without any). Squares
    /// are summed in f32 whatever the gradients' dtype: one kernel per tensor on CubeCL
    /// backends ([`gpu::sum_of_squares`]), tensor ops elsewhere.
    pub fn grad_norm<M: AutodiffModule<B>>(&self, model: &M, grads: &GradientsParams) -> Tensor<B::InnerBackend, 1> {
        struct Collect<'a, B: AutodiffBackend> {
            stack: ModulePath,
            groups: &'a ParamGroups,
            grads: &'a GradientsParams,
            out: Vec<Tensor<B::InnerBackend, 1>>,
        }
        impl<B: AutodiffBackend> ModuleVisitor<B> for Collect<'_, B> {
            fn enter_module(&mut self, name: &str, container_type: &str) {
                self.stack.enter(name, container_type);
            }
            fn exit_module(&mut self, _: &str, _: &str) {
                self.stack.exit();
            }
            fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
                if !matches!(self.groups.assignment.get(&self.stack.path()), Some(Some(_))) {
                    return;
                }
                if let Some(g) = self.grads.get::<B::InnerBackend, D>(param.id) {
                    let n: usize = g.dims().iter().product();
                    self.out.push(g.reshape([n]));
                }
            }
        }
        let mut collect = Collect::<B> { stack: ModulePath::default(), groups: &self.groups, grads, out: Vec::new() };
        model.visit(&mut collect);
        let device = model.devices().into_iter().next().unwrap_or_default();
        let sum = gpu::sum_of_squares(&collect.out).or_else(|| collect.out.into_iter().map(|g| g.cast(DType::F32).square().sum()).reduce(|a, b| a + b));
        sum.map(|s| s.sqrt()).unwrap_or_else(|| Tensor::<B::InnerBackend, 1>::zeros([1], &device).cast(DType::F32))
    }

    /// One update with the learning rate of each group multiplied by `lr_factor`. Nothing is read
    /// back to the host: the norm and the clipping factor stay on the device ([`StepStats`]), and
    /// a non-finite gradient norm leaves every parameter and moment as it was.
    pub fn step<M: AutodiffModule<B>>(&mut self, model: M, mut grads: GradientsParams, lr_factor: f64) -> Result<(M, StepStats<B::InnerBackend>)> {
        // Pass 1: the global norm over the gradients that will be applied.
        let grad_norm = self.grad_norm(&model, &grads);
        // torch's clip_grad_norm_: max_norm / (norm + 1e-6), at most 1 (NaN stays NaN).
        let clip_coef = match self.clip_norm {
            Some(max) => grad_norm.clone().add_scalar(1e-6).recip().mul_scalar(max).clamp_max(1.0),
            None => grad_norm.clone().mul_scalar(0.0).add_scalar(1.0),
        };
        // A NaN or infinite norm must give a non-finite factor whatever `clamp_max` does with NaN.
        let clip_coef = clip_coef + grad_norm.clone().mul_scalar(0.0);
        // Backends without the fused kernel (the CPU) take the host path: there a read costs
        // nothing, and a non-finite norm stops the run at once.
        let host_coef = if gpu::fused_adamw_available::<B::InnerBackend>() {
            None
        } else {
            let (n, c) = StepStats { grad_norm: grad_norm.clone(), clip_coef: clip_coef.clone() }.read();
            if !n.is_finite() {
                return Err(Error::Input(format!("gradient norm is {n}")));
            }
            Some(c)
        };

        // Pass 2: the update.
        struct Update<'a, B: AutodiffBackend> {
            stack: ModulePath,
            opt: &'a mut GroupedAdamW<B>,
            grads: &'a mut GradientsParams,
            lr_factor: f64,
            clip: &'a Tensor<B::InnerBackend, 1>,
            host_coef: Option<f64>,
        }
        impl<B: AutodiffBackend> ModuleMapper<B> for Update<'_, B> {
            fn enter_module(&mut self, name: &str, container_type: &str) {
                self.stack.enter(name, container_type);
            }
            fn exit_module(&mut self, _: &str, _: &str) {
                self.stack.exit();
            }
            fn map_float<const D: usize>(&mut self, param: Param<Tensor<B, D>>) -> Param<Tensor<B, D>> {
                let path = self.stack.path();
                let Some(Some(group)) = self.opt.groups.assignment.get(&path).copied() else {
                    return param;
                };
                let Some(grad) = self.grads.remove::<B::InnerBackend, D>(param.id) else {
                    return param;
                };
                let (id, tensor, mapper) = param.consume();
                let lr = self.opt.groups.lrs[group] * self.lr_factor;
                let updated = self.opt.update(&path, tensor.inner(), grad, self.clip, self.host_coef, lr);
                Param::from_mapped_value(id, Tensor::from_inner(updated).require_grad(), mapper)
            }
        }
        let mut update = Update { stack: ModulePath::default(), opt: self, grads: &mut grads, lr_factor, clip: &clip_coef, host_coef };
        let model = model.map(&mut update);
        Ok((model, StepStats { grad_norm, clip_coef }))
    }

    /// `torch.optim.AdamW` for one tensor: the fused kernel on CubeCL backends, tensor ops with
    /// the host's clipping factor elsewhere.
    fn update<const D: usize>(
        &mut self,
        path: &str,
        p: Tensor<B::InnerBackend, D>,
        g: Tensor<B::InnerBackend, D>,
        clip: &Tensor<B::InnerBackend, 1>,
        host_coef: Option<f64>,
        lr: f64,
    ) -> Tensor<B::InnerBackend, D> {
        let shape = p.dims();
        let n: usize = shape.iter().product();
        // Moments and the update in f32 whatever the parameter's dtype (mixed precision).
        let dtype = p.dtype();
        let low_precision = dtype != DType::F32;
        let device = p.device();
        let p = p.reshape([n]);
        let g = g.reshape([n]);
        let (b1, b2) = (self.beta1, self.beta2);
        let st = self.state.remove(path).unwrap_or_else(|| Moments {
            m: Tensor::<B::InnerBackend, 1>::zeros([n], &device).cast(DType::F32),
            v: Tensor::<B::InnerBackend, 1>::zeros([n], &device).cast(DType::F32),
            t: 0,
            master: low_precision.then(|| p.clone().cast(DType::F32)),
        });
        let t = st.t + 1;
        // A gradient reaches a parameter in the dtype of the product it came from; the kernel
        // takes it in the parameter's.
        let g = if g.dtype() != dtype { g.cast(dtype) } else { g };
        let g = match host_coef {
            Some(coef) => g.cast(DType::F32).mul_scalar(coef),
            None => {
                let step =
                    gpu::AdamWStep { lr: lr as f32, beta1: b1 as f32, beta2: b2 as f32, eps: self.eps as f32, weight_decay: self.weight_decay as f32, t };
                if let Some(out) = gpu::fused_adamw(&g, clip, &st.m, &st.v, st.master.as_ref(), &p, step) {
                    self.state.insert(path.to_string(), Moments { t, ..st });
                    return out.reshape(shape);
                }
                // A layout the kernel does not take: the same update in tensor ops, with the
                // device's clipping factor (a non-finite norm then shows at the next logging step).
                g.cast(DType::F32) * clip.clone()
            }
        };
        let m = st.m.mul_scalar(b1) + g.clone().mul_scalar(1.0 - b1);
        let v = st.v.mul_scalar(b2) + g.square().mul_scalar(1.0 - b2);
        let bc1 = 1.0 - b1.powi(t as i32);
        let bc2 = 1.0 - b2.powi(t as i32);
        let denom = v.clone().sqrt().div_scalar(bc2.sqrt()).add_scalar(self.eps);
        let p = st.master.unwrap_or_else(|| p.cast(DType::F32));
        let p = if self.weight_decay != 0.0 { p.mul_scalar(1.0 - lr * self.weight_decay) } else { p };
        let p = p - (m.clone() / denom).mul_scalar(lr / bc1);
        let out = p.clone().cast(dtype).reshape(shape);
        self.state.insert(path.to_string(), Moments { m, v, t, master: low_precision.then_some(p) });
        out
    }

    /// Moments as named host tensors plus per-parameter step counts (for a checkpoint).
    pub fn state_dict(&self) -> (BTreeMap<String, HostTensor>, BTreeMap<String, u64>) {
        let mut tensors = BTreeMap::new();
        let mut steps = BTreeMap::new();
        for (path, s) in &self.state {
            for (kind, t) in [("exp_avg", Some(&s.m)), ("exp_avg_sq", Some(&s.v)), ("master", s.master.as_ref())] {
                let Some(t) = t else { continue };
                let data = t.clone().into_data();
                tensors.insert(format!("{kind}.{path}"), HostTensor { shape: data.shape.to_vec(), data });
            }
            steps.insert(path.clone(), s.t);
        }
        (tensors, steps)
    }

    /// Restores [`state_dict`](Self::state_dict) output; names must match the model's parameters.
    pub fn load_state_dict(
        &mut self,
        tensors: &BTreeMap<String, HostTensor>,
        steps: &BTreeMap<String, u64>,
        device: &burn::tensor::Device<B::InnerBackend>,
    ) -> Result<()> {
        self.state.clear();
        for (path, &t) in steps {
            if !self.groups.assignment.contains_key(path) {
                return Err(Error::Checkpoint { file: "train_state".into(), message: format!("optimizer state for unknown parameter `{path}`") });
            }
            let get = |kind: &str| -> Result<Tensor<B::InnerBackend, 1>> {
                let name = format!("{kind}.{path}");
                let h = tensors
                    .get(&name)
                    .ok_or_else(|| Error::Checkpoint { file: "train_state".into(), message: format!("missing optimizer tensor `{name}`") })?;
                let n = h.shape.iter().product::<usize>();
                Ok(Tensor::from_data(TensorData::new(h.data.clone().convert::<f32>().to_vec::<f32>().unwrap(), [n]), device))
            };
            let master = if tensors.contains_key(&format!("master.{path}")) { Some(get("master")?) } else { None };
            self.state.insert(path.clone(), Moments { m: get("exp_avg")?, v: get("exp_avg_sq")?, t, master });
        }
        Ok(())
    }
}
