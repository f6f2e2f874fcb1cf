//! Cosmos-Predict2, the world-model backbone of StarVLA's WM4A frameworks (`CosmoPredict2GR00T`,
//! `...OFT`, `...PI`). Built so far: the DiT ([`model`], diffusers' `CosmosTransformer3DModel`,
//! with [`config`] mirroring `transformer/config.json`) and its text encoder ([`crate::t5`]).
//! Not yet: the Wan2.1 VAE encoder (`vae/`), and the `Backbone` that composes them for the heads.

pub mod config;
pub mod model;

use std::path::Path;

use burn::tensor::backend::Backend;
use starvla_core::Result;
use starvla_core::tensor_io::{LoadOptions, load_module};

pub use config::CosmosTransformerConfig;
pub use model::{CosmosOutput, CosmosTransformer3DModel, cosmos_rotary};

use crate::qwen3_vl::weights::{Precision, cast_module, load_tensor_files, weight_files, weight_files_named};

impl<B: Backend> CosmosTransformer3DModel<B> {
    /// The DiT of a diffusers snapshot's `transformer/` folder (`config.json`,
    /// `diffusion_pytorch_model.safetensors` or its shards; `model.safetensors` is read too), in
    /// `precision`; every tensor must match.
    pub fn from_dir(dir: &Path, precision: Precision, device: &B::Device) -> Result<Self> {
        let cfg = CosmosTransformerConfig::from_file(&dir.join("config.json"))?;
        let source = load_diffusers_tensors(dir)?;
        let (model, report) = load_module(Self::init(&cfg, device), &source, &LoadOptions::default())?;
        report.strict(&dir.display().to_string())?;
        Ok(match precision {
            Precision::F32 => model,
            other => cast_module(model, other.dtype()),
        })
    }
}

/// A diffusers component's tensors: `diffusion_pytorch_model.safetensors` (or its index and
/// shards), else transformers' `model.*` names.
pub fn load_diffusers_tensors(dir: &Path) -> Result<starvla_core::tensor_io::TensorSource> {
    let files = weight_files_named(dir, "diffusion_pytorch_model").or_else(|_| weight_files(dir))?;
    load_tensor_files(dir, files)
}
