//! The crate's error type: every variant names what is at fault (a file, a task, a body name, a
//! CLI flag) so a user can fix the input without reading our code.

use std::path::PathBuf;

/// Result with [`SimError`].
pub type Result<T, E = SimError> = std::result::Result<T, E>;

/// Errors of the simulator crate.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// MuJoCo refused a model file.
    #[error("MuJoCo could not load {path}: {message}")]
    Model { path: PathBuf, message: String },
    /// An asset folder unpacked by `starvla-sim/setup.sh` is missing.
    #[error("{what} not found at {path}: run `starvla-sim/setup.sh` (or set STARVLA_MUJOCO_DIR)")]
    Assets { what: &'static str, path: PathBuf },
    /// A model has no element of that kind and name.
    #[error("{model}: no {kind} named `{name}`")]
    Name { model: String, kind: &'static str, name: String },
    /// A task name is not known.
    #[error("unknown task `{name}`; known: {known}")]
    UnknownTask { name: String, known: String },
    /// Offscreen rendering failed (EGL, GL context, camera).
    #[error("rendering: {0}")]
    Render(String),
    /// Bad input: a flag, a shape, a file's content.
    #[error("invalid input: {0}")]
    Input(String),
    /// Something this crate does not do (yet), named.
    #[error("{0}")]
    Unsupported(String),
    /// An error of the data crate (demonstration writing, video).
    #[error("{0}")]
    Data(String),
    /// An error of a policy (framework, checkpoint, statistics).
    #[error("policy: {0}")]
    Policy(String),
}

impl SimError {
    /// An I/O error at `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        SimError::Io { path: path.into(), source }
    }
}
