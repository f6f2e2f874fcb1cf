//! `config.json` of a T5 snapshot (transformers' `T5Config`), the keys the encoder reads. Keys a
//! file leaves out take `T5Config`'s defaults (t5-small's sizes).

use serde::Deserialize;
use starvla_core::{Error, Result};

/// The encoder's part of `T5Config`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct T5Config {
    #[serde(default = "d::vocab_size")]
    pub vocab_size: usize,
    #[serde(default = "d::d_model")]
    pub d_model: usize,
    /// Width of one head's keys and values (`num_heads * d_kv` need not equal `d_model`).
    #[serde(default = "d::d_kv")]
    pub d_kv: usize,
    #[serde(default = "d::d_ff")]
    pub d_ff: usize,
    /// Encoder layers.
    #[serde(default = "d::num_layers")]
    pub num_layers: usize,
    #[serde(default = "d::num_heads")]
    pub num_heads: usize,
    #[serde(default = "d::buckets")]
    pub relative_attention_num_buckets: usize,
    #[serde(default = "d::max_distance")]
    pub relative_attention_max_distance: usize,
    #[serde(default = "d::eps")]
    pub layer_norm_epsilon: f64,
    /// `relu`, `gated-gelu` (T5 v1.1, Cosmos' T5-11B is `relu`), or `[gated-]ACT` for another
    /// activation transformers knows.
    #[serde(default = "d::ff_proj")]
    pub feed_forward_proj: String,
    #[serde(default)]
    pub model_type: Option<String>,
}

mod d {
    pub fn vocab_size() -> usize {
        32128
    }
    pub fn d_model() -> usize {
        512
    }
    pub fn d_kv() -> usize {
        64
    }
    pub fn d_ff() -> usize {
        2048
    }
    pub fn num_layers() -> usize {
        6
    }
    pub fn num_heads() -> usize {
        8
    }
    pub fn buckets() -> usize {
        32
    }
    pub fn max_distance() -> usize {
        128
    }
    pub fn eps() -> f64 {
        1e-6
    }
    pub fn ff_proj() -> String {
        "relu".into()
    }
}

/// The feed-forward's activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum DenseActivation {
    Relu,
    /// transformers' `gelu_new` (the tanh approximation), what `gated-gelu` maps to.
    GeluTanh,
    /// The exact (erf) GELU.
    Gelu,
    Silu,
}

impl T5Config {
    /// Reads and checks `config.json`; `origin` names it in errors.
    pub fn from_json(text: &str, origin: &str) -> Result<Self> {
        let cfg: T5Config = serde_json::from_str(text).map_err(|e| Error::config(origin, "(root)", format!("not a T5 config: {e}")))?;
        cfg.validate(origin)?;
        Ok(cfg)
    }

    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_json(&text, &path.display().to_string())
    }

    fn validate(&self, origin: &str) -> Result<()> {
        if let Some(t) = self.model_type.as_deref().filter(|t| !matches!(*t, "t5" | "umt5" | "mt5")) {
            return Err(Error::config(origin, "model_type", format!("`{t}` is not a T5 model")));
        }
        for (key, v) in [("d_model", self.d_model), ("d_kv", self.d_kv), ("d_ff", self.d_ff), ("num_heads", self.num_heads), ("vocab_size", self.vocab_size)] {
            if v == 0 {
                return Err(Error::config(origin, key, "must be positive"));
            }
        }
        if self.relative_attention_num_buckets < 4 {
            return Err(Error::config(origin, "relative_attention_num_buckets", format!("{} is too few (at least 4)", self.relative_attention_num_buckets)));
        }
        if self.relative_attention_max_distance <= self.relative_attention_num_buckets / 4 {
            return Err(Error::config(
                origin,
                "relative_attention_max_distance",
                format!("{} must exceed a quarter of the buckets ({})", self.relative_attention_max_distance, self.relative_attention_num_buckets / 4),
            ));
        }
        self.activation(origin).map(|_| ())
    }

    /// Whether the feed-forward is gated (`wi_0`, `wi_1`) or one projection (`wi`).
    pub fn is_gated(&self) -> bool {
        self.feed_forward_proj.starts_with("gated-")
    }

    /// The feed-forward's activation, as transformers maps `feed_forward_proj` (`gated-gelu` is
    /// `gelu_new`).
    pub fn activation(&self, origin: &str) -> Result<DenseActivation> {
        let act = self.feed_forward_proj.strip_prefix("gated-").unwrap_or(&self.feed_forward_proj);
        match (act, self.is_gated()) {
            ("gelu", true) | ("gelu_new", _) | ("gelu_pytorch_tanh", _) => Ok(DenseActivation::GeluTanh),
            ("gelu", false) => Ok(DenseActivation::Gelu),
            ("relu", _) => Ok(DenseActivation::Relu),
            ("silu" | "swish", _) => Ok(DenseActivation::Silu),
            _ => Err(Error::config(
                origin,
                "feed_forward_proj",
                format!("`{}` is not an activation built here (relu, gelu, gelu_new, silu, with or without `gated-`)", self.feed_forward_proj),
            )),
        }
    }

    /// `num_heads * d_kv`.
    pub fn inner_dim(&self) -> usize {
        self.num_heads * self.d_kv
    }
}
