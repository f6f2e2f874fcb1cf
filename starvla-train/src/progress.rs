//! The progress line a user watches: step, loss, learning rate, samples/s and ETA. On a terminal
//! it is one bar redrawn in place every step; in a log file (CI, `nohup`) one line per logging
//! step, so logs stay readable.

use std::io::{IsTerminal, Write};
use std::time::Instant;

/// Progress of one run from `start` to `total` steps.
pub struct Progress {
    total: u64,
    start: u64,
    clock: Instant,
    tty: bool,
    enabled: bool,
}

/// `"1h02m"`, `"3m05s"`, `"42s"`.
pub fn format_duration(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    match s {
        0..=59 => format!("{s}s"),
        60..=3599 => format!("{}m{:02}s", s / 60, s % 60),
        _ => format!("{}h{:02}m", s / 3600, (s % 3600) / 60),
    }
}

impl Progress {
    pub fn new(start: u64, total: u64, enabled: bool) -> Self {
        Self {
            total,
            start,
            clock: Instant::now(),
            tty: std::io::stderr().is_terminal(),
            enabled,
        }
    }

    /// Seconds left at the mean pace since the start.
    pub fn eta(&self, done: u64) -> f64 {
        let per_step = self.clock.elapsed().as_secs_f64() / (done.saturating_sub(self.start)).max(1) as f64;
        per_step * self.total.saturating_sub(done) as f64
    }

    /// The text of the bar for step `done`.
    pub fn line(&self, done: u64, loss: f64, lr: f64, samples_per_s: f64, extra: &str) -> String {
        let width = 24usize;
        let filled = if self.total == 0 { width } else { (width as u64 * done / self.total) as usize };
        format!(
            "[{}{}] step {done}/{}  loss {loss:.4}  lr {lr:.2e}  {samples_per_s:.1} samples/s  ETA {}{extra}",
            "#".repeat(filled.min(width)),
            ".".repeat(width - filled.min(width)),
            self.total,
            format_duration(self.eta(done)),
        )
    }

    /// Called every step; `logging` says whether this is a logging step.
    pub fn update(&self, done: u64, loss: f64, lr: f64, samples_per_s: f64, extra: &str, logging: bool) {
        if !self.enabled {
            return;
        }
        let mut err = std::io::stderr().lock();
        if self.tty {
            let _ = write!(err, "\r\x1b[2K{}", self.line(done, loss, lr, samples_per_s, extra));
            if done == self.total || logging && !extra.is_empty() {
                let _ = writeln!(err);
            }
            let _ = err.flush();
        } else if logging {
            let _ = writeln!(err, "{}", self.line(done, loss, lr, samples_per_s, extra));
        }
    }
}
