//! The recording behind `fixtures/lerobot/written` and `written_png`: two episodes (5 and 7
//! frames, tasks "reach" and "push") of two cameras with a deterministic gradient per frame, a
//! 3-D state and a 2-D action. Shared by the tests, which write it to temporary folders, and by
//! `cargo run -p starvla-data --example write_fixtures`, which rewrites the committed fixtures.

use std::path::Path;

use starvla_core::RgbImage;
use starvla_data::lerobot::writer::{LeRobotWriter, VideoCodec, WriterConfig};

/// Frame `t` of a `w`x`h` camera.
pub fn picture(w: usize, h: usize, t: usize) -> RgbImage {
    let data = (0..w * h)
        .flat_map(|i| {
            let (x, y) = (i % w, i / w);
            [(x * 4 + t * 9) as u8, (y * 5) as u8, (128 + t * 3) as u8]
        })
        .collect();
    RgbImage::new(w, h, data).unwrap()
}

/// Writes the recording to `root` with `codec` cameras.
pub fn write_demo(root: &Path, codec: VideoCodec) {
    let cfg = WriterConfig {
        fps: 10,
        robot_type: Some("sim_arm".into()),
        cameras: vec![("observation.images.top".into(), 32, 48), ("observation.images.side".into(), 64, 64)],
        state_dim: Some(3),
        action_dim: 2,
        codec,
        crf: 20,
    };
    let mut w = LeRobotWriter::create(root, cfg).unwrap();
    for (ep, len) in [5usize, 7].into_iter().enumerate() {
        for t in 0..len {
            let s = [ep as f32, t as f32, 0.5];
            let a = [t as f32 * 0.1, -(ep as f32)];
            w.add_frame(&[picture(48, 32, t), picture(64, 64, t)], Some(&s), &a, if ep == 0 { "reach" } else { "push" }).unwrap();
        }
        w.save_episode().unwrap();
    }
    w.finalize().unwrap();
}
