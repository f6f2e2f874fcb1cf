//! Video support left out of this build (`starvla-data` without its `video` feature, so the binary
//! links no FFmpeg): the same API as the FFmpeg reader, each call an error naming what is missing.
//! Datasets whose cameras are `image` features (PNG in the data parquet) read as usual.

use std::path::Path;

use starvla_core::{Error, Result, RgbImage};

/// LeRobot's default timestamp tolerance.
pub const DEFAULT_TOLERANCE_S: f64 = 1e-4;

fn missing(path: &Path) -> Error {
    Error::Parse {
        file: path.display().to_string(),
        message: "this build has no video support (starvla-data was built without its `video` feature, which links \
                  FFmpeg); rebuild with it, or record cameras as images (`--codec png`)"
            .into(),
    }
}

/// Stands in for the FFmpeg reader: [`VideoReader::open`] always fails with the reason.
#[derive(Debug)]
pub struct VideoReader {
    _never: std::convert::Infallible,
}

impl VideoReader {
    pub fn open(path: &Path) -> Result<Self> {
        Err(missing(path))
    }

    pub fn path(&self) -> &Path {
        match self._never {}
    }

    pub fn size(&self) -> (usize, usize) {
        match self._never {}
    }

    pub fn frames_at(&mut self, _timestamps: &[f64], _tolerance_s: f64) -> Result<Vec<RgbImage>> {
        match self._never {}
    }

    pub fn decode_all_timestamps(&mut self) -> Result<Vec<f64>> {
        match self._never {}
    }
}

/// Stands in for the reader pool: every request fails with the reason.
#[derive(Debug, Default)]
pub struct DecoderPool;

impl DecoderPool {
    pub fn new(_per_file: usize, _total: usize) -> Self {
        Self
    }

    /// Idle readers now open (never any).
    pub fn idle_readers(&self) -> usize {
        0
    }

    pub fn frames_at(&self, path: &Path, _timestamps: &[f64], _tolerance_s: f64) -> Result<Vec<RgbImage>> {
        Err(missing(path))
    }
}
