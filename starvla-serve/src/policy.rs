//! The model behind the server: a [`Policy`] takes examples and the embodiment of each, and
//! returns un-normalised action chunks. [`FrameworkPolicy`] wraps any starvla [`Framework`]
//! loaded from a StarVLA run directory; tests and the benchmark use cheap stand-ins.

use std::path::{Path, PathBuf};

use burn::tensor::backend::Backend;
use starvla_core::checkpoint::RunDir;
use starvla_core::config::TrainConfig;
use starvla_core::example::{Example, Matrix};
use starvla_core::normalize::{NormMode, Normalizer};
use starvla_core::statistics::DatasetStatistics;
use starvla_core::tensor_io::{LoadOptions, load_module};
use starvla_core::Framework;
use starvla_models::frameworks::{AnyFramework, build};

use crate::error::{Error, Result};

/// What the metadata message tells a client about the model.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyInfo {
    /// Actions per chunk (`T`).
    pub action_chunk_size: usize,
    /// Action dimensions the model predicts (`D`, padded maximum for cross-embodiment models).
    pub action_dim: usize,
    pub state_dim: Option<usize>,
    /// Embodiment tags of the statistics, in file order.
    pub unnorm_keys: Vec<String>,
    /// The key used when a request sends none (the only one, when there is exactly one).
    pub default_unnorm_key: Option<String>,
    /// Any further metadata entries (StarVLA's keys), as JSON.
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// A model that answers batches of examples with un-normalised actions.
///
/// `unnorm_keys[i]` is the embodiment of `examples[i]`, already checked against
/// [`PolicyInfo::unnorm_keys`]. The result holds one `[T, D_tag]` matrix per example.
pub trait Policy: Send + 'static {
    fn info(&self) -> PolicyInfo;
    fn predict(&mut self, examples: &[Example], unnorm_keys: &[String]) -> Result<Vec<Matrix>>;
}

/// Any starvla framework with the statistics and normalisation modes of its training run.
pub struct FrameworkPolicy<B: Backend> {
    model: AnyFramework<B>,
    stats: DatasetStatistics,
    action_mode: NormMode,
    state_mode: NormMode,
    normalizers: std::collections::HashMap<String, Normalizer>,
    info: PolicyInfo,
}

/// Where a checkpoint's parts are.
#[derive(Debug, Clone)]
pub struct CheckpointFiles {
    pub run_dir: PathBuf,
    pub step: u64,
}

impl CheckpointFiles {
    /// `dir` is a run directory (`config.yaml`, `dataset_statistics.json`, `checkpoints/`); the
    /// latest step in `summary.jsonl` unless `step` is given.
    pub fn locate(dir: &Path, step: Option<u64>) -> Result<Self> {
        let run = RunDir::open(dir)?;
        let step = match step {
            Some(s) => s,
            None => run.latest_step()?.ok_or_else(|| {
                Error::Core(starvla_core::Error::Checkpoint {
                    file: run.summary_path().display().to_string(),
                    message: "no completed checkpoint is listed (summary.jsonl is empty or absent); pass --step N".into(),
                })
            })?,
        };
        Ok(Self { run_dir: dir.to_path_buf(), step })
    }
}

impl<B: Backend> FrameworkPolicy<B> {
    /// Loads config, statistics and weights of `files` onto `device` (strict: every tensor present,
    /// none unexpected).
    pub fn load(files: &CheckpointFiles, device: &B::Device) -> Result<Self> {
        let run = RunDir::open(&files.run_dir)?;
        let cfg = run.read_config()?;
        let stats = run.read_statistics()?;
        let model: AnyFramework<B> = build(&cfg, device)?;
        let source = run.load_model(files.step)?;
        let (model, report) = load_module(model, &source, &LoadOptions::default())?;
        report.strict(&run.model_path(files.step).display().to_string())?;
        let mut extra = serde_json::Map::new();
        extra.insert("ckpt_path".into(), run.model_path(files.step).display().to_string().into());
        Self::new(model, &cfg, stats, extra)
    }

    /// Wraps an already built model; `cfg` supplies the normalisation modes and metadata.
    pub fn new(model: AnyFramework<B>, cfg: &TrainConfig, stats: DatasetStatistics, mut extra: serde_json::Map<String, serde_json::Value>) -> Result<Self> {
        if stats.tags.is_empty() {
            return Err(Error::Core(starvla_core::Error::Statistics("dataset_statistics.json has no embodiment".into())));
        }
        let vla = cfg.datasets.vla_data.as_ref();
        // The training transform: the same defaults as the data pipeline (q99 actions, min_max state).
        let action_mode = vla.and_then(|v| v.action_norm).unwrap_or(NormMode::Q99);
        let state_mode = vla.and_then(|v| v.state_norm).unwrap_or(NormMode::MinMax);
        let mut normalizers = std::collections::HashMap::new();
        for (tag, s) in &stats.tags {
            if s.action.dim() > model.action_dim() {
                return Err(Error::Core(starvla_core::Error::Statistics(format!(
                    "`{tag}` has {} action dims, the model predicts {}",
                    s.action.dim(),
                    model.action_dim()
                ))));
            }
            normalizers.insert(tag.clone(), Normalizer::new(s, action_mode, state_mode)?);
        }
        let unnorm_keys: Vec<String> = stats.tags.keys().cloned().collect();
        let am = &cfg.framework.action_model;
        let image_size = vla.and_then(|v| v.obs_image_size.map(|s| vec![s[0], s[1]]));
        extra.insert("framework".into(), cfg.framework.name.clone().into());
        extra.insert("training_data_mix".into(), vla.map(|v| v.data_mix.clone()).into());
        extra.insert("training_obs_image_size".into(), image_size.clone().into());
        extra.insert(
            "eval_image_contract".into(),
            serde_json::json!({
                "dtype": "uint8", "layout": "HWC", "channels": "RGB",
                "image_size": image_size,
                "camera_order": "as in training: primary cameras first, wrist cameras last",
                "resize": "the server's model resizes as in training; send the training resolution to match exactly"
            }),
        );
        extra.insert("action_norm".into(), action_mode.as_str().into());
        extra.insert("state_norm".into(), state_mode.as_str().into());
        let info = PolicyInfo {
            action_chunk_size: model.action_horizon(),
            action_dim: model.action_dim(),
            state_dim: am.state_dim,
            default_unnorm_key: stats.single_tag().map(str::to_string),
            unnorm_keys,
            extra,
        };
        Ok(Self { model, stats, action_mode, state_mode, normalizers, info })
    }

    pub fn model(&self) -> &AnyFramework<B> {
        &self.model
    }

    /// The normalisation modes in effect (actions, state).
    pub fn modes(&self) -> (NormMode, NormMode) {
        (self.action_mode, self.state_mode)
    }
}

impl<B: Backend> Policy for FrameworkPolicy<B>
where
    AnyFramework<B>: Send,
{
    fn info(&self) -> PolicyInfo {
        self.info.clone()
    }

    fn predict(&mut self, examples: &[Example], unnorm_keys: &[String]) -> Result<Vec<Matrix>> {
        let mut prepared = Vec::with_capacity(examples.len());
        for (i, (ex, key)) in examples.iter().zip(unnorm_keys).enumerate() {
            let norm = self.normalizers.get(key).ok_or_else(|| Error::UnknownUnnormKey {
                name: key.clone(),
                known: self.info.unnorm_keys.join(", "),
            })?;
            let mut ex = ex.clone().with_robot_tag(key.clone());
            if let Some(state) = ex.state.as_mut() {
                let sn = norm.state.as_ref().ok_or_else(|| {
                    Error::Request(format!("example {i} sends `state`, but the statistics of `{key}` have no state (the model was trained without it)"))
                })?;
                sn.normalize(state).map_err(|e| Error::Request(format!("example {i} state: {e}")))?;
            }
            prepared.push(ex);
        }
        let out = self.model.predict_action(&prepared).map_err(|e| Error::Model(e.to_string()))?;
        let [b, t, d] = out.dims();
        let data = out.into_data().convert::<f32>();
        let flat = data.as_slice::<f32>().map_err(|e| Error::Model(format!("reading actions: {e:?}")))?;
        (0..b)
            .map(|i| {
                let key = &unnorm_keys[i];
                let dk = self.stats.tags[key].action.dim();
                let mut m = Matrix::zeros(t, dk);
                for r in 0..t {
                    m.row_mut(r).copy_from_slice(&flat[(i * t + r) * d..(i * t + r) * d + dk]);
                }
                self.normalizers[key].action.unnormalize(&mut m).map_err(|e| Error::Model(e.to_string()))?;
                Ok(m)
            })
            .collect()
    }
}

/// A deterministic stand-in for tests and the benchmark: every action of example `i` is
/// `mean(first pixel of image 0) / 255 + 0.001 * (t * D + d)`, so a reply can be matched to its
/// request; costs nothing.
pub struct StandInPolicy {
    pub info: PolicyInfo,
}

impl StandInPolicy {
    pub fn new(horizon: usize, action_dim: usize, unnorm_keys: &[&str]) -> Self {
        let unnorm_keys: Vec<String> = unnorm_keys.iter().map(|s| s.to_string()).collect();
        Self {
            info: PolicyInfo {
                action_chunk_size: horizon,
                action_dim,
                state_dim: None,
                default_unnorm_key: (unnorm_keys.len() == 1).then(|| unnorm_keys[0].clone()),
                unnorm_keys,
                extra: Default::default(),
            },
        }
    }

    /// The value the stand-in answers for `ex` at `(t, d)`.
    pub fn expected(ex: &Example, t: usize, d: usize, action_dim: usize) -> f32 {
        let p = ex.images[0].pixel(0, 0);
        (p[0] as f32 + p[1] as f32 + p[2] as f32) / (3.0 * 255.0) + 0.001 * (t * action_dim + d) as f32
    }
}

impl Policy for StandInPolicy {
    fn info(&self) -> PolicyInfo {
        self.info.clone()
    }

    fn predict(&mut self, examples: &[Example], _unnorm_keys: &[String]) -> Result<Vec<Matrix>> {
        let (t, d) = (self.info.action_chunk_size, self.info.action_dim);
        Ok(examples
            .iter()
            .map(|ex| {
                let data = (0..t * d).map(|k| Self::expected(ex, k / d, k % d, d)).collect();
                Matrix::new(t, d, data).expect("sizes match")
            })
            .collect())
    }
}
