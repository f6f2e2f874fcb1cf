//! The one path from a trained model to actions in robot units, shared by the policy server,
//! the simulator's evaluation and the trainer's closed loop:
//!
//! 1. [`Policy::load`] opens a StarVLA run directory (`config.yaml`, `dataset_statistics.json`,
//!    `checkpoints/steps_<N>_model.safetensors`) and loads the weights strictly: every tensor
//!    the model has must be in the file and the file may hold no other.
//! 2. [`Policy::predict`] prepares each raw example as the training data pipeline did (camera
//!    images resized to `datasets.vla_data.obs_image_size`, the state normalised with its
//!    embodiment's statistics, or dropped when the run trained without state), runs
//!    `predict_action`, keeps the embodiment's leading action dimensions (a padded
//!    cross-embodiment model predicts more) and un-normalises them.
//!
//! Normalisation modes come from [`VlaDataConfig::norm_modes`], the same call the data pipeline
//! makes. The model is any [`Framework`]: an owned [`AnyFramework`] from a run directory, or a
//! borrowed model the trainer is training (`&F` is a `Framework` too).
//!
//! ```
//! use burn::backend::NdArray;
//! use starvla_core::config::TrainConfig;
//! use starvla_core::statistics::{DatasetStatistics, EmbodimentStats, KeyStats};
//! use starvla_core::{Example, RgbImage};
//! use starvla_models::frameworks::build;
//! use starvla_models::policy::Policy;
//!
//! let cfg = TrainConfig::from_yaml_str(
//!     "framework: {name: VitOFT, vit: {image_size: 16, patch_size: 8, hidden_size: 16, num_layers: 1, num_heads: 2, \
//!      intermediate_size: 32}, action_model: {action_dim: 2, action_horizon: 4}}\n\
//!      datasets: {vla_data: {data_mix: demo, action_norm: min_max, obs_image_size: [16, 16]}}",
//!     "inline.yaml",
//! )?;
//! let range = |lo: f64, hi: f64| KeyStats { mean: vec![0.0; 2], std: vec![1.0; 2], min: vec![lo; 2], max: vec![hi; 2],
//!     q01: vec![lo; 2], q99: vec![hi; 2], mask: None, extra: Default::default() };
//! let mut stats = DatasetStatistics::default();
//! stats.tags.insert("arm".into(), EmbodimentStats { action: range(-2.0, 2.0), state: None, num_transitions: 1,
//!     num_trajectories: 1, extra: Default::default() });
//! let model = build::<NdArray<f32>>(&cfg, &Default::default())?;
//! let policy = Policy::new(model, &cfg, stats)?;
//! let ex = Example::new(vec![RgbImage::filled(32, 32, [90, 20, 200])], "reach the block");
//! let chunks = policy.predict(&[ex], &["arm"])?;
//! assert_eq!(chunks[0].shape(), [4, 2]); // [T, D] in the embodiment's units
//! # Ok::<(), starvla_core::Error>(())
//! ```

use std::path::{Path, PathBuf};

use burn::tensor::backend::Backend;
use indexmap::IndexMap;
use starvla_core::checkpoint::RunDir;
use starvla_core::config::{TrainConfig, VlaDataConfig};
use starvla_core::normalize::{NormMode, Normalizer};
use starvla_core::resize::{Filter, resize};
use starvla_core::statistics::DatasetStatistics;
use starvla_core::tensor_io::{LoadOptions, load_module};
use starvla_core::{Error, Example, Framework, Matrix, Result, RgbImage};

use crate::frameworks::{AnyFramework, BuildContext, build_framework};

/// What a policy tells its users about the model and the run it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyInfo {
    /// `framework.name`.
    pub framework: String,
    /// Actions per chunk (`T`).
    pub action_chunk_size: usize,
    /// Action dimensions the model predicts (`D`, the padded maximum for cross-embodiment models).
    pub action_dim: usize,
    /// State dimensions the model takes; `None` when it trained without state.
    pub state_dim: Option<usize>,
    /// Embodiment tags of the statistics, in file order.
    pub unnorm_keys: Vec<String>,
    /// The embodiment used when none is named (the only one, when there is exactly one).
    pub default_unnorm_key: Option<String>,
    /// `[H, W]` camera images are resized to, as in training (`None`: passed as they come).
    pub image_size: Option<[usize; 2]>,
    /// Normalisation modes of actions and state.
    pub action_norm: NormMode,
    pub state_norm: NormMode,
    /// `datasets.vla_data.action_mode` (`None`: absolute actions).
    pub action_mode: Option<String>,
    /// `datasets.vla_data.data_mix` of the training run.
    pub data_mix: Option<String>,
    /// The checkpoint loaded (`None` for a model held by the caller).
    pub checkpoint: Option<(PathBuf, u64)>,
}

/// A model with the statistics and data settings of its training run.
pub struct Policy<B: Backend, M: Framework<B> = AnyFramework<B>> {
    model: M,
    stats: DatasetStatistics,
    normalizers: IndexMap<String, Normalizer>,
    info: PolicyInfo,
    _backend: std::marker::PhantomData<B>,
}

impl<B: Backend> Policy<B> {
    /// Loads step `step` (default: the latest in `summary.jsonl`) of the run directory `dir` onto
    /// `device`. Strict: the checkpoint must hold exactly the model's tensors.
    pub fn load(dir: &Path, step: Option<u64>, device: &B::Device) -> Result<Self> {
        let run = RunDir::open(dir)?;
        let step = match step {
            Some(s) => s,
            None => run.latest_step()?.ok_or_else(|| Error::Checkpoint {
                file: run.summary_path().display().to_string(),
                message: "no completed checkpoint is listed (summary.jsonl is empty or absent); name a step".into(),
            })?,
        };
        let cfg = run.read_config()?;
        let stats = run.read_statistics()?;
        // The framework from its saved section (and the data settings its prompt depends on);
        // each head from its own part of `framework.action_model`.
        let model: AnyFramework<B> = build_framework(&cfg.framework, &BuildContext::of(&cfg), device)?;
        let (model, report) = load_module(model, &run.load_model(step)?, &LoadOptions::default())?;
        report.strict(&run.model_path(step).display().to_string())?;
        let mut policy = Self::new(model, &cfg, stats)?;
        policy.info.checkpoint = Some((dir.to_path_buf(), step));
        Ok(policy)
    }
}

impl<B: Backend, M: Framework<B>> Policy<B, M> {
    /// Wraps a model already built; `cfg` is its run's config (`datasets.vla_data` gives the
    /// normalisation modes, the image size and whether state goes in) and `stats` its statistics.
    pub fn new(model: M, cfg: &TrainConfig, stats: DatasetStatistics) -> Result<Self> {
        if stats.tags.is_empty() {
            return Err(Error::Statistics("dataset_statistics.json has no embodiment".into()));
        }
        let vla = cfg.datasets.vla_data.clone().unwrap_or_else(no_data_config);
        let (action_norm, state_norm) = vla.norm_modes();
        let mut normalizers = IndexMap::new();
        for (tag, s) in &stats.tags {
            if s.action.dim() > model.action_dim() {
                return Err(Error::Statistics(format!("`{tag}` has {} action dims, the model predicts {}", s.action.dim(), model.action_dim())));
            }
            if vla.include_state && s.state.is_none() {
                return Err(Error::Statistics(format!("`{tag}` has no state statistics, but the run trained with datasets.vla_data.include_state")));
            }
            normalizers.insert(tag.clone(), Normalizer::new(s, action_norm, state_norm)?);
        }
        let state_dim = vla.include_state.then(|| {
            cfg.framework.action_model.state_dim().unwrap_or_else(|| stats.tags.values().filter_map(|s| s.state.as_ref()).map(|s| s.dim()).max().unwrap_or(0))
        });
        let info = PolicyInfo {
            framework: model.name().to_string(),
            action_chunk_size: model.action_horizon(),
            action_dim: model.action_dim(),
            state_dim,
            unnorm_keys: stats.tags.keys().cloned().collect(),
            default_unnorm_key: stats.single_tag().map(str::to_string),
            image_size: vla.obs_image_size,
            action_norm,
            state_norm,
            action_mode: vla.action_mode.clone(),
            data_mix: cfg.datasets.vla_data.as_ref().map(|v| v.data_mix.clone()),
            checkpoint: None,
        };
        Ok(Self { model, stats, normalizers, info, _backend: std::marker::PhantomData })
    }

    pub fn info(&self) -> &PolicyInfo {
        &self.info
    }

    pub fn model(&self) -> &M {
        &self.model
    }

    /// Action dimensions of embodiment `key` (what [`Policy::predict`] returns per step).
    pub fn action_dim_of(&self, key: &str) -> Result<usize> {
        Ok(self.stats.get(key)?.action.dim())
    }

    /// The embodiment to act as when the caller names `asked`: that one (which must exist), else
    /// the default; `fallback` (e.g. a simulator task's robot tag) is tried when the statistics
    /// have several embodiments and none is asked for.
    pub fn unnorm_key(&self, asked: Option<&str>, fallback: Option<&str>) -> Result<String> {
        let known = || self.info.unnorm_keys.join(", ");
        match asked {
            Some(k) if self.normalizers.contains_key(k) => Ok(k.to_string()),
            Some(k) => Err(Error::Input(format!("unknown unnorm_key `{k}`; this checkpoint has: {}", known()))),
            None => self
                .info
                .default_unnorm_key
                .clone()
                .or_else(|| fallback.filter(|f| self.normalizers.contains_key(*f)).map(str::to_string))
                .ok_or_else(|| Error::Input(format!("no unnorm_key given and the checkpoint has several embodiments; name one of: {}", known()))),
        }
    }

    /// One `[T, D_key]` chunk in robot units per example; `keys[i]` is the embodiment of
    /// `examples[i]`. Examples are raw: images at any size, state un-normalised.
    pub fn predict(&self, examples: &[Example], keys: &[&str]) -> Result<Vec<Matrix>> {
        if keys.len() != examples.len() {
            return Err(Error::Input(format!("{} embodiment keys for {} examples", keys.len(), examples.len())));
        }
        let prepared = examples.iter().zip(keys).enumerate().map(|(i, (ex, key))| self.prepare(i, ex, key)).collect::<Result<Vec<_>>>()?;
        let out = self.model.predict_action(&prepared)?;
        let [b, t, d] = out.dims();
        let flat = out.into_data().convert::<f32>().to_vec::<f32>().map_err(|e| Error::Input(format!("reading actions: {e:?}")))?;
        (0..b).map(|i| self.to_robot_units(&flat[i * t * d..(i + 1) * t * d], t, d, keys[i])).collect()
    }

    /// Example `i` as the model saw examples in training: the embodiment's tag, images at the
    /// training size, the state normalised (or dropped when the run trained without it).
    fn prepare(&self, i: usize, ex: &Example, key: &str) -> Result<Example> {
        let norm = self.normalizer(key)?;
        let images = ex.images.iter().map(|im| training_image(im, self.info.image_size)).collect();
        let mut out = Example::new(images, ex.instruction.clone()).with_robot_tag(key.to_string());
        if self.info.state_dim.is_some() {
            let mut state = ex
                .state
                .clone()
                .ok_or_else(|| Error::Input(format!("example {i} has no `state`, but the model trained with it (datasets.vla_data.include_state)")))?;
            if let Some(sn) = &norm.state {
                sn.normalize(&mut state).map_err(|e| Error::Input(format!("example {i} state: {e}")))?;
            }
            out = out.with_state(state);
        }
        Ok(out)
    }

    /// `[T, D]` normalised model output -> `[T, D_key]` in the embodiment's units.
    fn to_robot_units(&self, flat: &[f32], t: usize, d: usize, key: &str) -> Result<Matrix> {
        let norm = self.normalizer(key)?;
        let dk = norm.action.dim();
        let mut m = Matrix::zeros(t, dk);
        for r in 0..t {
            m.row_mut(r).copy_from_slice(&flat[r * d..r * d + dk]);
        }
        norm.action.unnormalize(&mut m)?;
        Ok(m)
    }

    fn normalizer(&self, key: &str) -> Result<&Normalizer> {
        self.normalizers.get(key).ok_or_else(|| Error::Input(format!("unknown unnorm_key `{key}`; this checkpoint has: {}", self.info.unnorm_keys.join(", "))))
    }
}

/// A run without `datasets.vla_data`: the defaults (no state, images as they come).
fn no_data_config() -> VlaDataConfig {
    serde_json::from_value(serde_json::json!({})).expect("every field of VlaDataConfig has a default")
}

/// `image` at the training size `[H, W]` (bicubic, as the data pipeline resizes); unchanged when
/// it already has that size or no size is set.
pub fn training_image(image: &RgbImage, size: Option<[usize; 2]>) -> RgbImage {
    match size {
        Some([h, w]) if image.height() != h || image.width() != w => resize(image, w, h, Filter::Bicubic),
        _ => image.clone(),
    }
}
