//! `--backend cpu|wgpu|cuda`: which burn backends this binary was compiled with.

use starvla_core::{Error, Result};

/// A backend named on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackendChoice {
    Cpu,
    Wgpu,
    Cuda,
}

impl BackendChoice {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "cpu" | "ndarray" => Ok(Self::Cpu),
            "wgpu" => Ok(Self::Wgpu),
            "cuda" => Ok(Self::Cuda),
            other => Err(Error::Unknown { kind: "backend", name: other.to_string(), known: "cpu, wgpu, cuda".into() }),
        }
    }

    /// The cargo feature that compiles this backend in.
    pub fn feature(self) -> &'static str {
        match self {
            Self::Cpu => "ndarray",
            Self::Wgpu => "wgpu",
            Self::Cuda => "cuda",
        }
    }

    /// Whether this binary has it.
    pub fn compiled(self) -> bool {
        match self {
            Self::Cpu => cfg!(feature = "ndarray"),
            Self::Wgpu => cfg!(feature = "wgpu"),
            Self::Cuda => cfg!(any(feature = "cuda", feature = "cuda-unfused")),
        }
    }

    /// An error saying how to get a backend that was not compiled in.
    pub fn not_compiled(self) -> Error {
        Error::Unsupported(format!(
            "backend `{}` was not compiled into this binary; rebuild with `--features {}`",
            match self {
                Self::Cpu => "cpu",
                Self::Wgpu => "wgpu",
                Self::Cuda => "cuda",
            },
            self.feature()
        ))
    }
}
