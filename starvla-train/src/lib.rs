//! # starvla-train
//!
//! The training loop behind the `starvla-train` binary: StarVLA's YAML in, a StarVLA run
//! directory out. [`optim`] honours every trainer key (parameter groups, freezing, AdamW,
//! schedule, global-norm clipping); [`trainer`] runs micro-batch accumulation, logging,
//! evaluation and resumable checkpoints; `lerobot_job` trains on the config's LeRobot mixture,
//! `sim_demos` records its data in the simulator and `sim_eval` evaluates closed loop while
//! training; [`default_job`] is what the binary runs with no arguments; [`builtin_reach`] is a
//! synthetic task that needs neither simulator nor dataset; [`metrics`] is what `metrics.jsonl`
//! holds, [`plot`] draws it as `training_curves.png`.
//!
//! The built-in task trained for 100 steps (compiled here, not run: it trains for a minute):
//! ```no_run
//! use burn::backend::{Autodiff, NdArray};
//! use starvla_core::config::TrainConfig;
//! use starvla_train::builtin_reach::{BUILTIN_CONFIG, run_builtin};
//! use starvla_train::trainer::TrainOptions;
//!
//! let cfg = TrainConfig::from_yaml_with_overrides(BUILTIN_CONFIG, "configs/builtin_reach.yaml", &[])?;
//! let mut options = TrainOptions::default();
//! options.max_steps = Some(100);
//! let report = run_builtin::<Autodiff<NdArray<f32>>>(&cfg, &Default::default(), &options)?;
//! println!("held-out action MSE {:.4} (the mean predictor: {:.4})", report.heldout_mse, report.mean_baseline_mse);
//! # Ok::<(), starvla_core::Error>(())
//! ```

pub mod backend;
pub mod builtin_reach;
pub mod data;
pub mod default_job;
pub mod init;
#[cfg(feature = "lerobot")]
pub mod lerobot_job;
pub mod metrics;
pub mod optim;
pub mod plot;
pub mod progress;
#[cfg(feature = "sim")]
pub mod sim_demos;
#[cfg(feature = "sim")]
pub mod sim_eval;
pub mod trainer;
