//! `lora:` — low-rank adapters for fine-tuning (PEFT's `LoraConfig` keys where they exist).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// What a checkpoint of a LoRA run holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LoraSave {
    /// The adapters merged into the base weights: a plain model that loads without LoRA.
    #[default]
    Merged,
    /// Only what trains (adapters + unfrozen modules); the base comes from
    /// `framework.qwenvl.base_vlm` / `trainer.pretrained_checkpoint` at load time.
    Adapters,
}

/// `lora: {r, lora_alpha, lora_dropout, target_modules, ...}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoraConfig {
    /// Rank `r` (`rank` is accepted too).
    #[serde(alias = "rank")]
    pub r: usize,
    /// `alpha`: the update is scaled by `alpha / r` (`alpha` is accepted too).
    #[serde(alias = "alpha", default = "d_alpha")]
    pub lora_alpha: f64,
    /// Dropout on the adapter's input (`dropout` is accepted too).
    #[serde(alias = "dropout", default)]
    pub lora_dropout: f64,
    /// Projections to adapt, by name or dotted-path suffix (`q_proj`, `self_attn.o_proj`), or a
    /// glob over the whole path (`qwen_vl_interface.*.mlp.*`).
    pub target_modules: Vec<String>,
    /// rsLoRA: scale by `alpha / sqrt(r)`.
    #[serde(default)]
    pub use_rslora: bool,
    /// Module paths whose base weights are frozen under LoRA (adapters inside them train).
    #[serde(default = "d_base_modules")]
    pub base_modules: Vec<String>,
    /// Module paths inside `base_modules` that still train fully (PEFT's `modules_to_save`).
    #[serde(default)]
    pub modules_to_save: Vec<String>,
    /// `merged` (default) or `adapters`.
    #[serde(default)]
    pub save: LoraSave,
}

fn d_alpha() -> f64 {
    16.0
}

fn d_base_modules() -> Vec<String> {
    vec!["qwen_vl_interface".into()]
}

impl LoraConfig {
    /// Checks the values (a zero rank, a negative alpha or a dropout outside [0, 1) are errors).
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, msg: String| Err(Error::config("config", format!("lora.{field}"), msg));
        if self.r == 0 {
            return bad("r", "the rank must be at least 1".into());
        }
        if !(self.lora_alpha.is_finite() && self.lora_alpha > 0.0) {
            return bad("lora_alpha", format!("must be a positive number, got {}", self.lora_alpha));
        }
        if !(0.0..1.0).contains(&self.lora_dropout) {
            return bad("lora_dropout", format!("must be in [0, 1), got {}", self.lora_dropout));
        }
        if self.target_modules.is_empty() {
            return bad("target_modules", "lists no module".into());
        }
        Ok(())
    }

    /// The factor on the update: `alpha / r`, or `alpha / sqrt(r)` with rsLoRA.
    pub fn scaling(&self) -> f64 {
        if self.use_rslora { self.lora_alpha / (self.r as f64).sqrt() } else { self.lora_alpha / self.r as f64 }
    }

    /// A spec with the given rank, alpha and targets (no dropout).
    pub fn new(r: usize, lora_alpha: f64, target_modules: &[&str]) -> Self {
        Self {
            r,
            lora_alpha,
            lora_dropout: 0.0,
            target_modules: target_modules.iter().map(|s| s.to_string()).collect(),
            use_rslora: false,
            base_modules: d_base_modules(),
            modules_to_save: Vec::new(),
            save: LoraSave::Merged,
        }
    }
}
