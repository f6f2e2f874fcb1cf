//! MetaWorld (the PyPI package `metaworld` 3.1.1) on our MuJoCo: the Sawyer arm driven through
//! its mocap weld (`sawyer_xyz_env.py`), one file per task (or per family of tasks that differ
//! only in data: button-press, handle, plate-slide, faucet, coffee, door lock, stick, nut) with
//! the package's reset ranges, success function and scripted policy, MJCF and meshes read from
//! the unpacked package. All 50 tasks of MT50 ([`TASKS`]).
//!
//! Observation for a policy, as LeRobot's MetaWorld env (`lerobot/envs/metaworld.py`): the
//! `corner2` camera (with LeRobot's camera position and its 180 degree flip) and the 4-D state
//! `[hand x, y, z, gripper opening]`; action: 4-D `[dx, dy, dz, grip]` in [-1, 1]. Resets follow
//! LeRobot's seeded reset (`env.seed(seed)`, then `env.reset()`), and draw from numpy's generator
//! bit for bit ([`crate::rng`]), so seed `s` puts objects and goals where Python's does.

mod quat;
mod sawyer;
pub mod tasks;

pub use sawyer::{OBS_DIM, SawyerCore, SawyerEnv, SawyerTask, TaskDef};
pub use tasks::TASKS;
