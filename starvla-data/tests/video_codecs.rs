//! HEVC and H.264 with B-frames decode frame-exact at their timestamps, in any request order.

use crate::common;
use common::*;

use std::path::PathBuf;

use starvla_data::video::{DEFAULT_TOLERANCE_S, DecoderPool, VideoReader};

fn dir() -> PathBuf {
    fixtures().join("video")
}

#[test]
fn hevc_and_h264_bframes_match_pyav() {
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir().join("ref.json")).unwrap()).unwrap();
    let pool = DecoderPool::new(2, 1);
    for name in ["hevc.mp4", "h264_bframes.mp4"] {
        let path = dir().join(name);
        let want: Vec<f64> = r["timestamps"][name].as_array().unwrap().iter().map(|t| t.as_f64().unwrap()).collect();
        let got = VideoReader::open(&path).unwrap().decode_all_timestamps().unwrap();
        assert_eq!(got.len(), want.len(), "{name}: frame count");
        for (a, b) in got.iter().zip(&want) {
            assert!((a - b).abs() < 1e-6, "{name}: timestamps {got:?} vs {want:?}");
        }
        // Backwards, forwards, repeated: the pool's reader seeks or continues as needed.
        for k in [11usize, 0, 5, 5, 11, 0] {
            let img = pool.frames_at(&path, &[want[k]], DEFAULT_TOLERANCE_S).unwrap().pop().unwrap();
            assert_eq!((img.width(), img.height()), (52, 36));
            let (_, _, reference) = read_png(&dir().join(format!("{}_{k:02}.png", &name[..name.len() - 4])));
            let d = mad(img.as_bytes(), &reference);
            assert!(d <= 2.0, "{name} frame {k}: mean abs diff {d}");
        }
        // Several timestamps in one call.
        let imgs = pool.frames_at(&path, &[want[5], want[0], want[11]], DEFAULT_TOLERANCE_S).unwrap();
        assert_eq!(imgs.len(), 3);
        // A timestamp between frames is refused, naming the file.
        let err = pool.frames_at(&path, &[0.05], DEFAULT_TOLERANCE_S).unwrap_err().to_string();
        assert!(err.contains(name) && err.contains("0.0500"), "{err}");
        assert!(pool.idle_readers() <= 1, "the pool keeps at most `total` idle readers");
    }
}

#[test]
fn jpeg_and_png_frames_decode() {
    let jpg = std::fs::read(dir().join("frame.jpg")).unwrap();
    let img = starvla_data::image::decode(&jpg).unwrap();
    let (w, h, want) = read_png(&dir().join("frame_jpg_decoded.png"));
    assert_eq!((img.width(), img.height()), (w, h));
    let d = mad(img.as_bytes(), &want);
    assert!(d <= 2.0, "JPEG vs PIL: mean abs diff {d}");
    let png = std::fs::read(dir().join("hevc_00.png")).unwrap();
    assert_eq!(starvla_data::image::decode(&png).unwrap().width(), 52);
    assert!(starvla_data::image::decode(b"garbage").unwrap_err().contains("not a PNG"));
}
