//! Encoded frames stored inside parquet files (LeRobot `image` features): PNG (any bit depth and
//! colour type, through the `png` crate) and JPEG (FFmpeg's decoder), to RGB8.

#[cfg(feature = "video")]
use ffmpeg_next as ff;
use starvla_core::RgbImage;

/// Decodes JPEG bytes with FFmpeg's MJPEG decoder.
#[cfg(feature = "video")]
fn decode_jpeg(bytes: &[u8]) -> Result<RgbImage, String> {
    crate::video::init();
    let codec = ff::decoder::find(ff::codec::Id::MJPEG).ok_or("the system FFmpeg has no JPEG decoder")?;
    let mut dec = ff::codec::context::Context::new_with_codec(codec).decoder().video().map_err(|e| e.to_string())?;
    dec.send_packet(&ff::Packet::copy(bytes)).map_err(|e| format!("bad JPEG: {e}"))?;
    let _ = dec.send_eof();
    let mut frame = ff::frame::Video::empty();
    dec.receive_frame(&mut frame).map_err(|e| format!("bad JPEG: {e}"))?;
    // Full-resolution chroma interpolation, close to libjpeg's (PIL's) fancy upsampling.
    let flags = ff::software::scaling::Flags::BILINEAR
        | ff::software::scaling::Flags::FULL_CHR_H_INT
        | ff::software::scaling::Flags::FULL_CHR_H_INP
        | ff::software::scaling::Flags::ACCURATE_RND;
    crate::video::frame_to_rgb(&frame, &mut None, flags)
}

#[cfg(not(feature = "video"))]
fn decode_jpeg(_bytes: &[u8]) -> Result<RgbImage, String> {
    Err("JPEG images are decoded by FFmpeg, and this build has none (starvla-data without its `video` feature)".into())
}

/// Decodes PNG or JPEG bytes to RGB8.
pub fn decode(bytes: &[u8]) -> Result<RgbImage, String> {
    if bytes.starts_with(&[0xFF, 0xD8]) {
        return decode_jpeg(bytes);
    }
    if !bytes.starts_with(b"\x89PNG") {
        return Err("not a PNG image".into());
    }
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec.read_info().map_err(|e| format!("bad PNG: {e}"))?;
    let mut buf = vec![0; reader.output_buffer_size().ok_or("PNG too large")?];
    let info = reader.next_frame(&mut buf).map_err(|e| format!("bad PNG: {e}"))?;
    buf.truncate(info.buffer_size());
    let (w, h) = (info.width as usize, info.height as usize);
    let rgb = match info.color_type {
        png::ColorType::Rgb => buf,
        png::ColorType::Rgba => buf.chunks(4).flat_map(|p| [p[0], p[1], p[2]]).collect(),
        png::ColorType::Grayscale => buf.iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => buf.chunks(2).flat_map(|p| [p[0], p[0], p[0]]).collect(),
        png::ColorType::Indexed => return Err("indexed PNG was not expanded".into()),
    };
    RgbImage::new(w, h, rgb).map_err(|e| e.to_string())
}
