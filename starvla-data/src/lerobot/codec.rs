//! How a recording stores camera frames ([`VideoCodec`]): read by the writer, which picks the
//! per-camera sink, and by the mp4 encoder, which configures FFmpeg for it.

use starvla_core::{Error, Result};

/// How camera frames are stored. AV1 is encoded by libsvtav1, or by libaom-av1 for frames under
/// 64 pixels (which Debian's SVT-AV1 refuses). The mp4 codecs need the `video` feature.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VideoCodec {
    /// mp4 through libsvtav1 (LeRobot's default).
    Av1,
    /// mp4 through libx264.
    H264,
    /// No video: lossless PNG per frame inside the data parquet (`image` features).
    Png,
}

impl VideoCodec {
    /// `av1`, `h264` or `png`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "av1" => Ok(Self::Av1),
            "h264" => Ok(Self::H264),
            "png" => Ok(Self::Png),
            other => Err(Error::Input(format!("unknown camera codec `{other}` (expected av1, h264 or png)"))),
        }
    }
}
