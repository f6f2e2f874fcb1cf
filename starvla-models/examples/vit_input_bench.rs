//! What the ViT backbone's input side costs per batch on the trainer's thread:
//! `cargo run --release -p starvla-models --example vit_input_bench`.
//!
//! A ViT with one narrow layer (so that the image path dominates) encodes a batch of 64 on
//! ndarray, with images already at the model's size (no resampling: what the LeRobot loader and
//! the simulator send) and with images one pixel larger (bilinear resampling first). Sizes as the
//! ALOHA configs: 112 px with patch 8 and 224 px with patch 16, both 196 patches.

use std::time::Instant;

use burn::backend::NdArray;
use starvla_core::{Backbone, BackboneRequest, Example, RgbImage};
use starvla_models::vit::VitBackboneConfig;

type B = NdArray<f32>;

fn batch(side: usize, n: usize) -> Vec<Example> {
    (0..n)
        .map(|k| {
            let bytes = (0..side * side * 3).map(|i| ((i * 31 + k * 7) % 256) as u8).collect();
            Example::new(vec![RgbImage::new(side, side, bytes).unwrap()], "pick up the cube")
        })
        .collect()
}

fn main() {
    let device = Default::default();
    let n = 64;
    for (size, patch) in [(112, 8), (224, 16)] {
        let cfg = VitBackboneConfig::new()
            .with_image_size(size)
            .with_patch_size(patch)
            .with_hidden_size(8)
            .with_num_layers(1)
            .with_num_heads(1)
            .with_intermediate_size(8);
        let vit = cfg.init::<B>(&device).unwrap();
        for (label, side) in [("at the model's size", size), ("1 px larger (resampled)", size + 1)] {
            let examples = batch(side, n);
            let run = || {
                let out = vit.encode(&BackboneRequest::plain(&examples)).unwrap();
                // Wait for the result so the time covers the whole encode.
                let _ = out.hidden_states.last().unwrap().clone().into_data();
            };
            run();
            let reps = 10;
            let t = Instant::now();
            for _ in 0..reps {
                run();
            }
            let ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
            println!(
                "vit encode, batch {n}, {size}x{size} model / patch {patch}, images {side}x{side} {label}: {ms:.1} ms per batch ({:.0} images/s)",
                n as f64 * 1e3 / ms
            );
        }
    }
}
