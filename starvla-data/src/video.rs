//! Video frames at exact timestamps: AV1, H.264 and HEVC mp4 through FFmpeg (`ffmpeg-next`
//! against the system's libav*).
//!
//! Semantics follow LeRobot's PyAV reader: seek to the keyframe at or before the first requested
//! time, decode forward until the last one, and return per request the decoded frame closest in
//! time, which must lie within `tolerance_s` (LeRobot's default 1e-4 s). Frames are converted to
//! RGB only when chosen. A [`VideoReader`] stays open between calls and, when the next request
//! lies a little ahead of the last decoded frame, keeps decoding instead of seeking again;
//! [`DecoderPool`] keeps readers per file for all threads.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, Once};

use ffmpeg_next as ff;
use starvla_core::{Error, Result, RgbImage};

use crate::cache::Lru;

/// LeRobot's default timestamp tolerance.
pub const DEFAULT_TOLERANCE_S: f64 = 1e-4;

/// Continue decoding instead of seeking when the target is at most this far ahead (seconds).
const CONTINUE_WINDOW_S: f64 = 0.5;

pub(crate) fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        let _ = ff::init();
        ff::util::log::set_level(ff::util::log::Level::Fatal);
    });
}

fn verr(path: &Path, message: impl Into<String>) -> Error {
    Error::Parse { file: path.display().to_string(), message: message.into() }
}

/// One open mp4 (its best video stream) with its decoder.
pub struct VideoReader {
    path: PathBuf,
    input: ff::format::context::Input,
    stream: usize,
    time_base: f64,
    decoder: ff::decoder::Video,
    scaler: Option<ff::software::scaling::Context>,
    /// Timestamp of the last frame decoded (None right after opening or seeking).
    position: Option<f64>,
    eof: bool,
    /// Average frame duration, seconds (for the seek margin).
    frame_s: f64,
}

// SAFETY: every FFmpeg object here (format context, decoder, swscale context) is owned by this
// reader alone and used only through `&mut self`, so moving the reader to another thread is sound.
unsafe impl Send for VideoReader {}

impl std::fmt::Debug for VideoReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "VideoReader({})", self.path.display())
    }
}

impl VideoReader {
    /// Opens `path`; errors name the file.
    pub fn open(path: &Path) -> Result<Self> {
        init();
        if !path.exists() {
            return Err(Error::io(path, std::io::Error::new(std::io::ErrorKind::NotFound, "video file is missing")));
        }
        let input = ff::format::input(path).map_err(|e| verr(path, format!("cannot open video: {e}")))?;
        let st = input.streams().best(ff::media::Type::Video).ok_or_else(|| verr(path, "has no video stream"))?;
        let stream = st.index();
        let tb = st.time_base();
        let time_base = tb.numerator() as f64 / tb.denominator() as f64;
        let rate = st.avg_frame_rate();
        let frame_s = if rate.numerator() > 0 { rate.denominator() as f64 / rate.numerator() as f64 } else { 1.0 / 30.0 };
        let ctx = ff::codec::context::Context::from_parameters(st.parameters()).map_err(|e| verr(path, format!("bad codec parameters: {e}")))?;
        let decoder = ctx.decoder().video().map_err(|e| verr(path, format!("no decoder for this codec in the system FFmpeg: {e}")))?;
        Ok(Self { path: path.to_path_buf(), input, stream, time_base, decoder, scaler: None, position: None, eof: false, frame_s })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Frame size `(width, height)`.
    pub fn size(&self) -> (usize, usize) {
        (self.decoder.width() as usize, self.decoder.height() as usize)
    }

    fn seek(&mut self, t: f64) -> Result<()> {
        // avformat_seek_file with stream -1 takes AV_TIME_BASE (microseconds); max_ts = target
        // lands on the keyframe at or before it. One frame of margin as LeRobot does.
        let ts = (((t - self.frame_s).max(0.0)) * 1e6).floor() as i64;
        self.input.seek(ts, ..ts).map_err(|e| verr(&self.path, format!("seek to {t:.4}s failed: {e}")))?;
        self.decoder.flush();
        self.position = None;
        self.eof = false;
        Ok(())
    }

    /// Decodes the next frame; `None` at the end of the stream.
    fn next_frame(&mut self) -> Result<Option<(f64, ff::frame::Video)>> {
        let mut frame = ff::frame::Video::empty();
        loop {
            match self.decoder.receive_frame(&mut frame) {
                Ok(()) => {
                    let Some(pts) = frame.pts().or(frame.timestamp()) else { continue };
                    let t = pts as f64 * self.time_base;
                    self.position = Some(t);
                    return Ok(Some((t, frame)));
                }
                Err(ff::Error::Eof) => return Ok(None),
                Err(ff::Error::Other { errno }) if errno == ff::util::error::EAGAIN => {}
                Err(e) => return Err(verr(&self.path, format!("decoding failed: {e}"))),
            }
            if self.eof {
                return Ok(None);
            }
            // Feed packets until the decoder has output.
            let mut packet = ff::Packet::empty();
            match packet.read(&mut self.input) {
                Ok(()) => {
                    if packet.stream() == self.stream {
                        self.decoder.send_packet(&packet).map_err(|e| verr(&self.path, format!("corrupt video packet: {e}")))?;
                    }
                }
                Err(ff::Error::Eof) => {
                    self.eof = true;
                    let _ = self.decoder.send_eof();
                }
                Err(e) => return Err(verr(&self.path, format!("cannot read video data: {e}"))),
            }
        }
    }

    fn convert_rgb(&mut self, frame: &ff::frame::Video) -> Result<RgbImage> {
        // PyAV's default conversion (what LeRobot's readers return).
        frame_to_rgb(frame, &mut self.scaler, ff::software::scaling::Flags::BILINEAR).map_err(|m| verr(&self.path, m))
    }

    /// The frames closest to `timestamps` (seconds, any order), each within `tolerance_s`.
    pub fn frames_at(&mut self, timestamps: &[f64], tolerance_s: f64) -> Result<Vec<RgbImage>> {
        if timestamps.is_empty() {
            return Ok(Vec::new());
        }
        let first = timestamps.iter().cloned().fold(f64::INFINITY, f64::min);
        let last = timestamps.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let ahead = self.position.is_some_and(|p| first > p + tolerance_s && first - p <= CONTINUE_WINDOW_S);
        if !ahead {
            self.seek(first)?;
        }
        // Per request: (distance, image) of the best frame so far.
        let mut best: Vec<Option<(f64, RgbImage)>> = vec![None; timestamps.len()];
        loop {
            let Some((t, frame)) = self.next_frame()? else { break };
            let mut rgb: Option<RgbImage> = None;
            for (i, &q) in timestamps.iter().enumerate() {
                let d = (t - q).abs();
                if d < tolerance_s && best[i].as_ref().is_none_or(|(bd, _)| d < *bd) {
                    if rgb.is_none() {
                        rgb = Some(self.convert_rgb(&frame)?);
                    }
                    best[i] = Some((d, rgb.clone().unwrap()));
                }
            }
            if t >= last {
                break;
            }
        }
        best.into_iter()
            .zip(timestamps)
            .map(|(b, q)| {
                b.map(|(_, img)| img).ok_or_else(|| {
                    verr(
                        &self.path,
                        format!(
                            "no frame within {tolerance_s}s of timestamp {q:.4}s (last decoded at {})",
                            self.position.map_or("none".to_string(), |p| format!("{p:.4}s"))
                        ),
                    )
                })
            })
            .collect()
    }

    /// Decodes every frame from the start; returns their timestamps (for `verify`).
    pub fn decode_all_timestamps(&mut self) -> Result<Vec<f64>> {
        self.seek(0.0)?;
        let mut out = Vec::new();
        while let Some((t, frame)) = self.next_frame()? {
            self.convert_rgb(&frame)?;
            out.push(t);
        }
        Ok(out)
    }
}

/// A decoded frame as RGB8; `scaler` is reused while size and format stay the same.
pub(crate) fn frame_to_rgb(
    frame: &ff::frame::Video,
    scaler: &mut Option<ff::software::scaling::Context>,
    flags: ff::software::scaling::Flags,
) -> Result<RgbImage, String> {
    let (w, h) = (frame.width(), frame.height());
    let stale = scaler.as_ref().is_none_or(|s| s.input().width != w || s.input().height != h || s.input().format != frame.format());
    if stale {
        *scaler = Some(
            ff::software::scaling::Context::get(frame.format(), w, h, ff::format::Pixel::RGB24, w, h, flags).map_err(|e| format!("no RGB conversion: {e}"))?,
        );
    }
    let mut rgb = ff::frame::Video::empty();
    scaler.as_mut().unwrap().run(frame, &mut rgb).map_err(|e| format!("RGB conversion failed: {e}"))?;
    let (w, h) = (w as usize, h as usize);
    let stride = rgb.stride(0);
    let data = rgb.data(0);
    let mut out = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        out.extend_from_slice(&data[y * stride..y * stride + w * 3]);
    }
    RgbImage::new(w, h, out).map_err(|e| e.to_string())
}

/// Open readers per file, shared by threads: a reader is taken out for one call and put back.
/// At most `per_file` idle readers per file and `total` idle readers overall stay open (least
/// recently used files are closed first), so a v2.x dataset of thousands of mp4s keeps a
/// bounded number of decoders and file handles.
#[derive(Debug)]
pub struct DecoderPool {
    idle: Mutex<Lru<PathBuf, Vec<VideoReader>>>,
    per_file: usize,
}

impl Default for DecoderPool {
    fn default() -> Self {
        Self::new(4, 64)
    }
}

impl DecoderPool {
    pub fn new(per_file: usize, total: usize) -> Self {
        Self { idle: Mutex::new(Lru::new(total.max(1))), per_file: per_file.max(1) }
    }

    /// Idle readers now open.
    pub fn idle_readers(&self) -> usize {
        self.idle.lock().unwrap().weight()
    }

    /// Frames of `path` at `timestamps` (see [`VideoReader::frames_at`]).
    pub fn frames_at(&self, path: &Path, timestamps: &[f64], tolerance_s: f64) -> Result<Vec<RgbImage>> {
        let key = path.to_path_buf();
        let taken = {
            let mut idle = self.idle.lock().unwrap();
            let r = idle.get_mut(&key).and_then(|v| v.pop());
            let n = idle.get(&key).map_or(0, |v| v.len());
            idle.reweigh(&key, n);
            r
        };
        let mut reader = match taken {
            Some(r) => r,
            None => VideoReader::open(path)?,
        };
        let out = reader.frames_at(timestamps, tolerance_s);
        if out.is_ok() {
            let mut idle = self.idle.lock().unwrap();
            match idle.get_mut(&key) {
                Some(v) => {
                    if v.len() < self.per_file {
                        v.push(reader);
                    }
                    let n = v.len();
                    idle.reweigh(&key, n);
                }
                None => idle.insert(key, vec![reader], 1),
            }
        }
        out
    }
}
