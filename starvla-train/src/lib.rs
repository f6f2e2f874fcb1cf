//! # starvla-train
//!
//! The training loop behind the `starvla-train` binary: StarVLA's YAML in, a StarVLA run
//! directory out. [`optim`] honours every trainer key (parameter groups, freezing, AdamW,
//! schedule, global-norm clipping); [`trainer`] runs micro-batch accumulation, logging,
//! evaluation and resumable checkpoints; `lerobot_job` trains on the config's LeRobot mixture,
//! `sim_demos` records its data in the simulator and `sim_eval` evaluates closed loop while
//! training; [`default_job`] is what the binary runs with no arguments; [`builtin_reach`] is a
//! synthetic task that needs neither simulator nor dataset.

pub mod backend;
pub mod builtin_reach;
pub mod data;
pub mod default_job;
#[cfg(feature = "lerobot")]
pub mod lerobot_job;
pub mod init;
pub mod metrics;
pub mod plot;
pub mod progress;
#[cfg(feature = "sim")]
pub mod sim_demos;
#[cfg(feature = "sim")]
pub mod sim_eval;
pub mod optim;
pub mod trainer;
