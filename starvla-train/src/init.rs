//! Where a run's weights start: the framework as built (random, or an HF backbone snapshot the
//! builder loaded), then `trainer.pretrained_checkpoint` (restricted to `reload_modules`), then
//! LoRA adapters attached to the projections `lora.target_modules` selects.

use std::path::Path;

use burn::module::Module;
use burn::tensor::backend::Backend;
use starvla_core::checkpoint::resolve_weights;
use starvla_core::config::TrainConfig;
use starvla_core::nn::attach_lora;
use starvla_core::tensor_io::{LoadOptions, TensorSource, load_module};
use starvla_core::{Error, Result};

/// Loads `trainer.pretrained_checkpoint` into `model` when set. With `reload_modules`, only
/// those module paths are loaded and every parameter under them must be in the file; without,
/// every tensor whose name matches is loaded and the rest are reported. A checkpoint that fills
/// nothing is an error.
pub fn load_pretrained<B: Backend, M: Module<B>>(cfg: &TrainConfig, model: M, progress: bool) -> Result<M> {
    let Some(ckpt) = &cfg.trainer.pretrained_checkpoint else {
        return Ok(model);
    };
    let file = resolve_weights(Path::new(ckpt)).map_err(|e| Error::config("config", "trainer.pretrained_checkpoint", e.to_string()))?;
    let source = TensorSource::from_file(&file)?;
    let only = cfg.trainer.reload_modules.clone();
    let (model, report) = load_module(model, &source, &LoadOptions { only: only.clone(), source_prefix: String::new() })?;
    let origin = file.display().to_string();
    if report.loaded.is_empty() {
        return Err(Error::Checkpoint {
            file: origin,
            message: format!(
                "no tensor of this checkpoint matches a parameter of `{}`{}",
                cfg.framework.name,
                if only.is_empty() { String::new() } else { format!(" under {only:?}") }
            ),
        });
    }
    if !only.is_empty() && !report.missing.is_empty() {
        let n = report.missing.len();
        let shown: Vec<&String> = report.missing.iter().take(8).collect();
        return Err(Error::Checkpoint {
            file: origin,
            message: format!("trainer.reload_modules {only:?}: {n} parameters are not in the checkpoint, e.g. {shown:?}"),
        });
    }
    if progress {
        eprintln!(
            "initialised {} tensors from {origin}{}; {} parameters keep their initial values, {} tensors of the file are unused",
            report.loaded.len(),
            if only.is_empty() { String::new() } else { format!(" (reload_modules {only:?})") },
            report.missing.len(),
            report.unexpected.len()
        );
    }
    Ok(model)
}

/// Attaches LoRA adapters when the config has a `lora:` block.
pub fn attach_adapters<B: Backend, M: Module<B>>(cfg: &TrainConfig, model: M, progress: bool) -> Result<M> {
    let Some(spec) = &cfg.lora else {
        return Ok(model);
    };
    if starvla_core::tensor_io::param_shapes::<B, M>(&model).keys().any(|p| starvla_core::nn::is_lora_param(p)) {
        // Already adapted by the caller (e.g. under a seeding lock): keep those adapters.
        return Ok(model);
    }
    let (model, adapted) = attach_lora::<B, M>(model, spec)?;
    if progress {
        eprintln!("LoRA r={} alpha={} on {} projections (e.g. {})", spec.r, spec.lora_alpha, adapted.len(), adapted.first().map(String::as_str).unwrap_or(""));
    }
    Ok(model)
}
