//! # starvla-sim
//!
//! The embedded benchmark: MuJoCo 3.17.0 (through `mujoco-rs`) tasks, scripted experts,
//! demonstrations written as LeRobot v3.0 datasets, and closed-loop evaluation of any starvla
//! `Framework`.
//!
//! - [`tasks`]: the suites behind one [`tasks::Env`] trait: [`tasks::metaworld`] (MT10, Sawyer)
//!   and [`tasks::aloha`] (gym-aloha's `AlohaTransferCube-v0`, `AlohaInsertion-v0`: bimanual
//!   ViperX, top camera + 14-D joint state, 14-D joint-position actions, contact reward 0..4,
//!   success at 4, horizon 400, 50 Hz).
//! - [`experts`]: scripted experts: MetaWorld's policies; for ALOHA, ACT's end-effector waypoint
//!   planners run in the mocap scene and replayed as joint trajectories.
//! - [`physics`]: one MuJoCo model and its data, elements found by MJCF name.
//! - [`render`]: offscreen RGB rendering through EGL.
//! - [`assets`]: where `setup.sh` unpacked libmujoco and the MetaWorld / gym-aloha packages.
//!
//! MuJoCo itself comes from the PyPI wheel `mujoco==3.17.0`: run `starvla-sim/setup.sh` once; the
//! workspace's `.cargo/config.toml` points `mujoco-rs` at it and `build.rs` adds the rpath.
//!
//! A task driven by its scripted expert, then a trained run evaluated closed loop (compiled here,
//! not run: it needs `setup.sh`'s MuJoCo and a run directory):
//! ```no_run
//! use starvla_sim::eval::{EvalConfig, evaluate};
//! use starvla_sim::policy::InProcess;
//! use starvla_sim::tasks;
//!
//! let mut env = tasks::make("button-press-topdown-v3")?;
//! env.reset(1000)?;
//! for _ in 0..env.info().horizon {
//!     let action = env.expert_action()?;
//!     if env.step(&action)?.success {
//!         break;
//!     }
//! }
//! let mut policy = InProcess::load("runs/default-job".as_ref())?;
//! let report = evaluate(
//!     &EvalConfig {
//!         task: "button-press-topdown-v3".into(),
//!         episodes: 20,
//!         first_seed: 1000,
//!         size: 64,
//!         videos: 1,
//!         ensemble: false,
//!         execute: Some(4),
//!         out: "eval/button".into(),
//!         checkpoint: Some("runs/default-job".into()),
//!         max_steps: Some(150),
//!     },
//!     &mut policy,
//! )?;
//! println!("{}/{} (95% CI {:?})", report.successes, report.episodes.len(), report.ci95);
//! # Ok::<(), starvla_sim::SimError>(())
//! ```

pub mod assets;
pub mod cli;
pub mod demo;
pub mod error;
pub mod eval;
pub mod experts;
pub mod physics;
pub mod policy;
pub mod remote;
pub mod render;
pub mod rng;
pub mod tasks;

pub use error::{Result, SimError};
pub use physics::{Kind, Physics};
