//! Samples/s on a dataset: `cargo run --release -p starvla-data --example bench -- DIR [HORIZON]`.
//! Random access in one thread (like `LeRobotDataset[i]` in one process), then the prefetching
//! loader over a one-dataset mixture with 1 and 2 workers.

use std::sync::Arc;
use std::time::Instant;

use starvla_data::LeRobotDataset;
use starvla_data::loader::{Loader, LoaderOptions};
use starvla_data::mixture::{Mixture, MixtureEntry, MixtureOptions, SplitMix64};
use starvla_data::sample::{SampleOptions, sample};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dir = std::path::PathBuf::from(args.first().expect("usage: bench DIR [HORIZON]"));
    let horizon: usize = args.get(1).map_or(16, |h| h.parse().unwrap());
    let ds = LeRobotDataset::open(&dir).unwrap();
    let opts = SampleOptions { action_horizon: horizon, include_state: true, ..Default::default() };
    let mut rng = SplitMix64::new(1);
    let idx: Vec<usize> = (0..200).map(|_| rng.below(ds.len())).collect();
    sample(&ds, 0, &opts).unwrap();
    let t = Instant::now();
    for &i in &idx {
        sample(&ds, i, &opts).unwrap();
    }
    println!("starvla-data: {:.1} samples/s (random access, 1 thread)", 200.0 / t.elapsed().as_secs_f64());
    let parent = dir.parent().unwrap();
    let entry = MixtureEntry { dataset: dir.file_name().unwrap().to_str().unwrap().into(), weight: 1.0, robot_type: "bench".into() };
    let cfg: starvla_core::config::VlaDataConfig =
        serde_json::from_value(serde_json::json!({"data_root_dir": "", "data_mix": "", "include_state": true})).unwrap();
    let mix = Arc::new(Mixture::open(parent, &[entry], &cfg, &MixtureOptions::from_config(&cfg, horizon, 0)).unwrap());
    for workers in [1, 2] {
        let o = LoaderOptions { batch_size: 8, workers, queue_batches: 4, epoch: 0, max_batches: Some(25), start_batch: 0 };
        let t = Instant::now();
        let n: usize = Loader::new(mix.clone(), o).map(|b| b.unwrap().len()).sum();
        println!("starvla-data loader, {workers} workers: {:.1} samples/s", n as f64 / t.elapsed().as_secs_f64());
    }
}
