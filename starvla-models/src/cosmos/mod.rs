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

use crate::qwen3_vl::weights::{Precision, cast_module, load_snapshot_tensors};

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
/// shards), else transformers' names.
pub fn load_diffusers_tensors(dir: &Path) -> Result<starvla_core::tensor_io::TensorSource> {
    let single = dir.join("diffusion_pytorch_model.safetensors");
    let index = dir.join("diffusion_pytorch_model.safetensors.index.json");
    if single.exists() {
        let mut s = starvla_core::tensor_io::TensorSource::from_file(&single)?;
        s.origin = dir.display().to_string();
        return Ok(s);
    }
    if index.exists() {
        let text = std::fs::read_to_string(&index).map_err(|e| starvla_core::Error::io(&index, e))?;
        let json: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| starvla_core::Error::Parse { file: index.display().to_string(), message: e.to_string() })?;
        let files: std::collections::BTreeSet<&str> = json
            .get("weight_map")
            .and_then(|m| m.as_object())
            .ok_or_else(|| starvla_core::Error::Parse { file: index.display().to_string(), message: "no `weight_map` object".into() })?
            .values()
            .filter_map(|v| v.as_str())
            .collect();
        let mut files = files.into_iter();
        let first = files.next().ok_or_else(|| starvla_core::Error::Parse { file: index.display().to_string(), message: "an empty `weight_map`".into() })?;
        let mut source = starvla_core::tensor_io::TensorSource::from_file(&dir.join(first))?;
        for f in files {
            source.merge(starvla_core::tensor_io::TensorSource::from_file(&dir.join(f))?)?;
        }
        source.origin = dir.display().to_string();
        return Ok(source);
    }
    load_snapshot_tensors(dir)
}
