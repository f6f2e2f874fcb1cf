//! Named mixtures of datasets and StarVLA's (GR00T's) sampling semantics.
//!
//! A mixture is a list of `(dataset_subdir, weight, robot_type)` under `data_root_dir`. Item
//! `index` of epoch `epoch` draws, from an RNG seeded by a hash of `(epoch, index, seed)`: a
//! dataset by normalised weight, then a trajectory (uniformly, or by length when
//! `balance_trajectory_weights`), then a step of that trajectory. A failed read is retried with
//! the next draw, up to [`MAX_RETRIES`] times; failures are counted and logged.
//!
//! Registry file (JSON), e.g. `mixtures.json`:
//! ```json
//! {"libero_all": [["libero_spatial", 1.0, "franka"], ["libero_goal", 1.0, "franka"]]}
//! ```

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use indexmap::IndexMap;
use starvla_core::config::VlaDataConfig;
use starvla_core::normalize::Normalizer;
use starvla_core::statistics::{DatasetStatistics, EmbodimentStats};
use starvla_core::{Error, Example, Result};

use crate::lerobot::LeRobotDataset;
use crate::sample::{SampleOptions, sample_normalized};
use crate::stats::{dataset_stats_for, merge_by_tag, normalizer_for};

/// StarVLA's `delete_pause_frame` threshold on translation actions.
pub const PAUSE_EPSILON: f64 = 5e-4;

/// StarVLA retries a failed sample this many times.
pub const MAX_RETRIES: usize = 10;

/// StarVLA's built-in mixtures (`starVLA/dataloader/gr00t_lerobot/mixtures.py`, Aug 2026);
/// a registry file adds to or overrides them.
pub fn builtin_registry() -> IndexMap<String, Vec<MixtureEntry>> {
    let e = |d: &str, t: &str| MixtureEntry { dataset: d.into(), weight: 1.0, robot_type: t.into() };
    let (obj, goal, spatial, ten, ninety) = (
        "libero_object_no_noops_1.0.0_lerobot",
        "libero_goal_no_noops_1.0.0_lerobot",
        "libero_spatial_no_noops_1.0.0_lerobot",
        "libero_10_no_noops_1.0.0_lerobot",
        "libero_90_no_noops_lerobot",
    );
    let f = "libero_franka";
    let bridge = "bridge_orig_1.0.0_lerobot";
    [
        ("libero_all", vec![e(obj, f), e(goal, f), e(spatial, f), e(ten, f)]),
        ("libero_goal", vec![e(goal, f)]),
        ("libero_object", vec![e(obj, f)]),
        ("libero_spatial", vec![e(spatial, f)]),
        ("libero_10", vec![e(ten, f)]),
        ("libero_90", vec![e(ninety, f)]),
        ("bridge", vec![e(bridge, "oxe_bridge")]),
        ("bridge_rt_1", vec![e(bridge, "oxe_bridge"), e("fractal20220817_data_0.1.0_lerobot", "oxe_rt1")]),
        ("demo_sim_pick_place", vec![e("sim_pick_place", "demo_sim_franka_delta_joints")]),
        ("BEHAVIOR_challenge", vec![e("BEHAVIOR_challenge", "R1Pro")]),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// The entries of `data_mix`: from `registry_file` when given (its names first), else built in.
pub fn resolve(data_mix: &str, registry_file: Option<&Path>) -> Result<Vec<MixtureEntry>> {
    let mut reg = builtin_registry();
    if let Some(p) = registry_file {
        for (k, v) in load_registry(p)? {
            reg.insert(k, v);
        }
    }
    lookup(&reg, data_mix)
}

/// The training mixture of `datasets.vla_data`: `data_mix` resolved against
/// `<data_root_dir>/mixtures.json` when that file exists, else StarVLA's built-in names; every
/// dataset opened under `data_root_dir` with statistics computed from the data (balance flags
/// from the config). Write `mixture.statistics` as the run's `dataset_statistics.json`.
pub fn vla_mixture(cfg: &VlaDataConfig, action_horizon: usize, seed: u64) -> Result<Mixture> {
    let root = Path::new(&cfg.data_root_dir);
    let reg = root.join("mixtures.json");
    let has_registry = reg.exists();
    let entries = resolve(&cfg.data_mix, has_registry.then_some(reg.as_path())).map_err(|e| match e {
        // Say where names come from: a user's own mixture lives in `<data_root_dir>/mixtures.json`.
        Error::Unknown { .. } if has_registry => Error::Input(format!("{e} (read from {} and StarVLA's built-in mixtures)", reg.display())),
        Error::Unknown { .. } => Error::Input(format!(
            "{e} (StarVLA's built-in mixtures; {} does not exist: define your own mixture there as \
             {{\"{}\": [[\"dataset_dir\", 1.0, \"robot_type\"]]}})",
            reg.display(),
            cfg.data_mix
        )),
        other => other,
    })?;
    Mixture::open(root, &entries, cfg, &MixtureOptions::from_config(cfg, action_horizon, seed))
}

/// Rejects `datasets.vla_data` keys this loader does not implement, instead of ignoring them.
pub fn check_supported(cfg: &VlaDataConfig) -> Result<()> {
    let bad = |key: &str, why: &str| Err(Error::config("config", format!("datasets.vla_data.{key}"), why.to_string()));
    if let Some(v) = cfg.dataset_py.as_deref()
        && v != "lerobot_datasets"
    {
        return bad("dataset_py", "only `lerobot_datasets` exists");
    }
    Ok(())
}

/// One entry of a mixture.
#[derive(Debug, Clone, PartialEq)]
pub struct MixtureEntry {
    pub dataset: String,
    pub weight: f64,
    pub robot_type: String,
}

/// Reads a registry file: mixture name -> entries.
pub fn load_registry(path: &Path) -> Result<IndexMap<String, Vec<MixtureEntry>>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let raw: IndexMap<String, Vec<(String, f64, String)>> = serde_json::from_str(&text)
        .map_err(|e| Error::Parse { file: path.display().to_string(), message: format!("expected {{name: [[dataset, weight, robot_type], ...]}}: {e}") })?;
    Ok(raw.into_iter().map(|(k, v)| (k, v.into_iter().map(|(dataset, weight, robot_type)| MixtureEntry { dataset, weight, robot_type }).collect())).collect())
}

/// The entries of mixture `name` from `registry`, or an error listing the known names.
pub fn lookup(registry: &IndexMap<String, Vec<MixtureEntry>>, name: &str) -> Result<Vec<MixtureEntry>> {
    registry.get(name).cloned().ok_or_else(|| Error::Unknown {
        kind: "data_mix",
        name: name.to_string(),
        known: registry.keys().cloned().collect::<Vec<_>>().join(", "),
    })
}

pub use starvla_core::rng::SplitMix64;

/// The seed of item `(epoch, index)` under `seed`.
pub fn item_seed(epoch: u64, index: u64, seed: u64) -> u64 {
    let mut h = SplitMix64::new(seed ^ 0x5354_4152_564C_4121);
    let a = h.next_u64() ^ epoch;
    let mut h = SplitMix64::new(a);
    let b = h.next_u64() ^ index;
    SplitMix64::new(b).next_u64()
}

fn cumulative(w: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut acc = 0.0;
    w.map(|x| {
        acc += x;
        acc
    })
    .collect()
}

/// One dataset of a mixture, opened, with its sampling options and normaliser.
#[derive(Debug)]
pub struct MixtureDataset {
    pub entry: MixtureEntry,
    pub dataset: LeRobotDataset,
    pub options: SampleOptions,
    pub normalizer: Normalizer,
    traj_cumulative: Vec<f64>,
    /// With `delete_pause_frame`: the frames drawn from (uniformly, as StarVLA's `all_steps`).
    pub steps: Option<Vec<usize>>,
}

impl MixtureDataset {
    /// Frames this dataset draws from (all, or the moving ones with `delete_pause_frame`).
    pub fn num_steps(&self) -> usize {
        self.steps.as_ref().map_or(self.dataset.len(), |s| s.len())
    }
}

/// Datasets with weights; `get(epoch, index)` is a pure function of `(epoch, index, seed)`.
#[derive(Debug)]
pub struct Mixture {
    pub datasets: Vec<MixtureDataset>,
    pub seed: u64,
    /// Statistics per tag used to normalise (merged over the tag's datasets): write them as the
    /// run's `dataset_statistics.json`.
    pub statistics: DatasetStatistics,
    dataset_cumulative: Vec<f64>,
    epoch_len: usize,
    failures: AtomicU64,
}

/// How a mixture is built.
#[derive(Debug, Clone)]
pub struct MixtureOptions {
    pub action_horizon: usize,
    /// Weight datasets also by their number of frames (`balance_dataset_weights`; GR00T's
    /// default `true`).
    pub balance_dataset_weights: bool,
    /// Draw trajectories by length rather than uniformly (`balance_trajectory_weights`; default
    /// `true`, i.e. every step of a dataset equally likely, as StarVLA's `all_steps` sampling).
    pub balance_trajectory_weights: bool,
    /// Statistics per tag (e.g. from `dataset_statistics.json`); computed from the data when absent.
    pub stats: Option<IndexMap<String, EmbodimentStats>>,
    pub seed: u64,
}

impl MixtureOptions {
    /// From `datasets.vla_data` (balance flags default to `true`), the head's horizon and the seed.
    pub fn from_config(cfg: &VlaDataConfig, action_horizon: usize, seed: u64) -> Self {
        Self {
            action_horizon,
            balance_dataset_weights: cfg.balance_dataset_weights.unwrap_or(true),
            balance_trajectory_weights: cfg.balance_trajectory_weights.unwrap_or(true),
            stats: None,
            seed,
        }
    }
}

impl Mixture {
    /// Opens every dataset of `entries` under `root` with the sampling config `cfg`.
    pub fn open(root: &Path, entries: &[MixtureEntry], cfg: &VlaDataConfig, o: &MixtureOptions) -> Result<Self> {
        check_supported(cfg)?;
        if entries.is_empty() {
            return Err(Error::config("config", "datasets.vla_data.data_mix", "the mixture has no datasets"));
        }
        let mut opened = Vec::new();
        let mut computed = Vec::new();
        let mut options = Vec::new();
        for e in entries {
            let dir: PathBuf = root.join(&e.dataset);
            let ds = LeRobotDataset::open(&dir)?;
            if let Some(v) = cfg.lerobot_version.as_deref()
                && v != ds.meta.info.codebase_version
            {
                return Err(Error::config(
                    "config",
                    "datasets.vla_data.lerobot_version",
                    format!("`{v}`, but {} is {}", dir.display(), ds.meta.info.codebase_version),
                ));
            }
            let opts = SampleOptions::from_config(cfg, o.action_horizon, &e.robot_type)?;
            crate::sample::mode_pairs(&ds, &opts)?;
            if o.stats.as_ref().is_none_or(|s| !s.contains_key(&e.robot_type)) {
                computed.push((e.robot_type.clone(), dataset_stats_for(&ds, &opts, &[])?));
            }
            options.push(opts);
            opened.push(ds);
        }
        let mut tag_stats: IndexMap<String, EmbodimentStats> = o.stats.clone().unwrap_or_default();
        tag_stats.extend(merge_by_tag(&computed)?.tags);
        // Embodiments of different widths share batches: pad to the widest with a mask.
        let amax = opened.iter().map(|d| d.keys.action_dim()).max().unwrap_or(0);
        let amin = opened.iter().map(|d| d.keys.action_dim()).min().unwrap_or(0);
        let smax = opened.iter().map(|d| d.keys.state_dim()).max().unwrap_or(0);
        let smin = opened.iter().map(|d| d.keys.state_dim()).min().unwrap_or(0);
        let mut datasets = Vec::new();
        for ((e, ds), mut options) in entries.iter().zip(opened).zip(options) {
            let normalizer = normalizer_for(&tag_stats[&e.robot_type], cfg)?;
            if amax != amin {
                options.pad_action_dim = Some(amax);
            }
            if smax != smin {
                options.pad_state_dim = Some(smax);
            }
            let traj_cumulative = cumulative(ds.episodes().iter().map(|ep| if o.balance_trajectory_weights { ep.length as f64 } else { 1.0 }));
            let steps = if cfg.delete_pause_frame == Some(true) {
                let s = ds.moving_frames(PAUSE_EPSILON)?;
                if s.is_empty() {
                    return Err(Error::config(
                        "config",
                        "datasets.vla_data.delete_pause_frame",
                        format!("every frame of {} is a pause frame", ds.root().display()),
                    ));
                }
                Some(s)
            } else {
                None
            };
            datasets.push(MixtureDataset { entry: e.clone(), dataset: ds, options, normalizer, traj_cumulative, steps });
        }
        let weights: Vec<f64> = datasets.iter().map(|d| d.entry.weight * if o.balance_dataset_weights { d.num_steps() as f64 } else { 1.0 }).collect();
        let dataset_cumulative = cumulative(weights.iter().copied());
        let total = *dataset_cumulative.last().unwrap();
        if total <= 0.0 || !total.is_finite() || weights.iter().any(|w| *w < 0.0) {
            return Err(Error::config("config", "datasets.vla_data.data_mix", "mixture weights must be >= 0 and sum to a positive number"));
        }
        // GR00T's epoch length: max over datasets of len / normalised weight.
        let epoch_len = datasets.iter().zip(&weights).filter(|(_, w)| **w > 0.0).map(|(d, w)| d.num_steps() as f64 / (w / total)).fold(0.0, f64::max) as usize;
        Ok(Self { datasets, seed: o.seed, statistics: DatasetStatistics { tags: tag_stats }, dataset_cumulative, epoch_len, failures: AtomicU64::new(0) })
    }

    /// Items per epoch (GR00T/StarVLA): `max_i len_i / w_i` over the normalised weights, so the
    /// dataset that is largest relative to its weight is seen about once per epoch.
    pub fn len(&self) -> usize {
        self.epoch_len
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Failed reads so far (each was retried).
    pub fn failures(&self) -> u64 {
        self.failures.load(Ordering::Relaxed)
    }

    /// `(dataset, global frame index)` of draw `attempt` of item `(epoch, index)`.
    pub fn draw(&self, epoch: u64, index: u64, attempt: usize) -> (usize, usize) {
        let mut rng = SplitMix64::new(item_seed(epoch, index, self.seed));
        for _ in 0..attempt {
            rng.next_u64();
            rng.next_u64();
            rng.next_u64();
        }
        let d = rng.choose_cumulative(&self.dataset_cumulative);
        let md = &self.datasets[d];
        if let Some(steps) = &md.steps {
            return (d, steps[rng.below(steps.len())]);
        }
        let t = rng.choose_cumulative(&md.traj_cumulative);
        let ep = &md.dataset.episodes()[t];
        let step = rng.below(ep.length.max(1));
        (d, ep.from_index + step)
    }

    /// Item `(epoch, index)`: a normalised example; failed reads are retried with a fresh draw.
    pub fn get(&self, epoch: u64, index: u64) -> Result<Example> {
        let mut last = None;
        for attempt in 0..MAX_RETRIES {
            let (d, frame) = self.draw(epoch, index, attempt);
            let md = &self.datasets[d];
            match sample_normalized(&md.dataset, frame, &md.options, &md.normalizer) {
                Ok(ex) => return Ok(ex),
                Err(e) => {
                    let n = self.failures.fetch_add(1, Ordering::Relaxed) + 1;
                    eprintln!("starvla-data: sample failed ({n} failures so far), retrying: {}: frame {frame}: {e}", md.entry.dataset);
                    last = Some(e);
                }
            }
        }
        Err(Error::Input(format!("item {index} of epoch {epoch}: {MAX_RETRIES} draws failed; last: {}", last.unwrap())))
    }
}
