//! # starvla-train
//!
//! The training loop behind the `starvla-train` binary: StarVLA's YAML in, a StarVLA run
//! directory out. [`optim`] honours every trainer key (parameter groups, freezing, AdamW,
//! schedule, global-norm clipping); [`trainer`] runs micro-batch accumulation, logging,
//! evaluation and resumable checkpoints; [`default_job`] is what the binary runs with no
//! arguments, and `lerobot_job` trains on the config's LeRobot mixture.

pub mod backend;
pub mod data;
pub mod default_job;
#[cfg(feature = "lerobot")]
pub mod lerobot_job;
pub mod init;
pub mod plot;
pub mod progress;
pub mod optim;
pub mod trainer;
