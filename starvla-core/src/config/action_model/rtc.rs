//! `framework.action_model.rtc`: options of real-time chunking, the flow heads' sampling
//! conditioned on the chunk being executed (StarVLA's `predict_action_realtime` arguments).

use serde::{Deserialize, Serialize};

/// How real-time chunking conditions sampling on the previous chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RtcMode {
    /// ΠGDM guidance (StarVLA's `pigdm`, its default).
    Guided,
    /// Replace-and-denoise with per-position timesteps (StarVLA's `simulated_delay`).
    SimulatedDelay,
}

/// ΠGDM weight schedule over the positions of the previous chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PrefixSchedule {
    Ones,
    Zeros,
    Linear,
    Exp,
}

/// `framework.action_model.rtc:` — options of real-time chunking (StarVLA's
/// `predict_action_realtime` arguments, same names and defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtcOptions {
    /// Leading actions of the previous chunk executed while this one is computed.
    #[serde(default = "default_delay")]
    pub inference_delay: usize,
    #[serde(default = "default_rtc_mode")]
    pub mode: RtcMode,
    /// ΠGDM: trailing positions with weight 0 (default: `inference_delay`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub suffix_length: Option<usize>,
    #[serde(default = "default_schedule")]
    pub prefix_attention_schedule: PrefixSchedule,
    #[serde(default = "default_max_guidance", deserialize_with = "crate::config::lenient::f64_lenient")]
    pub max_guidance_weight: f64,
}

fn default_delay() -> usize {
    1
}
fn default_rtc_mode() -> RtcMode {
    RtcMode::Guided
}
fn default_schedule() -> PrefixSchedule {
    PrefixSchedule::Exp
}
fn default_max_guidance() -> f64 {
    10.0
}

impl RtcOptions {
    /// StarVLA's defaults with the given delay and mode.
    pub fn new(inference_delay: usize, mode: RtcMode) -> Self {
        Self { inference_delay, mode, suffix_length: None, prefix_attention_schedule: default_schedule(), max_guidance_weight: default_max_guidance() }
    }
}
