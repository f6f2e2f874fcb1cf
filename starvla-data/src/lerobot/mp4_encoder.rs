//! One camera's mp4 (AV1 through libsvtav1 or libaom, H.264 through libx264; yuv420p, GOP 2),
//! open for the whole recording. Only in builds with the `video` feature (FFmpeg).

use std::path::{Path, PathBuf};

use ffmpeg_next as ff;
use starvla_core::{Error, Result, RgbImage};

use super::codec::VideoCodec;

fn werr(path: &Path, message: impl Into<String>) -> Error {
    Error::Parse { file: path.display().to_string(), message: message.into() }
}

/// One camera's mp4, open for the whole recording.
pub(super) struct Mp4Encoder {
    path: PathBuf,
    octx: ff::format::context::Output,
    encoder: ff::encoder::Video,
    scaler: ff::software::scaling::Context,
    frames: i64,
    time_base: ff::Rational,
    stream_tb: ff::Rational,
    width: usize,
    height: usize,
}

impl Mp4Encoder {
    pub(super) fn open(path: &Path, width: usize, height: usize, fps: u32, codec: VideoCodec, crf: u32) -> Result<Self> {
        crate::video::init();
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
        }
        // Debian's SVT-AV1 (1.4) refuses frames under 64 px; libaom encodes those.
        let name = match codec {
            VideoCodec::Av1 if width >= 64 && height >= 64 => "libsvtav1",
            VideoCodec::Av1 => "libaom-av1",
            VideoCodec::H264 => "libx264",
            VideoCodec::Png => return Err(werr(path, "PNG cameras are not encoded as video")),
        };
        let enc_codec = ff::encoder::find_by_name(name).ok_or_else(|| werr(path, format!("the system FFmpeg has no `{name}` encoder")))?;
        let mut octx = ff::format::output(path).map_err(|e| werr(path, format!("cannot create mp4: {e}")))?;
        let global = octx.format().flags().contains(ff::format::Flags::GLOBAL_HEADER);
        let mut ctx = ff::codec::context::Context::new_with_codec(enc_codec).encoder().video().map_err(|e| werr(path, e.to_string()))?;
        let time_base = ff::Rational::new(1, fps as i32);
        ctx.set_width(width as u32);
        ctx.set_height(height as u32);
        ctx.set_format(ff::format::Pixel::YUV420P);
        ctx.set_time_base(time_base);
        ctx.set_frame_rate(Some(ff::Rational::new(fps as i32, 1)));
        ctx.set_gop(2);
        ctx.set_max_b_frames(0);
        if global {
            ctx.set_flags(ff::codec::Flags::GLOBAL_HEADER);
        }
        let mut opts = ff::Dictionary::new();
        opts.set("crf", &crf.to_string());
        match name {
            "libsvtav1" => {
                opts.set("preset", "12");
                opts.set("svtav1-params", "keyint=2");
            }
            "libaom-av1" => {
                opts.set("cpu-used", "8");
                opts.set("row-mt", "1");
            }
            _ => {}
        }
        let encoder = ctx.open_with(opts).map_err(|e| werr(path, format!("cannot open the {name} encoder: {e}")))?;
        {
            let mut st = octx.add_stream(enc_codec).map_err(|e| werr(path, e.to_string()))?;
            st.set_parameters(&encoder);
            st.set_time_base(time_base);
        }
        octx.write_header().map_err(|e| werr(path, format!("cannot write the mp4 header: {e}")))?;
        let stream_tb = octx.stream(0).unwrap().time_base();
        let scaler = ff::software::scaling::Context::get(
            ff::format::Pixel::RGB24,
            width as u32,
            height as u32,
            ff::format::Pixel::YUV420P,
            width as u32,
            height as u32,
            ff::software::scaling::Flags::BILINEAR,
        )
        .map_err(|e| werr(path, e.to_string()))?;
        Ok(Self { path: path.to_path_buf(), octx, encoder, scaler, frames: 0, time_base, stream_tb, width, height })
    }

    fn drain(&mut self) -> Result<()> {
        let mut pkt = ff::Packet::empty();
        while self.encoder.receive_packet(&mut pkt).is_ok() {
            pkt.set_stream(0);
            // One frame long: without a duration the mp4 edit list ends at the last frame's
            // start and demuxers drop that frame.
            if pkt.duration() == 0 {
                pkt.set_duration(1);
            }
            pkt.rescale_ts(self.time_base, self.stream_tb);
            pkt.write_interleaved(&mut self.octx).map_err(|e| werr(&self.path, format!("cannot write video data: {e}")))?;
        }
        Ok(())
    }

    /// Encodes one frame (already checked to be `width` x `height`).
    pub(super) fn push(&mut self, img: &RgbImage) -> Result<()> {
        let mut rgb = ff::frame::Video::new(ff::format::Pixel::RGB24, self.width as u32, self.height as u32);
        let stride = rgb.stride(0);
        let row = self.width * 3;
        for y in 0..self.height {
            rgb.data_mut(0)[y * stride..y * stride + row].copy_from_slice(&img.as_bytes()[y * row..(y + 1) * row]);
        }
        let mut yuv = ff::frame::Video::empty();
        self.scaler.run(&rgb, &mut yuv).map_err(|e| werr(&self.path, e.to_string()))?;
        yuv.set_pts(Some(self.frames));
        self.frames += 1;
        self.encoder.send_frame(&yuv).map_err(|e| werr(&self.path, format!("encoding failed: {e}")))?;
        self.drain()
    }

    pub(super) fn finish(mut self) -> Result<()> {
        self.encoder.send_eof().map_err(|e| werr(&self.path, e.to_string()))?;
        self.drain()?;
        self.octx.write_trailer().map_err(|e| werr(&self.path, format!("cannot finish the mp4: {e}")))
    }
}

// SAFETY: the FFmpeg contexts are owned by the writer alone and used through `&mut self`.
unsafe impl Send for Mp4Encoder {}
