//! Module parameters <-> safetensors, under PyTorch/HF names.
//!
//! Parameter paths are the module's field names joined by `.` (so a struct that mirrors HF's
//! module tree gets HF's tensor names). burn's `Linear` stores its weight `[in, out]`, PyTorch
//! `[out, in]`: weights of `Linear` modules are transposed on the way out and back in, so our
//! files load in PyTorch and HF snapshots load here without a renaming table.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{DType, Tensor, TensorCreationOptions, TensorData, backend::Backend};
use safetensors::{Dtype as StDtype, SafeTensors, tensor::TensorView};

use crate::atomic::write_atomic;
use crate::error::{Error, Result};

/// A host copy of one tensor, in PyTorch layout.
#[derive(Debug, Clone)]
pub struct HostTensor {
    pub shape: Vec<usize>,
    pub data: TensorData,
}

/// The dotted path of the parameter being visited, kept while walking a module tree with a
/// `ModuleVisitor`/`ModuleMapper`. Enum variants add no component (a framework held in an enum
/// keeps StarVLA's paths such as `action_model.fc1.weight`).
#[derive(Debug, Default, Clone)]
pub struct ModulePath {
    /// One entry per `enter_module`: the name pushed, or `None` for an enum variant.
    frames: Vec<Option<(String, String)>>,
}

impl ModulePath {
    /// Call from `enter_module`.
    pub fn enter(&mut self, name: &str, container_type: &str) {
        self.frames.push((!container_type.starts_with("Enum:")).then(|| (name.to_string(), container_type.to_string())));
    }

    /// Call from `exit_module`.
    pub fn exit(&mut self) {
        self.frames.pop();
    }

    /// The current dotted path.
    pub fn path(&self) -> String {
        let names: Vec<&str> = self.frames.iter().flatten().map(|(n, _)| n.as_str()).collect();
        names.join(".")
    }

    /// Whether the current parameter is a `Linear` weight (stored `[in, out]` in burn).
    pub fn is_linear_weight(&self) -> bool {
        self.frames.iter().flatten().next_back().is_some_and(|(n, c)| n == "weight" && c == "Struct:Linear")
    }
}

struct Collect {
    stack: ModulePath,
    out: BTreeMap<String, HostTensor>,
    dtype: Option<DType>,
}

impl<B: Backend> ModuleVisitor<B> for Collect {
    fn enter_module(&mut self, name: &str, container_type: &str) {
        self.stack.enter(name, container_type);
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.stack.exit();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
        let mut t = param.val();
        if self.stack.is_linear_weight() && D == 2 {
            t = t.transpose();
        }
        let mut data = t.into_data();
        if let Some(dt) = self.dtype {
            data = data.convert_dtype(dt);
        }
        let shape = data.shape.to_vec();
        self.out.insert(self.stack.path(), HostTensor { shape, data });
    }
}

/// Every float parameter of `module` by its dotted path, in PyTorch layout; `dtype` converts them
/// (e.g. to bf16 for a smaller checkpoint), `None` keeps the module's dtype.
pub fn collect_params<B: Backend, M: Module<B>>(module: &M, dtype: Option<DType>) -> BTreeMap<String, HostTensor> {
    let mut v = Collect { stack: ModulePath::default(), out: BTreeMap::new(), dtype };
    module.visit(&mut v);
    v.out
}

/// Dotted paths and shapes (PyTorch layout) of every float parameter of `module`.
pub fn param_shapes<B: Backend, M: Module<B>>(module: &M) -> BTreeMap<String, Vec<usize>> {
    struct Shapes {
        stack: ModulePath,
        out: BTreeMap<String, Vec<usize>>,
    }
    impl<B: Backend> ModuleVisitor<B> for Shapes {
        fn enter_module(&mut self, name: &str, container_type: &str) {
            self.stack.enter(name, container_type);
        }
        fn exit_module(&mut self, _: &str, _: &str) {
            self.stack.exit();
        }
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
            let mut dims = param.val().dims().to_vec();
            if self.stack.is_linear_weight() && D == 2 {
                dims.reverse();
            }
            self.out.insert(self.stack.path(), dims);
        }
    }
    let mut v = Shapes { stack: ModulePath::default(), out: BTreeMap::new() };
    module.visit(&mut v);
    v.out
}

fn st_dtype(dtype: DType) -> Result<StDtype> {
    Ok(match dtype {
        DType::F64 => StDtype::F64,
        DType::F32 => StDtype::F32,
        DType::F16 => StDtype::F16,
        DType::BF16 => StDtype::BF16,
        DType::I64 => StDtype::I64,
        DType::I32 => StDtype::I32,
        DType::U8 => StDtype::U8,
        other => return Err(Error::Unsupported(format!("cannot store dtype {other:?} in safetensors"))),
    })
}

fn burn_dtype(dtype: StDtype, name: &str, file: &str) -> Result<DType> {
    Ok(match dtype {
        StDtype::F64 => DType::F64,
        StDtype::F32 => DType::F32,
        StDtype::F16 => DType::F16,
        StDtype::BF16 => DType::BF16,
        StDtype::I64 => DType::I64,
        StDtype::I32 => DType::I32,
        StDtype::U8 => DType::U8,
        other => {
            return Err(Error::Checkpoint { file: file.to_string(), message: format!("tensor `{name}` has unsupported dtype {other:?}") });
        }
    })
}

/// Serialises named host tensors (and string metadata) into safetensors bytes.
pub fn to_safetensors_bytes(tensors: &BTreeMap<String, HostTensor>, metadata: Option<std::collections::HashMap<String, String>>) -> Result<Vec<u8>> {
    let mut views = Vec::with_capacity(tensors.len());
    for (name, t) in tensors {
        let view =
            TensorView::new(st_dtype(t.data.dtype)?, t.shape.clone(), t.data.as_bytes()).map_err(|e| Error::Unsupported(format!("tensor `{name}`: {e}")))?;
        views.push((name.clone(), view));
    }
    safetensors::serialize(views, metadata).map_err(|e| Error::Unsupported(format!("safetensors serialisation: {e}")))
}

/// Writes `module`'s parameters to `path` atomically.
pub fn save_module<B: Backend, M: Module<B>>(
    module: &M,
    path: &Path,
    dtype: Option<DType>,
    metadata: Option<std::collections::HashMap<String, String>>,
) -> Result<()> {
    let bytes = to_safetensors_bytes(&collect_params(module, dtype), metadata)?;
    write_atomic(path, &bytes)
}

/// Tensors read from one or more safetensors files, by name.
pub struct TensorSource {
    tensors: BTreeMap<String, HostTensor>,
    /// Where the tensors came from (for error messages).
    pub origin: String,
}

impl TensorSource {
    /// Reads every tensor of a safetensors file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::from_bytes(&bytes, &path.display().to_string())
    }

    /// Parses safetensors bytes; `origin` names them in errors.
    pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<Self> {
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| Error::Checkpoint { file: origin.to_string(), message: format!("not a valid safetensors file: {e}") })?;
        let mut tensors = BTreeMap::new();
        for (name, view) in st.tensors() {
            let dtype = burn_dtype(view.dtype(), &name, origin)?;
            let shape = view.shape().to_vec();
            let data = TensorData::from_bytes_vec(view.data().to_vec(), shape.clone(), dtype);
            tensors.insert(name, HostTensor { shape, data });
        }
        Ok(Self { tensors, origin: origin.to_string() })
    }

    /// From tensors already in memory.
    pub fn from_map(tensors: BTreeMap<String, HostTensor>, origin: &str) -> Self {
        Self { tensors, origin: origin.to_string() }
    }

    /// Adds the tensors of another source (shards of one snapshot); a name in both is an error.
    pub fn merge(&mut self, other: TensorSource) -> Result<()> {
        for (name, t) in other.tensors {
            if self.tensors.contains_key(&name) {
                return Err(Error::Checkpoint { file: other.origin.clone(), message: format!("tensor `{name}` also appears in {}", self.origin) });
            }
            self.tensors.insert(name, t);
        }
        Ok(())
    }

    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }

    /// Renames every tensor by `rename` (a checkpoint layout's names to the module's paths); two
    /// names mapped to one is an error naming both.
    pub fn rename(self, rename: impl Fn(&str) -> String) -> Result<Self> {
        let mut out: BTreeMap<String, (String, HostTensor)> = BTreeMap::new();
        for (name, t) in self.tensors {
            let new = rename(&name);
            if let Some((other, _)) = out.get(&new) {
                return Err(Error::Checkpoint { file: self.origin.clone(), message: format!("tensors `{other}` and `{name}` both map to `{new}`") });
            }
            out.insert(new, (name, t));
        }
        Ok(Self { tensors: out.into_iter().map(|(k, (_, t))| (k, t)).collect(), origin: self.origin })
    }

    /// Only the tensors `keep` accepts (a checkpoint's tensors that no module reads, e.g.
    /// Qwen3.5's multi-token-prediction `mtp.*`, which transformers ignores too).
    pub fn retain(mut self, keep: impl Fn(&str) -> bool) -> Self {
        self.tensors.retain(|name, _| keep(name));
        self
    }

    pub fn get(&self, name: &str) -> Option<&HostTensor> {
        self.tensors.get(name)
    }

    pub fn len(&self) -> usize {
        self.tensors.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tensors.is_empty()
    }
}

/// What loading left out.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LoadReport {
    /// Parameters of the module that the source did not have (they keep their values).
    pub missing: Vec<String>,
    /// Tensors of the source that no parameter took.
    pub unexpected: Vec<String>,
    /// Parameters that were loaded.
    pub loaded: Vec<String>,
}

impl LoadReport {
    /// An error naming every missing and unexpected tensor, unless there are none.
    pub fn strict(&self, origin: &str) -> Result<()> {
        if self.missing.is_empty() && self.unexpected.is_empty() {
            return Ok(());
        }
        let mut msg = String::new();
        if !self.missing.is_empty() {
            msg += &format!("missing tensors: {}", self.missing.join(", "));
        }
        if !self.unexpected.is_empty() {
            if !msg.is_empty() {
                msg += "; ";
            }
            msg += &format!("unexpected tensors: {}", self.unexpected.join(", "));
        }
        Err(Error::Checkpoint { file: origin.to_string(), message: msg })
    }
}

struct Load<'a> {
    stack: ModulePath,
    source: &'a TensorSource,
    /// Only parameters whose path starts with one of these (all when empty).
    prefixes: &'a [String],
    /// Prepended to a parameter's path to find its tensor in the source.
    source_prefix: &'a str,
    used: BTreeSet<String>,
    report: LoadReport,
    error: Option<Error>,
}

impl Load<'_> {
    fn selected(&self, path: &str) -> bool {
        self.prefixes.is_empty() || self.prefixes.iter().any(|p| path == p || path.starts_with(&format!("{p}.")))
    }
}

impl<B: Backend> ModuleMapper<B> for Load<'_> {
    fn enter_module(&mut self, name: &str, container_type: &str) {
        self.stack.enter(name, container_type);
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.stack.exit();
    }
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<B, D>>) -> Param<Tensor<B, D>> {
        let path = self.stack.path();
        if self.error.is_some() || !self.selected(&path) {
            return param;
        }
        let key = format!("{}{}", self.source_prefix, path);
        let Some(host) = self.source.get(&key) else {
            self.report.missing.push(key);
            return param;
        };
        let transposed = self.stack.is_linear_weight() && D == 2;
        let mut want = param.lazy_shape().to_vec();
        if transposed {
            want.reverse();
        }
        if host.shape != want {
            self.error = Some(Error::Checkpoint {
                file: self.source.origin.clone(),
                message: format!("tensor `{key}` has shape {:?}, the model expects {:?}", host.shape, want),
            });
            return param;
        }
        // Keep burn's lazy initialisation: a parameter never materialised is not randomly
        // initialised just to be overwritten (minutes and twice the memory for a 4B model). It
        // takes the device's default float dtype, as its initialiser would have.
        let device = param.lazy_device();
        let dtype = if param.is_initialized() { param.val().dtype() } else { Tensor::<B, 1>::empty([0], &device).dtype() };
        let options = TensorCreationOptions::new(device).with_dtype(dtype);
        let data = host.data.clone().convert_dtype(dtype);
        let mut value = Tensor::<B, D>::from_data(data, options);
        if transposed {
            value = value.transpose();
        }
        self.used.insert(key.clone());
        self.report.loaded.push(key);
        let id = param.id;
        param.transform_for_load(value, id)
    }
}

/// Options of [`load_module`].
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    /// Load only parameters under these module paths (StarVLA's `reload_modules`); all when empty.
    pub only: Vec<String>,
    /// The source's names carry this prefix before the module's own paths.
    pub source_prefix: String,
}

/// Replaces `module`'s parameters with the source's tensors of the same names.
/// Returns the module and a report of missing and unexpected names; shape mismatches and
/// unreadable dtypes are errors that name the tensor.
pub fn load_module<B: Backend, M: Module<B>>(module: M, source: &TensorSource, options: &LoadOptions) -> Result<(M, LoadReport)> {
    let mut loader = Load {
        stack: ModulePath::default(),
        source,
        prefixes: &options.only,
        source_prefix: &options.source_prefix,
        used: BTreeSet::new(),
        report: LoadReport::default(),
        error: None,
    };
    let module = module.map(&mut loader);
    if let Some(e) = loader.error {
        return Err(e);
    }
    let mut report = loader.report;
    report.unexpected = source
        .names()
        .filter(|n| !loader.used.contains(*n))
        .filter(|n| {
            n.starts_with(options.source_prefix.as_str())
                && (options.only.is_empty() || {
                    let rest = &n[options.source_prefix.len()..];
                    options.only.iter().any(|p| rest == p || rest.starts_with(&format!("{p}.")))
                })
        })
        .map(str::to_string)
        .collect();
    Ok((module, report))
}
