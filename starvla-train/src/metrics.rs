//! What a run records per logging step: the lines of `metrics.jsonl` ([`LogLine`], with the
//! closed-loop result [`ClosedLoop`] at evaluation steps), and reading them back. The trainer
//! writes them; the curves (`crate::plot`) and reports read them.

use std::collections::BTreeMap;
use std::path::Path;

use starvla_core::{Error, Result};

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct LogLine {
    pub step: u64,
    /// The objective (`sum scale * loss`) averaged over the step's micro-batches.
    pub loss: f64,
    /// Each named loss, averaged likewise.
    pub losses: BTreeMap<String, f64>,
    /// Learning rate per group.
    pub lr: BTreeMap<String, f64>,
    pub grad_norm: f64,
    pub samples_per_s: f64,
    /// Action MSE on the held-out batch (normalised units), at evaluation steps.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eval_action_mse: Option<f64>,
    /// Closed-loop success in the simulator (`trainer.sim_eval`), at evaluation steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closed_loop: Option<ClosedLoop>,
}

/// One closed-loop evaluation: seeded episodes of a simulator task driven by the model.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClosedLoop {
    pub task: String,
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: f64,
    /// 95% Wilson score interval of the success rate.
    pub ci95: [f64; 2],
    /// The evaluation's `results.json` (protocol and every episode).
    pub results: std::path::PathBuf,
    /// Rollout videos of the first episodes (`trainer.sim_eval.videos`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub videos: Vec<std::path::PathBuf>,
}

/// Reads `metrics.jsonl` (later lines win for a repeated step, as after a resume).
pub fn read_metrics(path: &Path) -> Result<Vec<LogLine>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut by_step = BTreeMap::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let l: LogLine = serde_json::from_str(line).map_err(|e| Error::Parse { file: format!("{}:{}", path.display(), i + 1), message: e.to_string() })?;
        by_step.insert(l.step, l);
    }
    Ok(by_step.into_values().collect())
}
