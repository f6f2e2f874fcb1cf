//! The crate's error type. Every variant carries the place at fault: a file, a YAML key path, a
//! tensor name or a field, so that a user can fix the input without reading our code.

use std::path::PathBuf;

/// Result with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Errors of the core contracts.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A configuration value is missing, malformed or unknown. `key` is the full dotted path.
    #[error("config {file}: `{key}`: {message}")]
    Config { file: String, key: String, message: String },
    /// A JSON/YAML document could not be parsed at all.
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    /// An example or batch does not fit what the model expects (shape, missing field).
    #[error("invalid input: {0}")]
    Input(String),
    /// A name (framework, head, backbone, normaliser, embodiment) is not registered.
    #[error("unknown {kind} `{name}`; known: {known}")]
    Unknown { kind: &'static str, name: String, known: String },
    /// Checkpoint tensors do not match the model.
    #[error("{file}: {message}")]
    Checkpoint { file: String, message: String },
    /// Statistics are missing or inconsistent for a key.
    #[error("statistics: {0}")]
    Statistics(String),
    /// A capability a component does not provide (named, never silently faked).
    #[error("{0}")]
    Unsupported(String),
}

impl Error {
    /// An I/O error at `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }

    /// A configuration error at the dotted `key` of `file`.
    pub fn config(file: impl Into<String>, key: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Config { file: file.into(), key: key.into(), message: message.into() }
    }
}
