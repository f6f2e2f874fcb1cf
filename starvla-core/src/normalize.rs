//! Per-key normalisation of actions and states, forward and inverse, with per-dimension masks.
//!
//! Modes (StarVLA / GR00T names):
//! - `q99`: `2 (x - q01) / (q99 - q01) - 1`, clamped to `±Q99_CLIP`;
//! - `min_max`: `2 (x - min) / (max - min) - 1`;
//! - `mean_std`: `(x - mean) / std`;
//! - `scale`: `x / max(|min|, |max|)`;
//! - `binary`: `1` if `x > 0.5` else `0` (grippers);
//! - `identity`: unchanged.
//!
//! A dimension whose statistics `mask` is `false` is not normalised (passes through unchanged),
//! as StarVLA does for gripper dimensions. A dimension whose range is zero normalises to `0` and
//! un-normalises to its constant value, never to NaN.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::example::Matrix;
use crate::statistics::{EmbodimentStats, KeyStats};

/// Bound of the `q99` mode's clamp (StarVLA's value).
pub const Q99_CLIP: f64 = 2.2;

/// Ranges below this are treated as zero.
const EPS: f64 = 1e-8;

/// A normalisation mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NormMode {
    Q99,
    MinMax,
    MeanStd,
    Scale,
    Binary,
    Identity,
}

impl NormMode {
    pub const ALL: [NormMode; 6] = [NormMode::Q99, NormMode::MinMax, NormMode::MeanStd, NormMode::Scale, NormMode::Binary, NormMode::Identity];

    pub fn as_str(self) -> &'static str {
        match self {
            NormMode::Q99 => "q99",
            NormMode::MinMax => "min_max",
            NormMode::MeanStd => "mean_std",
            NormMode::Scale => "scale",
            NormMode::Binary => "binary",
            NormMode::Identity => "identity",
        }
    }
}

impl fmt::Display for NormMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for NormMode {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        NormMode::ALL.into_iter().find(|m| m.as_str() == s).ok_or_else(|| Error::Unknown {
            kind: "normalisation mode",
            name: s.to_string(),
            known: NormMode::ALL.map(|m| m.as_str()).join(", "),
        })
    }
}

/// The affine map or threshold of one dimension.
#[derive(Debug, Clone, Copy, PartialEq)]
enum DimNorm {
    /// `y = (x - offset) / scale` (optionally clamped), `x = y * scale + offset`.
    Affine {
        offset: f64,
        scale: f64,
        clip: Option<f64>,
    },
    /// `y = x > 0.5`.
    Binary,
    Identity,
}

impl DimNorm {
    fn forward(self, x: f64) -> f64 {
        match self {
            DimNorm::Affine { offset, scale, clip } => {
                let y = if scale.abs() < EPS { 0.0 } else { (x - offset) / scale };
                clip.map_or(y, |c| y.clamp(-c, c))
            }
            DimNorm::Binary => (x > 0.5) as u8 as f64,
            DimNorm::Identity => x,
        }
    }

    fn inverse(self, y: f64) -> f64 {
        match self {
            DimNorm::Affine { offset, scale, .. } => {
                if scale.abs() < EPS {
                    offset
                } else {
                    y * scale + offset
                }
            }
            DimNorm::Binary => (y > 0.5) as u8 as f64,
            DimNorm::Identity => y,
        }
    }
}

/// The normaliser of one key: one map per dimension.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyNormalizer {
    dims: Vec<DimNorm>,
}

impl KeyNormalizer {
    /// `mode` on every dimension whose mask is `true`; masked-out dimensions pass through.
    pub fn new(mode: NormMode, stats: &KeyStats) -> Result<Self> {
        stats.validate("statistics")?;
        let modes = vec![mode; stats.dim()];
        Self::per_dim(&modes, stats)
    }

    /// One mode per dimension (e.g. `min_max` on xyz/rpy and `binary` on the gripper).
    pub fn per_dim(modes: &[NormMode], stats: &KeyStats) -> Result<Self> {
        if modes.len() != stats.dim() {
            return Err(Error::Statistics(format!("{} normalisation modes for {} dimensions", modes.len(), stats.dim())));
        }
        let mask = stats.mask_or_all();
        let dims = modes
            .iter()
            .enumerate()
            .map(|(j, &mode)| {
                if !mask[j] {
                    return DimNorm::Identity;
                }
                match mode {
                    NormMode::Q99 => {
                        DimNorm::Affine { offset: (stats.q99[j] + stats.q01[j]) / 2.0, scale: (stats.q99[j] - stats.q01[j]) / 2.0, clip: Some(Q99_CLIP) }
                    }
                    NormMode::MinMax => DimNorm::Affine { offset: (stats.max[j] + stats.min[j]) / 2.0, scale: (stats.max[j] - stats.min[j]) / 2.0, clip: None },
                    NormMode::MeanStd => DimNorm::Affine { offset: stats.mean[j], scale: stats.std[j], clip: None },
                    NormMode::Scale => DimNorm::Affine { offset: 0.0, scale: stats.min[j].abs().max(stats.max[j].abs()), clip: None },
                    NormMode::Binary => DimNorm::Binary,
                    NormMode::Identity => DimNorm::Identity,
                }
            })
            .collect();
        Ok(Self { dims })
    }

    pub fn dim(&self) -> usize {
        self.dims.len()
    }

    fn check(&self, m: &Matrix) -> Result<()> {
        if m.cols() != self.dims.len() {
            return Err(Error::Input(format!("normaliser has {} dimensions, data has {}", self.dims.len(), m.cols())));
        }
        Ok(())
    }

    /// Normalises every row in place.
    pub fn normalize(&self, m: &mut Matrix) -> Result<()> {
        self.check(m)?;
        self.apply(m, DimNorm::forward);
        Ok(())
    }

    /// Un-normalises every row in place.
    pub fn unnormalize(&self, m: &mut Matrix) -> Result<()> {
        self.check(m)?;
        self.apply(m, DimNorm::inverse);
        Ok(())
    }

    fn apply(&self, m: &mut Matrix, f: fn(DimNorm, f64) -> f64) {
        let d = self.dims.len();
        for (i, v) in m.as_mut_slice().iter_mut().enumerate() {
            *v = f(self.dims[i % d], *v as f64) as f32;
        }
    }
}

/// The normalisers of one embodiment: actions and (optionally) state.
#[derive(Debug, Clone, PartialEq)]
pub struct Normalizer {
    pub action: KeyNormalizer,
    pub state: Option<KeyNormalizer>,
}

impl Normalizer {
    /// From an embodiment's statistics with one mode per key.
    pub fn new(stats: &EmbodimentStats, action_mode: NormMode, state_mode: NormMode) -> Result<Self> {
        Ok(Self {
            action: KeyNormalizer::new(action_mode, &stats.action)?,
            state: stats.state.as_ref().map(|s| KeyNormalizer::new(state_mode, s)).transpose()?,
        })
    }
}
