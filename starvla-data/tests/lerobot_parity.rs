//! Our samples and statistics against lerobot 0.6.1's own reading of the same datasets
//! (fixtures/lerobot/make_fixtures.py writes the datasets and lerobot's reference outputs).

use crate::common;
use common::*;

use serde_json::Value;
use starvla_data::lerobot::{LeRobotDataset, Version};
use starvla_data::sample::{SampleOptions, sample};
use starvla_data::stats::{dataset_stats, feature_stats};

fn reference(name: &str) -> Value {
    let text = std::fs::read_to_string(fixtures().join("ref").join(format!("{name}.json"))).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn f32s(v: &Value) -> Vec<f32> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()
}

fn check_items(name: &str, dir: &str, version: Version) {
    let ds = LeRobotDataset::open(fixtures().join(dir)).unwrap();
    assert_eq!(ds.meta.version, version);
    let r = reference(name);
    assert_eq!(ds.len() as u64, r["num_frames"].as_u64().unwrap());
    let chunk = r["chunk"].as_u64().unwrap() as usize;
    let opts = SampleOptions { action_horizon: chunk, include_state: true, robot_tag: "panda".into(), ..Default::default() };
    for item in r["items"].as_array().unwrap() {
        let i = item["index"].as_u64().unwrap() as usize;
        let fi = ds.frame_info(i).unwrap();
        assert_eq!(fi.episode_index, item["episode_index"].as_i64().unwrap(), "{name}[{i}] episode");
        assert_eq!(fi.frame_index, item["frame_index"].as_i64().unwrap(), "{name}[{i}] frame_index");
        assert_eq!(fi.timestamp as f32, item["timestamp"].as_f64().unwrap() as f32, "{name}[{i}] timestamp");
        let ex = sample(&ds, i, &opts).unwrap();
        assert_eq!(ex.instruction, item["task"].as_str().unwrap(), "{name}[{i}] task");
        assert_eq!(ex.robot_tag, "panda");
        // Numbers exact.
        assert_eq!(ex.state.as_ref().unwrap().as_slice(), f32s(&item["state"]).as_slice(), "{name}[{i}] state");
        let want: Vec<f32> = item["action"].as_array().unwrap().iter().flat_map(f32s).collect();
        let action = ex.action.as_ref().unwrap();
        assert_eq!(action.rows(), chunk);
        assert_eq!(action.as_slice(), want.as_slice(), "{name}[{i}] action chunk");
        // Stored delta actions: the padded rows (lerobot's action_is_pad) are zeros, the others the same.
        let delta = sample(&ds, i, &SampleOptions { delta_actions: true, ..opts.clone() }).unwrap();
        let pad: Vec<bool> = item["action_is_pad"].as_array().unwrap().iter().map(|b| b.as_bool().unwrap()).collect();
        let da = delta.action.unwrap();
        for (k, &p) in pad.iter().enumerate() {
            if p {
                assert!(da.row(k).iter().all(|&x| x == 0.0), "{name}[{i}] delta row {k} must be zero-padded");
            } else {
                assert_eq!(da.row(k), action.row(k));
            }
        }
        // Images within a mean abs diff of 2/255 (same file, another FFmpeg build and scaler).
        let cams = item["images"].as_object().unwrap();
        assert_eq!(ex.images.len(), cams.len());
        for (img, (cam, png)) in ex.images.iter().zip(cams) {
            let (w, h, want) = read_png(&fixtures().join("ref").join(png.as_str().unwrap()));
            assert_eq!((img.width(), img.height()), (w, h), "{name}[{i}] {cam} size");
            let d = mad(img.as_bytes(), &want);
            assert!(d <= 2.0, "{name}[{i}] {cam}: mean abs diff {d:.3} > 2");
        }
    }
}

#[test]
fn parquet_image_samples_equal_lerobot() {
    check_items("images", "images", Version::V3);
}

#[test]
fn v30_samples_equal_lerobot() {
    check_items("v30", "v30", Version::V3);
}

#[test]
fn v30_over_several_files_equals_lerobot() {
    check_items("v30_multi", "v30_multi", Version::V3);
}

#[test]
fn v21_samples_equal_lerobot() {
    check_items("v21", "v21", Version::V2);
}

fn close(a: f64, b: f64, rel: f64, abs: f64) -> bool {
    (a - b).abs() <= abs + rel * b.abs()
}

#[test]
fn v30_stats_match_lerobot_stats_json() {
    let ds = LeRobotDataset::open(fixtures().join("v30")).unwrap();
    let text = std::fs::read_to_string(fixtures().join("v30/meta/stats.json")).unwrap();
    let lr: Value = serde_json::from_str(&text).unwrap();
    let exact = &reference("v30")["exact_stats"];
    for key in ["action", "observation.state"] {
        let st = feature_stats(&ds, key).unwrap();
        let k = st.finish(None).unwrap();
        let want = |s: &str| -> Vec<f64> { lr[key][s].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect() };
        assert_eq!(st.count(), lr[key]["count"][0].as_u64().unwrap());
        // Exact as the f32 data (lerobot's json carries them through float64 arithmetic).
        let f32v = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<_>>();
        assert_eq!(f32v(&k.min), f32v(&want("min")), "{key} min");
        assert_eq!(f32v(&k.max), f32v(&want("max")), "{key} max");
        for (j, (a, b)) in k.mean.iter().zip(want("mean")).enumerate() {
            assert!(close(*a, b, 1e-6, 1e-7), "{key} mean[{j}] {a} vs {b}");
        }
        for (j, (a, b)) in k.std.iter().zip(want("std")).enumerate() {
            assert!(close(*a, b, 1e-5, 1e-7), "{key} std[{j}] {a} vs {b}");
        }
        // lerobot's aggregated quantiles are count-weighted means of per-episode histogram
        // quantiles, not quantiles of the data; ours are checked against numpy's exact ones.
        for (q, ours) in [("q01", &k.q01), ("q99", &k.q99)] {
            let ex: Vec<f64> = exact[key][q].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            for (j, (a, b)) in ours.iter().zip(&ex).enumerate() {
                assert!(close(*a, *b, 1e-3, 1e-12), "{key} {q}[{j}] {a} vs exact {b}");
            }
        }
    }
    let es = dataset_stats(&ds, &[6]).unwrap();
    assert_eq!(es.num_transitions, 43);
    assert_eq!(es.num_trajectories, 4);
    assert_eq!(es.action.mask.as_ref().unwrap(), &vec![true, true, true, true, true, true, false]);
}
