//! Training on the config's LeRobot mixture (`datasets.vla_data`), read by starvla-data.

use std::sync::Arc;

use burn::module::AutodiffModule;
use burn::tensor::backend::AutodiffBackend;
use starvla_core::checkpoint::RunDir;
use starvla_core::config::{TrainConfig, VitConfig};
use starvla_core::{Error, Example, Framework, Result};
use starvla_data::loader::{Loader, LoaderOptions};
use starvla_data::mixture::{Mixture, MixtureEntry, MixtureOptions, vla_mixture};
use starvla_models::frameworks::{AnyFramework, BackboneKind, build};

use crate::data::BatchSource;
use crate::metrics::ClosedLoop;
use crate::trainer::{TrainOptions, action_mse, train_with_closed_loop};

/// Batches of a mixture through the prefetching loader; batch `k` is batch `k % per_epoch` of
/// epoch `k / per_epoch`, so a resumed run continues exactly where it stopped.
pub struct MixtureSource {
    mixture: Arc<Mixture>,
    options: LoaderOptions,
    loader: Option<Loader>,
    per_epoch: u64,
    cursor: u64,
}

impl MixtureSource {
    pub fn new(mixture: Arc<Mixture>, options: LoaderOptions) -> Result<Self> {
        let per_epoch = (mixture.len() / options.batch_size.max(1)) as u64;
        if per_epoch == 0 {
            return Err(Error::Input(format!("the mixture has {} samples per epoch, fewer than one batch of {}", mixture.len(), options.batch_size)));
        }
        Ok(Self { mixture, options, loader: None, per_epoch, cursor: 0 })
    }
}

impl BatchSource for MixtureSource {
    fn next_batch(&mut self) -> Result<Vec<Example>> {
        loop {
            if self.loader.is_none() {
                let o = LoaderOptions { epoch: self.cursor / self.per_epoch, start_batch: (self.cursor % self.per_epoch) as usize, ..self.options };
                self.loader = Some(Loader::new(self.mixture.clone(), o));
            }
            match self.loader.as_mut().and_then(Iterator::next) {
                Some(batch) => {
                    self.cursor += 1;
                    return batch;
                }
                None => self.loader = None, // end of the epoch: the next one starts
            }
        }
    }

    fn cursor(&self) -> u64 {
        self.cursor
    }

    fn seek(&mut self, cursor: u64) {
        self.cursor = cursor;
        self.loader = None;
    }
}

/// What a mixture run reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct MixtureReport {
    pub run_dir: std::path::PathBuf,
    pub steps: u64,
    pub first_loss: f64,
    pub final_loss: f64,
    /// Action MSE (normalised units) on the held-out dataset when one was given, else on a batch
    /// drawn from the mixture with an unused epoch.
    pub eval_action_mse: f64,
    /// Whether `eval_action_mse` comes from held-out episodes.
    pub eval_heldout: bool,
    /// The closed-loop evaluation at the last step (`trainer.sim_eval`).
    pub closed_loop: Option<ClosedLoop>,
}

/// At most this many held-out frames go into the final action error.
const HELDOUT_FRAMES: u64 = 256;

/// Samples of the held-out dataset `dir`, normalised with the training statistics.
fn heldout_examples(dir: &std::path::Path, cfg: &starvla_core::config::VlaDataConfig, mixture: &Mixture, horizon: usize, seed: u64) -> Result<Vec<Example>> {
    let tag = mixture
        .statistics
        .single_tag()
        .ok_or_else(|| Error::Input("a held-out dataset needs a single-embodiment mixture (its statistics normalise it)".into()))?;
    let root = dir.parent().unwrap_or(std::path::Path::new("."));
    let name = dir.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
    let entry = MixtureEntry { dataset: name, weight: 1.0, robot_type: tag.to_string() };
    let mut options = MixtureOptions::from_config(cfg, horizon, seed);
    options.stats = Some(mixture.statistics.tags.clone());
    let heldout = Mixture::open(root, &[entry], cfg, &options)?;
    let n = (heldout.len() as u64).min(HELDOUT_FRAMES);
    (0..n).map(|i| heldout.get(0, i)).collect()
}

/// Trains the framework of `cfg` on its LeRobot mixture.
pub fn run_mixture<AB: AutodiffBackend>(cfg: &TrainConfig, device: &AB::Device, options: &TrainOptions) -> Result<MixtureReport> {
    run_mixture_with::<AB>(cfg, device, options, None)
}

/// [`run_mixture`], reporting the final action error on the dataset `heldout` (same embodiment,
/// other episodes) when given. With `trainer.sim_eval` (and the `sim` feature) the policy is also
/// evaluated closed loop at every `eval_interval`.
pub fn run_mixture_with<AB: AutodiffBackend>(
    cfg: &TrainConfig,
    device: &AB::Device,
    options: &TrainOptions,
    heldout: Option<&std::path::Path>,
) -> Result<MixtureReport> {
    let (cfg, mixture, horizon) = resolve_against_data::<AB>(cfg, device)?;
    let vla = cfg.datasets.vla_data.as_ref().expect("checked by resolve_against_data");
    let heldout_batch = heldout.map(|dir| heldout_examples(dir, vla, &mixture, horizon, cfg.seed)).transpose()?;
    // A wrong simulator task fails here, before the run directory exists.
    #[cfg(feature = "sim")]
    let evaluator = crate::sim_eval::SimEvaluator::from_config(&cfg, &mixture.statistics, &cfg.run_dir(), options.progress)?;
    let run = RunDir::create(cfg.run_dir())?;
    run.write_config(&cfg)?;
    run.write_statistics(&mixture.statistics)?;
    for line in cfg.ignored_report() {
        eprintln!("note: {line}");
    }
    let model = build_for_data::<AB>(&cfg, device, &mixture, &run)?;
    let b = vla.per_device_batch_size.max(1);
    let eval_batch = match &heldout_batch {
        Some(h) => h[..h.len().min(b)].to_vec(),
        None => (0..b as u64).map(|i| mixture.get(u64::MAX, i)).collect::<Result<Vec<_>>>()?,
    };
    #[cfg(feature = "sim")]
    let mut hook = evaluator.as_ref().map(|e| move |step: u64, m: &<AnyFramework<AB> as AutodiffModule<AB>>::InnerModule| e.evaluate(step, m));
    #[cfg(feature = "sim")]
    let hook = hook.as_mut().map(|h| h as crate::trainer::ClosedLoopHook<'_, _>);
    #[cfg(not(feature = "sim"))]
    let hook = None;
    let mut source = MixtureSource::new(mixture, LoaderOptions::from_config(vla, 0))?;
    let outcome = match crate::data::conversation_source(&cfg)? {
        Some(vlm) => train_with_closed_loop::<AB, _>(&cfg, model, &mut crate::data::CoTrainSource::new(source, vlm), Some(&eval_batch), &run, options, hook)?,
        None => train_with_closed_loop::<AB, _>(&cfg, model, &mut source, Some(&eval_batch), &run, options, hook)?,
    };
    let final_batch = heldout_batch.as_deref().unwrap_or(&eval_batch);
    let report = MixtureReport {
        run_dir: run.root().to_path_buf(),
        steps: outcome.steps,
        first_loss: outcome.history.first().map_or(f64::NAN, |l| l.loss),
        final_loss: outcome.history.last().map_or(f64::NAN, |l| l.loss),
        eval_action_mse: action_mse(&outcome.model.valid(), final_batch)?,
        eval_heldout: heldout_batch.is_some(),
        closed_loop: outcome.history.iter().rev().find_map(|l| l.closed_loop.clone()),
    };
    let path = run.root().join("report.json");
    starvla_core::atomic::write_atomic(&path, serde_json::to_string_pretty(&report).expect("json").as_bytes())?;
    Ok(report)
}

/// The config as it runs on this data, its mixture and the chunk length: the image size the
/// pipeline resizes to written into the resolved config (a policy loaded from the run resizes
/// the same way), the ViT's camera count from the data, and the data checked against the model
/// (state wanted and configured, action width within the model's).
fn resolve_against_data<AB: AutodiffBackend>(cfg: &TrainConfig, device: &AB::Device) -> Result<(TrainConfig, Arc<Mixture>, usize)> {
    let mut cfg = cfg.clone();
    let vla = cfg.datasets.vla_data.as_mut().ok_or_else(|| Error::config("config", "datasets.vla_data", "missing"))?;
    vla.obs_image_size = Some(vla.image_size());
    let vla = vla.clone();
    // The horizon the framework will predict decides the chunk the loader cuts.
    let probe_model = build::<AB>(&cfg, device)?;
    let horizon = probe_model.action_horizon();
    let backbone = probe_model.backbone_kind();
    drop(probe_model);
    let mixture = Arc::new(vla_mixture(&vla, horizon, cfg.seed)?);
    let probe = mixture.get(0, 0)?;
    if backbone == BackboneKind::Vit {
        let vit = cfg.framework.vit.get_or_insert_with(VitConfig::default);
        vit.num_cameras.get_or_insert(probe.images.len());
    }
    if vla.include_state && cfg.framework.action_model.state_dim().is_none() {
        return Err(Error::config("config", "framework.action_model.state_dim", "datasets.vla_data.include_state is true: set the state dimension"));
    }
    let width = probe.action.as_ref().map_or(0, |a| a.cols());
    if width > cfg.framework.action_model.padded_action_dim() {
        return Err(Error::config(
            "config",
            "framework.action_model.action_dim",
            format!(
                "the mixture's actions have {width} dims, more than the model's {} (set action_dim or max_action_dim)",
                cfg.framework.action_model.padded_action_dim()
            ),
        ));
    }
    #[cfg(not(feature = "sim"))]
    if cfg.trainer.sim_eval.is_some() {
        return Err(Error::Unsupported("trainer.sim_eval: closed-loop evaluation needs the `sim` feature of starvla-train (starvla-sim, MuJoCo)".into()));
    }
    Ok((cfg, mixture, horizon))
}

/// The framework, seeded by `seed` (initial weights and any noise the heads sample, as
/// StarVLA's `set_seed`); a FAST head fits its action BPE on (up to 4096) training chunks, saved
/// in the run directory.
fn build_for_data<AB: AutodiffBackend>(cfg: &TrainConfig, device: &AB::Device, mixture: &Mixture, run: &RunDir) -> Result<AnyFramework<AB>> {
    AB::seed(device, cfg.seed);
    let model: AnyFramework<AB> = build(cfg, device)?;
    if !model.fits_to_data() {
        return Ok(model);
    }
    let n = mixture.len().min(4096) as u64;
    let fit = (0..n).map(|i| mixture.get(0, i)).collect::<Result<Vec<_>>>()?;
    model.fit_to_data(&fit, run.root())
}
