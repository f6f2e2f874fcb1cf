//! Where the run-time assets live: `<workspace root>/.mujoco/` as filled by `setup.sh`
//! (libmujoco, the unpacked `metaworld` 3.1.1 and `gym-aloha` 0.1.5 packages), or the folder
//! named by `STARVLA_MUJOCO_DIR`. Assets are read from there, never copied into the repository.

use std::path::PathBuf;

use crate::error::{Result, SimError};

/// The asset root: `$STARVLA_MUJOCO_DIR`, else `<workspace root>/.mujoco`.
pub fn root() -> PathBuf {
    if let Some(dir) = std::env::var_os("STARVLA_MUJOCO_DIR") {
        return PathBuf::from(dir);
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(".mujoco")
}

/// The unpacked `metaworld` package (its `assets/`, `envs/`, `policies/`).
pub fn metaworld_dir() -> Result<PathBuf> {
    existing("the metaworld 3.1.1 package", root().join("metaworld"))
}

/// The unpacked `gym_aloha` package (its `assets/`).
pub fn aloha_dir() -> Result<PathBuf> {
    existing("the gym-aloha 0.1.5 package", root().join("gym_aloha"))
}

/// A file below the asset root, with an error naming `setup.sh` if it is missing.
pub fn file(what: &'static str, relative: &str) -> Result<PathBuf> {
    let path = root().join(relative);
    if path.is_file() { Ok(path) } else { Err(SimError::Assets { what, path }) }
}

fn existing(what: &'static str, path: PathBuf) -> Result<PathBuf> {
    if path.is_dir() { Ok(path) } else { Err(SimError::Assets { what, path }) }
}
