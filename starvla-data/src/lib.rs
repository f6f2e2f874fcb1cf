//! # starvla-data
//!
//! LeRobot datasets on disk as starvla-core [`Example`](starvla_core::Example)s.
//!
//! - [`lerobot`]: v2.0/v2.1 and v3.0 readers (info.json, episodes/tasks metadata, data parquet
//!   with `FixedSizeList` float columns, GR00T `modality.json` or keys from `info.json`);
//! - [`video`]: AV1/H.264/HEVC frames at exact timestamps through FFmpeg, decoders kept per file;
//! - [`sample`]: a frame as an `Example` (images, task, state, action chunk with end-of-episode
//!   padding, robot tag), normalised per key;
//! - [`stats`]: streaming mean/std/min/max/q01/q99, merged per tag into `dataset_statistics.json`;
//! - [`mixture`], [`loader`]: StarVLA's mixtures and sampling, a bounded prefetching loader;
//! - [`vlm`]: LLaVA json through the chat template with assistant-span loss masks;
//! - [`lerobot::writer`]: record episodes as LeRobot v3.0;
//! - [`verify`]: every frame decoded, index and timestamp consistency, every problem listed.
//!
//! One dataset, one sample (the v3.0 fixture in the tree):
//! ```
//! use starvla_data::{lerobot::LeRobotDataset, sample::{sample, SampleOptions}};
//! let ds = LeRobotDataset::open(concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/lerobot/v30"))?;
//! let ex = sample(&ds, 0, &SampleOptions { action_horizon: 8, ..Default::default() })?;
//! assert_eq!(ex.action.unwrap().rows(), 8);
//! assert!(!ex.images.is_empty() && !ex.instruction.is_empty());
//! # Ok::<(), starvla_core::Error>(())
//! ```
//!
//! Training: the config's mixture, its statistics for the checkpoint, batches from the loader:
//! ```no_run
//! use std::sync::Arc;
//! use starvla_data::{loader::{Loader, LoaderOptions}, mixture::vla_mixture};
//! let cfg: starvla_core::config::VlaDataConfig =
//!     serde_json::from_str(r#"{"data_root_dir": "/data", "data_mix": "libero_all"}"#).unwrap();
//! let mix = Arc::new(vla_mixture(&cfg, 16, 42).unwrap());
//! mix.statistics.save(std::path::Path::new("run/dataset_statistics.json")).unwrap();
//! for batch in Loader::new(mix.clone(), LoaderOptions::from_config(&cfg, 0)) {
//!     let examples = batch.unwrap(); // normalised, padded to one width with action_mask
//! #   let _ = examples;
//! }
//! ```

pub mod cache;
pub mod cli;
pub mod image;
pub mod lerobot;
pub mod loader;
pub mod mixture;
/// Pillow-exact resizing lives in starvla-core (the Qwen processors use it too).
pub use starvla_core::resize;
pub mod sample;
pub mod stats;
pub mod verify;
#[cfg(feature = "video")]
pub mod video;
#[cfg(not(feature = "video"))]
#[path = "video_disabled.rs"]
pub mod video;
pub mod vlm;

pub use lerobot::LeRobotDataset;
