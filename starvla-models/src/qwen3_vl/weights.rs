//! An HF snapshot directory: `model.safetensors`, or shards listed by
//! `model.safetensors.index.json`; tensors in f32, bf16 or f16, names as HF writes them.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{DType, Tensor, backend::Backend};
use starvla_core::tensor_io::TensorSource;
use starvla_core::{Error, Result};

/// The weight files of a snapshot, in load order.
pub fn weight_files(dir: &Path) -> Result<Vec<PathBuf>> {
    weight_files_named(dir, "model")
}

/// The weight files `{stem}.safetensors`, or the shards `{stem}.safetensors.index.json` lists
/// (transformers' stem is `model`, diffusers' `diffusion_pytorch_model`).
pub fn weight_files_named(dir: &Path, stem: &str) -> Result<Vec<PathBuf>> {
    let index = dir.join(format!("{stem}.safetensors.index.json"));
    if index.exists() {
        let text = std::fs::read_to_string(&index).map_err(|e| Error::io(&index, e))?;
        let json: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::Parse { file: index.display().to_string(), message: e.to_string() })?;
        let map = json
            .get("weight_map")
            .and_then(|m| m.as_object())
            .ok_or_else(|| Error::Parse { file: index.display().to_string(), message: "no `weight_map` object".into() })?;
        let files: BTreeSet<&str> = map.values().filter_map(|v| v.as_str()).collect();
        if files.is_empty() {
            return Err(Error::Parse { file: index.display().to_string(), message: "an empty `weight_map`".into() });
        }
        return Ok(files.into_iter().map(|f| dir.join(f)).collect());
    }
    let single = dir.join(format!("{stem}.safetensors"));
    if single.exists() {
        return Ok(vec![single]);
    }
    Err(Error::Checkpoint { file: dir.display().to_string(), message: format!("neither {stem}.safetensors nor {stem}.safetensors.index.json found") })
}

/// Every tensor of a snapshot, shards merged (a name in two shards is an error).
pub fn load_snapshot_tensors(dir: &Path) -> Result<TensorSource> {
    load_tensor_files(dir, weight_files(dir)?)
}

/// Every tensor of `files` (from [`weight_files_named`]), merged; `dir` names the source.
pub fn load_tensor_files(dir: &Path, files: Vec<PathBuf>) -> Result<TensorSource> {
    let mut files = files.into_iter();
    let first = files.next().ok_or_else(|| Error::Checkpoint { file: dir.display().to_string(), message: "no weight files".into() })?;
    let mut source = TensorSource::from_file(&first)?;
    for f in files {
        source.merge(TensorSource::from_file(&f)?)?;
    }
    source.origin = dir.display().to_string();
    Ok(source)
}

/// Floating-point precision of the parameters (and so of the activations).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    F32,
    Bf16,
}

impl Precision {
    pub fn dtype(self) -> DType {
        match self {
            Precision::F32 => DType::F32,
            Precision::Bf16 => DType::BF16,
        }
    }

    /// `f32` or `bf16`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "f32" | "float32" => Ok(Precision::F32),
            "bf16" | "bfloat16" => Ok(Precision::Bf16),
            other => Err(Error::Input(format!("unknown dtype `{other}` (expected f32 or bf16)"))),
        }
    }
}

/// Casts every float parameter of a module to `dtype`.
pub fn cast_module<B: Backend, M: Module<B>>(module: M, dtype: DType) -> M {
    struct Cast(DType);
    impl<B: Backend> ModuleMapper<B> for Cast {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<B, D>>) -> Param<Tensor<B, D>> {
            let (id, tensor, mapper) = param.consume();
            let value = if tensor.dtype() == self.0 {
                tensor
            } else {
                // The cast tensor must be a new leaf: left as a node of the autodiff graph it would
                // pass its gradient to the old parameter and the optimizer would find none for it.
                let require_grad = tensor.is_require_grad();
                tensor.cast(self.0).detach().set_require_grad(require_grad)
            };
            Param::from_mapped_value(id, value, mapper)
        }
    }
    module.map(&mut Cast(dtype))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::{Autodiff, NdArray};
    use burn::module::AutodiffModule;
    use burn::nn::{Linear, LinearConfig};
    use burn::optim::GradientsParams;

    type AB = Autodiff<NdArray<f32>>;

    /// A cast module still trains: every parameter gets a gradient in the new dtype. (bf16 is not
    /// available on the CPU backend; f64 exercises the same path.)
    #[test]
    fn cast_parameters_receive_gradients() {
        let device = Default::default();
        let linear: Linear<AB> = cast_module(LinearConfig::new(3, 2).init(&device), DType::F64);
        let x = Tensor::<AB, 2>::ones([4, 3], &device).cast(DType::F64);
        let loss = linear.forward(x).sum();
        let grads = GradientsParams::from_grads(loss.backward(), &linear);
        let weight = grads.get::<NdArray<f32>, 2>(linear.weight.id).expect("weight gradient");
        assert_eq!(weight.dtype(), DType::F64);
        assert_eq!(weight.into_data().to_vec::<f64>().unwrap(), vec![4.0; 6]);
        let bias = linear.bias.as_ref().unwrap();
        assert!(grads.get::<NdArray<f32>, 1>(bias.id).is_some(), "bias gradient");
        // The frozen state survives the cast too.
        let frozen: Linear<AB> = cast_module(LinearConfig::new(3, 2).init(&device).no_grad(), DType::F64);
        assert!(!frozen.weight.val().is_require_grad());
        let _ = frozen.valid();
    }
}
