//! The progress a user watches: step, loss, learning rate, samples/s and ETA. On a terminal an
//! `indicatif` bar redrawn in place; in a log file (CI, `nohup`), where a bar cannot redraw, one
//! plain line per logging step, so logs stay readable.

use std::io::IsTerminal;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Progress of one run from `start` to `total` steps.
pub struct Progress {
    total: u64,
    start: u64,
    clock: Instant,
    /// The bar, on a terminal only.
    bar: Option<ProgressBar>,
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
        let bar = (enabled && std::io::stderr().is_terminal()).then(|| {
            let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            bar.set_style(ProgressStyle::with_template("[{bar:24}] step {pos}/{len}  {msg}  ETA {eta}").expect("a valid template").progress_chars("#>."));
            bar.set_position(start);
            bar
        });
        Self { total, start, clock: Instant::now(), bar, enabled }
    }

    /// Seconds left at the mean pace since the start.
    pub fn eta(&self, done: u64) -> f64 {
        let per_step = self.clock.elapsed().as_secs_f64() / (done.saturating_sub(self.start)).max(1) as f64;
        per_step * self.total.saturating_sub(done) as f64
    }

    /// The values after the step counter: loss, learning rate, throughput and `extra`.
    fn values(loss: f64, lr: f64, samples_per_s: f64, extra: &str) -> String {
        format!("loss {loss:.4}  lr {lr:.2e}  {samples_per_s:.1} samples/s{extra}")
    }

    /// The log line for step `done` (what a non-terminal gets at logging steps).
    pub fn line(&self, done: u64, loss: f64, lr: f64, samples_per_s: f64, extra: &str) -> String {
        format!("step {done}/{}  {}  ETA {}", self.total, Self::values(loss, lr, samples_per_s, extra), format_duration(self.eta(done)))
    }

    /// Called every step; `logging` says whether this is a logging step. On a terminal a
    /// logging step with an evaluation result (`extra`) also stays above the bar as a line.
    pub fn update(&self, done: u64, loss: f64, lr: f64, samples_per_s: f64, extra: &str, logging: bool) {
        if !self.enabled {
            return;
        }
        match &self.bar {
            Some(bar) => {
                bar.set_position(done);
                bar.set_message(Self::values(loss, lr, samples_per_s, extra));
                if logging && !extra.is_empty() {
                    bar.println(self.line(done, loss, lr, samples_per_s, extra));
                }
                if done == self.total {
                    bar.finish();
                }
            }
            None if logging => eprintln!("{}", self.line(done, loss, lr, samples_per_s, extra)),
            None => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_and_log_lines() {
        assert_eq!(format_duration(42.4), "42s");
        assert_eq!(format_duration(185.0), "3m05s");
        assert_eq!(format_duration(3720.0), "1h02m");
        let p = Progress::new(0, 10, false);
        let line = p.line(5, 0.25, 1e-3, 12.0, "  eval action MSE 0.0100");
        assert!(line.starts_with("step 5/10  loss 0.2500  lr 1.00e-3  12.0 samples/s  eval action MSE 0.0100  ETA "), "{line}");
    }
}
