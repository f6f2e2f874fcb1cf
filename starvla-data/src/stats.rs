//! Statistics per key in one streaming pass: mean/std (Welford, f64), exact min/max, and
//! q01/q99 from a mergeable sketch whose answer is within 0.05% (relative) of the exact
//! quantile with numpy's default (linear) interpolation.
//!
//! The sketch buckets values by the top 23 bits of their order-preserving f64 bit pattern (sign,
//! exponent, 11 mantissa bits), so a bucket spans at most 2^-11 of its values' magnitude; it keeps
//! count, min and max per bucket, so buckets holding one distinct value answer exactly. Memory is
//! bounded by the number of distinct buckets (at most 2048 per power of two the data spans).
//!
//! ```
//! use starvla_data::stats::RunningStats;
//! let mut s = RunningStats::new(1);
//! for i in 0..=100 { s.push(&[i as f64]); }
//! let k = s.finish(None).unwrap();
//! assert_eq!((k.min[0], k.max[0], k.mean[0]), (0.0, 100.0, 50.0));
//! assert!((k.q01[0] - 1.0).abs() < 1e-3 && (k.q99[0] - 99.0).abs() < 1e-3);
//! ```

use std::collections::BTreeMap;
use std::path::Path;

use starvla_core::config::VlaDataConfig;
use starvla_core::normalize::{NormMode, Normalizer};
use starvla_core::statistics::{DatasetStatistics, EmbodimentStats, KeyStats};
use starvla_core::{Error, Result};

use crate::lerobot::LeRobotDataset;
use crate::lerobot::modality::Slice;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Bucket {
    count: u64,
    min: f64,
    max: f64,
}

/// Mergeable quantile sketch of one dimension (see the module docs).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct QuantileSketch {
    buckets: BTreeMap<u32, Bucket>,
    count: u64,
}

fn bucket_key(x: f64) -> u32 {
    let b = x.to_bits();
    let s = if b >> 63 == 1 { !b } else { b | (1 << 63) };
    (s >> 41) as u32
}

impl QuantileSketch {
    pub fn push(&mut self, x: f64) {
        if x.is_nan() {
            return;
        }
        let x = if x == 0.0 { 0.0 } else { x }; // -0.0 and 0.0 in one bucket
        let b = self.buckets.entry(bucket_key(x)).or_insert(Bucket { count: 0, min: x, max: x });
        b.count += 1;
        b.min = b.min.min(x);
        b.max = b.max.max(x);
        self.count += 1;
    }

    pub fn merge(&mut self, other: &QuantileSketch) {
        for (k, o) in &other.buckets {
            let b = self.buckets.entry(*k).or_insert(Bucket { count: 0, min: o.min, max: o.max });
            b.count += o.count;
            b.min = b.min.min(o.min);
            b.max = b.max.max(o.max);
        }
        self.count += other.count;
    }

    /// The k-th smallest value (0-based), interpolated inside its bucket.
    fn order_stat(&self, k: u64) -> f64 {
        let mut seen = 0;
        for b in self.buckets.values() {
            if k < seen + b.count {
                let j = k - seen;
                return if b.count == 1 { b.min } else { b.min + (b.max - b.min) * j as f64 / (b.count - 1) as f64 };
            }
            seen += b.count;
        }
        self.buckets.values().next_back().map_or(f64::NAN, |b| b.max)
    }

    /// numpy's `quantile(x, q)` (linear interpolation), approximately.
    pub fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return f64::NAN;
        }
        let h = (self.count - 1) as f64 * q.clamp(0.0, 1.0);
        let (lo, hi) = (h.floor() as u64, h.ceil() as u64);
        let a = self.order_stat(lo);
        if hi == lo {
            return a;
        }
        a + (h - lo as f64) * (self.order_stat(hi) - a)
    }
}

/// Streaming statistics of a `D`-dimensional key.
#[derive(Debug, Clone, PartialEq)]
pub struct RunningStats {
    count: u64,
    mean: Vec<f64>,
    m2: Vec<f64>,
    min: Vec<f64>,
    max: Vec<f64>,
    sketch: Vec<QuantileSketch>,
}

impl RunningStats {
    pub fn new(dim: usize) -> Self {
        Self {
            count: 0,
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
            min: vec![f64::INFINITY; dim],
            max: vec![f64::NEG_INFINITY; dim],
            sketch: vec![QuantileSketch::default(); dim],
        }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    /// Adds one row of `dim` values.
    pub fn push(&mut self, row: &[f64]) {
        debug_assert_eq!(row.len(), self.dim());
        self.count += 1;
        let n = self.count as f64;
        for (j, &x) in row.iter().enumerate() {
            let d = x - self.mean[j];
            self.mean[j] += d / n;
            self.m2[j] += d * (x - self.mean[j]);
            self.min[j] = self.min[j].min(x);
            self.max[j] = self.max[j].max(x);
            self.sketch[j].push(x);
        }
    }

    /// Combines with statistics of other data (Chan et al.'s parallel update).
    pub fn merge(&mut self, o: &RunningStats) {
        if o.count == 0 {
            return;
        }
        let (na, nb) = (self.count as f64, o.count as f64);
        let n = na + nb;
        for j in 0..self.dim() {
            let d = o.mean[j] - self.mean[j];
            self.mean[j] += d * nb / n;
            self.m2[j] += o.m2[j] + d * d * na * nb / n;
            self.min[j] = self.min[j].min(o.min[j]);
            self.max[j] = self.max[j].max(o.max[j]);
            self.sketch[j].merge(&o.sketch[j]);
        }
        self.count += o.count;
    }

    /// Quantile `q` of every dimension.
    pub fn quantile(&self, q: f64) -> Vec<f64> {
        self.sketch.iter().map(|s| s.quantile(q)).collect()
    }

    /// StarVLA's key statistics (population std, like numpy's default).
    pub fn finish(&self, mask: Option<Vec<bool>>) -> Result<KeyStats> {
        if self.count == 0 {
            return Err(Error::Statistics("no values to compute statistics of".into()));
        }
        Ok(KeyStats {
            mean: self.mean.clone(),
            std: self.m2.iter().map(|m| (m / self.count as f64).max(0.0).sqrt()).collect(),
            max: self.max.clone(),
            min: self.min.clone(),
            q01: self.quantile(0.01),
            q99: self.quantile(0.99),
            mask,
            extra: Default::default(),
        })
    }
}

/// One pass over every frame: statistics of each group of slices (e.g. action and state).
fn slices_stats(ds: &LeRobotDataset, groups: &[&[Slice]]) -> Result<Vec<RunningStats>> {
    let mut stats: Vec<RunningStats> = groups.iter().map(|g| RunningStats::new(g.iter().map(|s| s.end - s.start).sum())).collect();
    let mut row = Vec::new();
    for ep in ds.episodes() {
        let (_, t, r0) = ds.locate(ep.from_index)?;
        for r in r0..r0 + ep.length {
            for (slices, st) in groups.iter().zip(stats.iter_mut()) {
                row.clear();
                for s in slices.iter() {
                    let (d, v) = &t.features[&s.key];
                    let vals = &v[r * d + s.start..r * d + s.end];
                    if let Some(j) = vals.iter().position(|x| !x.is_finite()) {
                        return Err(Error::Parse {
                            file: t.path.display().to_string(),
                            message: format!(
                                "episode {}: frame {}: `{}`[{}] is {} (statistics need finite values)",
                                ep.episode_index,
                                t.frame_index[r],
                                s.key,
                                s.start + j,
                                vals[j]
                            ),
                        });
                    }
                    row.extend_from_slice(vals);
                }
                st.push(&row);
            }
        }
    }
    Ok(stats)
}

/// Streaming statistics of one numeric feature (whole column) over every frame.
pub fn feature_stats(ds: &LeRobotDataset, key: &str) -> Result<RunningStats> {
    let f = ds.meta.info.feature(key, ds.root())?;
    let slice = Slice { name: key.into(), key: key.into(), start: 0, end: f.numel(), absolute: None };
    if !ds.keys.state.iter().chain(&ds.keys.action).any(|s| s.key == key) {
        return Err(Error::Unsupported(format!(
            "statistics of `{key}`: only the state and action columns are loaded (keys {:?})",
            ds.keys.state.iter().chain(&ds.keys.action).map(|s| &s.key).collect::<Vec<_>>()
        )));
    }
    Ok(slices_stats(ds, &[&[slice]])?.remove(0))
}

/// The per-dimension modes of a key: `mode` everywhere, `binary` on `binary_dims`.
pub fn modes_with_binary(dim: usize, mode: NormMode, binary_dims: &[usize]) -> Vec<NormMode> {
    (0..dim).map(|j| if binary_dims.contains(&j) { NormMode::Binary } else { mode }).collect()
}

/// StarVLA's statistics of one dataset: `action` (mask false on `binary_action_dims`), `state`
/// when the dataset has one, transitions and trajectories.
pub fn dataset_stats(ds: &LeRobotDataset, binary_action_dims: &[usize]) -> Result<EmbodimentStats> {
    let mut both = slices_stats(ds, &[&ds.keys.action, &ds.keys.state])?;
    let (a, s) = (both.remove(0), both.remove(0));
    let mask = (0..a.dim()).map(|j| !binary_action_dims.contains(&j)).collect();
    let state = if ds.keys.state.is_empty() { None } else { Some(s.finish(None)?) };
    Ok(EmbodimentStats {
        action: a.finish(Some(mask))?,
        state,
        num_transitions: a.count(),
        num_trajectories: ds.episodes().len() as u64,
        extra: Default::default(),
    })
}

/// [`dataset_stats`] of the actions as training sees them: with a `delta`/`rel` action mode the
/// action statistics are those of the converted chunks of every frame (StarVLA computes its
/// relative-action statistics the same way), so that normalisation matches the targets.
pub fn dataset_stats_for(ds: &LeRobotDataset, opts: &crate::sample::SampleOptions, binary_action_dims: &[usize]) -> Result<EmbodimentStats> {
    let mut s = dataset_stats(ds, binary_action_dims)?;
    if opts.action_mode == crate::sample::ActionMode::Abs {
        return Ok(s);
    }
    let mut a = RunningStats::new(ds.keys.action_dim());
    let mut row = Vec::new();
    for i in 0..ds.len() {
        let chunk = crate::sample::action_chunk(ds, i, opts)?;
        for k in 0..chunk.rows() {
            row.clear();
            row.extend(chunk.row(k).iter().map(|&x| x as f64));
            a.push(&row);
        }
    }
    s.action = a.finish(s.action.mask.clone())?;
    Ok(s)
}

/// Statistics of several datasets grouped by tag, merged per tag as StarVLA does.
pub fn merge_by_tag(parts: &[(String, EmbodimentStats)]) -> Result<DatasetStatistics> {
    let mut by_tag: indexmap::IndexMap<String, Vec<&EmbodimentStats>> = Default::default();
    for (tag, s) in parts {
        by_tag.entry(tag.clone()).or_default().push(s);
    }
    let mut all = DatasetStatistics::default();
    for (tag, list) in by_tag {
        let merged = if list.len() == 1 { list[0].clone() } else { starvla_core::statistics::merge_embodiment_stats(&list)? };
        all.tags.insert(tag, merged);
    }
    Ok(all)
}

/// [`merge_by_tag`], written to `out` as `dataset_statistics.json`.
pub fn write_dataset_statistics(parts: &[(String, EmbodimentStats)], out: &Path) -> Result<DatasetStatistics> {
    let all = merge_by_tag(parts)?;
    all.save(out)?;
    Ok(all)
}

/// The normaliser the config names ([`VlaDataConfig::norm_modes`]: `action_norm`, default `q99`;
/// `state_norm`, default `min_max`); dimensions whose statistics mask is false pass through.
pub fn normalizer_for(stats: &EmbodimentStats, cfg: &VlaDataConfig) -> Result<Normalizer> {
    let (action, state) = cfg.norm_modes();
    Normalizer::new(stats, action, state)
}
