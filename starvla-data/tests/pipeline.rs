//! Writer round trip, statistics merge and normalisation, mixtures, the loader, modality.json,
//! LLaVA data and the CLI.

use crate::common;
use common::written::{picture, write_demo};
use common::*;

use std::sync::Arc;

use starvla_core::RgbImage;
use starvla_core::config::VlaDataConfig;
use starvla_core::normalize::NormMode;
use starvla_core::statistics::DatasetStatistics;
use starvla_data::lerobot::LeRobotDataset;
use starvla_data::lerobot::writer::{LeRobotWriter, VideoCodec, WriterConfig};
use starvla_data::loader::{Loader, LoaderOptions};
use starvla_data::mixture::{Mixture, MixtureOptions, check_supported, load_registry, lookup, resolve};
use starvla_data::sample::{SampleOptions, sample};
use starvla_data::stats::{dataset_stats, normalizer_for, write_dataset_statistics};
use starvla_data::verify::verify;

fn vla_cfg(extra: serde_json::Value) -> VlaDataConfig {
    let mut v = serde_json::json!({"data_root_dir": "x", "data_mix": "m"});
    v.as_object_mut().unwrap().extend(extra.as_object().unwrap().clone());
    serde_json::from_value(v).unwrap()
}

#[test]
fn written_dataset_reads_back() {
    for codec in [VideoCodec::H264, VideoCodec::Av1, VideoCodec::Png] {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().join("demo");
        write_demo(&root, codec);
        let ds = LeRobotDataset::open(&root).unwrap();
        assert_eq!((ds.len(), ds.episodes().len()), (12, 2));
        let rep = verify(&ds);
        assert!(rep.problems.is_empty(), "{codec:?}: {:?}", rep.problems);
        let st: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(root.join("meta/stats.json")).unwrap()).unwrap();
        assert_eq!(st["action"]["count"][0], 12);
        assert_eq!(st["action"]["max"][0].as_f64().unwrap() as f32, 0.6);
        let top = &st["observation.images.top"];
        assert_eq!(top["count"][0], 12);
        assert_eq!(top["max"][2][0][0].as_f64().unwrap(), (128.0 + 6.0 * 3.0) / 255.0);
        assert_eq!(top["min"][1][0][0].as_f64().unwrap(), 0.0);
        let opts = SampleOptions { action_horizon: 3, include_state: true, ..Default::default() };
        let ex = sample(&ds, 9, &opts).unwrap(); // episode 1, frame 4 of 7
        assert_eq!(ex.instruction, "push");
        assert_eq!(ex.state.unwrap().as_slice(), &[1.0, 4.0, 0.5]);
        assert_eq!(ex.action.unwrap().as_slice(), &[0.4, -1.0, 0.5, -1.0, 0.6, -1.0]);
        for (img, want) in ex.images.iter().zip([picture(48, 32, 4), picture(64, 64, 4)]) {
            assert_eq!((img.width(), img.height()), (want.width(), want.height()));
            let d = mad(img.as_bytes(), want.as_bytes());
            if codec == VideoCodec::Png {
                assert_eq!(img.as_bytes(), want.as_bytes(), "PNG cameras are lossless");
            }
            assert!(d < 6.0, "{codec:?}: mean abs diff {d}");
        }
        let info: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(root.join("meta/info.json")).unwrap()).unwrap();
        let dtype = &info["features"]["observation.images.top"]["dtype"];
        assert_eq!(dtype, if codec == VideoCodec::Png { "image" } else { "video" });
        assert_eq!(root.join("videos").exists(), codec != VideoCodec::Png);
        assert_eq!(info["video_path"].is_null(), codec == VideoCodec::Png);
    }
}

#[test]
fn stats_merge_and_normalise_per_config() {
    let a = LeRobotDataset::open(fixtures().join("v30")).unwrap();
    let b = LeRobotDataset::open(fixtures().join("v21")).unwrap();
    let (sa, sb) = (dataset_stats(&a, &[6]).unwrap(), dataset_stats(&b, &[6]).unwrap());
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("dataset_statistics.json");
    let all = write_dataset_statistics(&[("panda".into(), sa.clone()), ("panda".into(), sb.clone())], &out).unwrap();
    let back = DatasetStatistics::load(&out).unwrap();
    assert_eq!(back, all);
    let m = &all.tags["panda"];
    assert_eq!(m.num_transitions, sa.num_transitions + sb.num_transitions);
    for j in 0..7 {
        assert_eq!(m.action.min[j], sa.action.min[j].min(sb.action.min[j]));
        assert_eq!(m.action.q99[j], sa.action.q99[j].max(sb.action.q99[j]));
    }
    // action q99 (gripper masked: passes through), state min_max.
    let norm = normalizer_for(m, &vla_cfg(serde_json::json!({"action_norm": "q99", "state_norm": "min_max"}))).unwrap();
    let opts = SampleOptions { action_horizon: 2, include_state: true, ..Default::default() };
    let raw = sample(&a, 3, &opts).unwrap();
    let ex = starvla_data::sample::sample_normalized(&a, 3, &opts, &norm).unwrap();
    let (ra, na) = (raw.action.unwrap(), ex.action.unwrap());
    for j in 0..6 {
        let want = 2.0 * (ra.get(0, j) as f64 - m.action.q01[j]) / (m.action.q99[j] - m.action.q01[j]) - 1.0;
        assert!((na.get(0, j) as f64 - want.clamp(-2.2, 2.2)).abs() < 1e-5);
    }
    assert_eq!(na.get(0, 6), ra.get(0, 6), "masked gripper dim unchanged");
    let (rs, ns) = (raw.state.unwrap(), ex.state.unwrap());
    let st = m.state.as_ref().unwrap();
    let want = 2.0 * (rs.get(0, 0) as f64 - st.min[0]) / (st.max[0] - st.min[0]) - 1.0;
    assert!((ns.get(0, 0) as f64 - want).abs() < 1e-5);
    // The defaults every user of the config shares (training, serving, evaluation).
    assert_eq!(vla_cfg(serde_json::json!({})).norm_modes(), (NormMode::Q99, NormMode::MinMax));
}

fn mixture_fixture() -> (tempfile::TempDir, Arc<Mixture>) {
    let tmp = tempfile::tempdir().unwrap();
    let reg = tmp.path().join("mixtures.json");
    std::fs::write(&reg, r#"{"both": [["v30", 1.0, "panda"], ["v21", 3.0, "panda"]]}"#).unwrap();
    let entries = lookup(&load_registry(&reg).unwrap(), "both").unwrap();
    assert!(lookup(&load_registry(&reg).unwrap(), "nope").unwrap_err().to_string().contains("both"));
    let o = MixtureOptions { action_horizon: 4, balance_dataset_weights: false, balance_trajectory_weights: true, stats: None, seed: 42 };
    let cfg = vla_cfg(serde_json::json!({"include_state": true, "obs_image_size": [24, 24]}));
    (tmp, Arc::new(Mixture::open(&fixtures(), &entries, &cfg, &o).unwrap()))
}

#[test]
fn mixture_is_deterministic_and_weighted() {
    let (_t, mix) = mixture_fixture();
    // Weights 1:3 (unbalanced): epoch = max(43 / 0.25, 31 / 0.75).
    assert_eq!(mix.len(), 172);
    let a = mix.get(0, 17).unwrap();
    assert_eq!(a, mix.get(0, 17).unwrap());
    assert_eq!(a.images[0].width(), 24);
    assert_eq!(a.robot_tag, "panda");
    assert!(mix.statistics.tags.contains_key("panda"));
    let draws: Vec<usize> = (0..2000).map(|i| mix.draw(0, i, 0).0).collect();
    let share = draws.iter().filter(|&&d| d == 1).count() as f64 / 2000.0;
    assert!((share - 0.75).abs() < 0.05, "v21 weighted 3:1, got {share}");
    assert_eq!(resolve("libero_all", None).unwrap().len(), 4);
    let err = starvla_data::mixture::vla_mixture(&vla_cfg(serde_json::json!({"data_mix": "libero_10"})), 8, 0).unwrap_err().to_string();
    assert!(err.contains("libero_10_no_noops_1.0.0_lerobot"), "names the missing dataset dir: {err}");
    // An unknown name says where mixtures are defined, with and without a mixtures.json.
    let err = starvla_data::mixture::vla_mixture(&vla_cfg(serde_json::json!({"data_mix": "mine"})), 8, 0).unwrap_err().to_string();
    assert!(err.contains("`mine`") && err.contains("x/mixtures.json does not exist") && err.contains("libero_all"), "{err}");
    let root = _t.path().to_str().unwrap();
    let err = starvla_data::mixture::vla_mixture(&vla_cfg(serde_json::json!({"data_root_dir": root, "data_mix": "mine"})), 8, 0).unwrap_err().to_string();
    assert!(err.contains("mixtures.json and StarVLA's built-in") && err.contains("both"), "{err}");
    assert_eq!(resolve("both", Some(&_t.path().join("mixtures.json"))).unwrap()[1].weight, 3.0);
    let err = check_supported(&vla_cfg(serde_json::json!({"dataset_py": "umi_datasets"}))).unwrap_err().to_string();
    assert!(err.contains("datasets.vla_data.dataset_py"), "{err}");
    let v = vla_cfg(serde_json::json!({"lerobot_version": "v2.1"}));
    let entries = resolve("both", Some(&_t.path().join("mixtures.json"))).unwrap();
    let err = Mixture::open(&fixtures(), &entries, &v, &MixtureOptions::from_config(&v, 4, 0)).unwrap_err().to_string();
    assert!(err.contains("lerobot_version") && err.contains("v3.0"), "{err}");
    let lo = LoaderOptions::from_config(&vla_cfg(serde_json::json!({"per_device_batch_size": 8, "num_workers": 3})), 2);
    assert_eq!((lo.batch_size, lo.workers, lo.queue_batches, lo.epoch), (8, 3, 6, 2));
    let other_epoch: Vec<usize> = (0..50).map(|i| mix.draw(1, i, 0).1).collect();
    let this_epoch: Vec<usize> = (0..50).map(|i| mix.draw(0, i, 0).1).collect();
    assert_ne!(other_epoch, this_epoch);
}

#[test]
fn embodiments_of_different_dims_are_padded_with_a_mask() {
    let entries = vec![
        starvla_data::mixture::MixtureEntry { dataset: "v30".into(), weight: 1.0, robot_type: "panda".into() },
        starvla_data::mixture::MixtureEntry { dataset: "written".into(), weight: 1.0, robot_type: "sim_arm".into() },
    ];
    let cfg = vla_cfg(serde_json::json!({"include_state": true, "obs_image_size": [16, 16]}));
    let mix = Mixture::open(&fixtures(), &entries, &cfg, &MixtureOptions::from_config(&cfg, 4, 1)).unwrap();
    assert_eq!(mix.statistics.tags.len(), 2);
    let mut seen = [false; 2];
    for i in 0..40 {
        let (d, _) = mix.draw(0, i, 0);
        let ex = mix.get(0, i).unwrap();
        assert_eq!(ex.action.as_ref().unwrap().shape(), [4, 7]);
        assert_eq!(ex.state.as_ref().unwrap().shape(), [1, 8]);
        let mask = ex.action_mask.clone().unwrap();
        if d == 1 {
            assert_eq!(ex.robot_tag, "sim_arm");
            assert_eq!(mask, vec![true, true, false, false, false, false, false]);
            assert!(ex.action.as_ref().unwrap().row(0)[2..].iter().all(|&x| x == 0.0));
        } else {
            assert!(mask.iter().all(|&m| m));
        }
        seen[d] = true;
        ex.validate(i as usize).unwrap();
    }
    assert_eq!(seen, [true, true]);
}

#[test]
fn loader_order_does_not_depend_on_workers() {
    let (_t, mix) = mixture_fixture();
    let run = |workers| -> Vec<Vec<starvla_core::Example>> {
        let o = LoaderOptions { batch_size: 3, workers, queue_batches: 2, epoch: 0, max_batches: Some(5), start_batch: 0 };
        Loader::new(mix.clone(), o).map(|b| b.unwrap()).collect()
    };
    let one = run(1);
    assert_eq!(one.len(), 5);
    assert_eq!(one, run(3));
    assert_eq!(one[1][2], mix.get(0, 5).unwrap());
    // Starting mid-epoch (a resumed run) yields the remaining batches, identical.
    let o = LoaderOptions { batch_size: 3, workers: 2, queue_batches: 2, epoch: 0, max_batches: Some(5), start_batch: 2 };
    let rest: Vec<_> = Loader::new(mix.clone(), o).map(|b| b.unwrap()).collect();
    assert_eq!(rest, one[2..].to_vec());
    // Dropping a loader early stops its workers.
    let mut l = Loader::new(mix.clone(), LoaderOptions { batch_size: 2, workers: 2, queue_batches: 1, epoch: 0, max_batches: None, start_batch: 0 });
    l.next().unwrap().unwrap();
    drop(l);
}

#[test]
fn modality_json_picks_slices_and_cameras() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("v30");
    copy_dir(&fixtures().join("v30"), &root);
    std::fs::write(
        root.join("meta/modality.json"),
        r#"{"state": {"xyz": {"start": 0, "end": 3}, "grip": {"start": 6, "end": 8}},
            "action": {"xyz": {"start": 0, "end": 3, "absolute": false}, "gripper": {"start": 6, "end": 7}},
            "video": {"wrist": {"original_key": "observation.images.wrist"}},
            "annotation": {"human.task_description": {"original_key": "task_index"}}}"#,
    )
    .unwrap();
    let ds = LeRobotDataset::open(&root).unwrap();
    let plain = LeRobotDataset::open(fixtures().join("v30")).unwrap();
    let opts = SampleOptions { action_horizon: 2, include_state: true, ..Default::default() };
    let (m, p) = (sample(&ds, 7, &opts).unwrap(), sample(&plain, 7, &opts).unwrap());
    let ps = p.state.unwrap();
    assert_eq!(m.state.unwrap().as_slice(), &[ps.get(0, 0), ps.get(0, 1), ps.get(0, 2), ps.get(0, 6), ps.get(0, 7)]);
    assert_eq!(m.action.unwrap().shape(), [2, 4]);
    // Frame 11 is the last of episode 0: row 1 is padding; xyz is delta (zeros), gripper absolute.
    let a = sample(&ds, 11, &opts).unwrap().action.unwrap();
    let pa = sample(&plain, 11, &opts).unwrap().action.unwrap();
    assert_eq!(a.row(0), &[pa.get(0, 0), pa.get(0, 1), pa.get(0, 2), pa.get(0, 6)]);
    assert_eq!(a.row(1), &[0.0, 0.0, 0.0, pa.get(0, 6)]);
    assert_eq!(m.images.len(), 1);
    assert_eq!(m.images[0], p.images[1]);
    assert_eq!(ds.keys.instruction_key, "task_index");
    // An annotation column naming another integer feature is used for the instruction.
    let text =
        std::fs::read_to_string(root.join("meta/modality.json")).unwrap().replace(r#"{"original_key": "task_index"}"#, r#"{"original_key": "episode_index"}"#);
    std::fs::write(root.join("meta/modality.json"), text).unwrap();
    let ds = LeRobotDataset::open(&root).unwrap();
    assert_eq!(ds.keys.instruction_key, "episode_index");
    // Frame 13 is in episode 1, so the instruction is task 1 whatever its task_index.
    assert_eq!(ds.frame_info(13).unwrap().task, "open the drawer");
    let err = ds.frame_info(40).unwrap_err().to_string();
    assert!(err.contains("episode 3") && err.contains("3 is not in the tasks table"), "{err}");
}

#[test]
fn resize_equals_pillow() {
    use starvla_data::resize::{Filter, resize};
    let (w, h, src) = read_png(&fixtures().join("video/resize_src.png"));
    let src = RgbImage::new(w, h, src).unwrap();
    for (tw, th) in [(224, 224), (20, 30), (64, 17)] {
        let (_, _, want) = read_png(&fixtures().join(format!("video/resize_{tw}x{th}.png")));
        let got = resize(&src, tw, th, Filter::Bicubic);
        assert_eq!((got.width(), got.height()), (tw, th));
        let worst = got.as_bytes().iter().zip(&want).map(|(a, b)| (*a as i32 - *b as i32).abs()).max().unwrap();
        assert_eq!(worst, 0, "{tw}x{th}: differs from Pillow by up to {worst}");
    }
    let flat = RgbImage::filled(64, 48, [10, 200, 30]);
    assert!(resize(&flat, 224, 224, Filter::Bilinear).as_bytes().chunks(3).all(|p| p == [10, 200, 30]));
}

#[test]
fn llava_json_masks_all_but_assistant_spans() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("data.json");
    std::fs::write(
        &path,
        r#"[{"image": "a.jpg", "conversations": [
              {"from": "human", "value": "<image>\nWhat is this?"}, {"from": "gpt", "value": "A cube."},
              {"from": "human", "value": "Colour?"}, {"from": "gpt", "value": "Red."}]},
            {"images": ["b.jpg"], "conversations": [{"from": "human", "value": "no placeholder"}, {"from": "gpt", "value": "x"}]}]"#,
    )
    .unwrap();
    let err = starvla_data::vlm::load_llava_json(&path, tmp.path(), None).unwrap_err().to_string();
    assert!(err.contains("record 1") && err.contains("placeholders"), "{err}");
    std::fs::write(
        &path,
        r#"[{"image": "a.jpg", "conversations": [{"from": "human", "value": "<image>\nWhat is this?"}, {"from": "gpt", "value": "A cube."}]}]"#,
    )
    .unwrap();
    let s = starvla_data::vlm::load_llava_json(&path, tmp.path(), Some("You are a helpful assistant.")).unwrap().remove(0);
    let err = s.load_images().unwrap_err().to_string();
    assert!(err.contains("a.jpg"), "{err}");
    std::fs::copy(fixtures().join("video/frame.jpg"), tmp.path().join("a.jpg")).unwrap();
    assert_eq!(s.load_images().unwrap()[0].width(), 52);
    assert_eq!(s.images, vec![tmp.path().join("a.jpg")]);
    let text = s.text();
    assert_eq!(
        text,
        "<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n<|im_start|>user\n<|vision_start|><|image_pad|><|vision_end|>\nWhat is this?<|im_end|>\n<|im_start|>assistant\nA cube.<|im_end|>\n"
    );
    let vcfg: starvla_core::config::VlmDataConfig = serde_json::from_value(serde_json::json!({
        "dataformat": "llava_json", "dataset_use": "data", "data_root_dir": tmp.path().display().to_string()}))
    .unwrap();
    assert_eq!(starvla_data::vlm::vlm_samples(&vcfg, Some("You are a helpful assistant.")).unwrap()[0], s);
    let spans = s.loss_spans();
    assert_eq!(spans.len(), 1);
    assert_eq!(&text[spans[0].clone()], "A cube.<|im_end|>\n");
    let ids: Vec<Vec<u32>> = s.segments.iter().enumerate().map(|(i, _)| vec![i as u32, 100 + i as u32]).collect();
    let (_, labels) = s.labels(&ids).unwrap();
    assert_eq!(labels, vec![-100, -100, -100, -100, -100, -100, 3, 103]);
}

#[test]
fn cli_info_stats_verify_sample() {
    let dir = fixtures().join("v30").display().to_string();
    let run = |args: &[&str]| -> (i32, String) {
        let argv: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        let mut out = Vec::new();
        let code = starvla_data::cli::run(&argv, &mut out).unwrap();
        (code, String::from_utf8(out).unwrap())
    };
    let (code, out) = run(&["info", &dir]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!((v["version"].as_str().unwrap(), v["fps"].as_f64().unwrap()), ("v3.0", 10.0));
    assert_eq!((v["episodes"].as_u64().unwrap(), v["frames"].as_u64().unwrap()), (4, 43));
    assert!(v["features"]["action"]["shape"][0] == 7);
    let (code, out) = run(&["stats", &dir, "--binary-dims", "6"]);
    assert_eq!(code, 0);
    let s = DatasetStatistics::from_json_str(&out, "stdout").unwrap();
    assert!(!s.tags["panda"].action.mask.as_ref().unwrap()[6]);
    let v21 = fixtures().join("v21").display().to_string();
    let tmp0 = tempfile::tempdir().unwrap();
    let out_file = tmp0.path().join("dataset_statistics.json");
    let (code, _) = run(&["stats", &dir, &v21, "--out", out_file.to_str().unwrap()]);
    assert_eq!(code, 0);
    let merged = DatasetStatistics::load(&out_file).unwrap();
    assert_eq!(merged.tags["panda"].num_trajectories, 7, "both datasets (robot_type panda) merged");
    let (code, out) = run(&["verify", &dir]);
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("0 problems"));
    let tmp = tempfile::tempdir().unwrap();
    let od = tmp.path().join("s");
    let (code, _) = run(&["sample", &dir, "--index", "11", "--out-dir", od.to_str().unwrap(), "--horizon", "3"]);
    assert_eq!(code, 0);
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(od.join("sample.json")).unwrap()).unwrap();
    assert_eq!(j["instruction"], "pick up the red block");
    assert_eq!(j["action"].as_array().unwrap().len(), 3);
    assert!(od.join("observation.images.front.png").exists() && od.join("observation.images.wrist.png").exists());
    let (code, _) = run(&["bogus"]);
    assert_eq!(code, 2);
}

/// The dataset `fixtures/lerobot/written` is what this writer produced (regenerate with
/// `cargo run -p starvla-data --example write_fixtures`, then
/// `python fixtures/lerobot/make_fixtures.py --written`); `ref/written.json` is lerobot
/// 0.6.1's `LeRobotDataset[i]` of it.
/// `written_png` is the same recording with PNG cameras, read back by lerobot bit for bit.
#[test]
fn lerobot_reads_what_we_write() {
    for (name, tolerance) in [("written", 2.0), ("written_png", 0.0)] {
        lerobot_reads(name, tolerance);
    }
}

fn lerobot_reads(name: &str, tolerance: f64) {
    let root = fixtures().join(name);
    let text = std::fs::read_to_string(fixtures().join(format!("ref/{name}.json"))).unwrap();
    let r: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(r["num_frames"], 12);
    let ds = LeRobotDataset::open(&root).unwrap();
    let opts = SampleOptions { action_horizon: r["chunk"].as_u64().unwrap() as usize, include_state: true, ..Default::default() };
    for item in r["items"].as_array().unwrap() {
        let i = item["index"].as_u64().unwrap() as usize;
        let (ep, t) = (item["episode_index"].as_u64().unwrap() as usize, item["frame_index"].as_u64().unwrap() as usize);
        assert_eq!(item["task"], if ep == 0 { "reach" } else { "push" });
        let f = |v: &serde_json::Value| -> Vec<f32> { v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect() };
        assert_eq!(f(&item["state"]), vec![ep as f32, t as f32, 0.5]);
        let ex = sample(&ds, i, &opts).unwrap();
        let want: Vec<f32> = item["action"].as_array().unwrap().iter().flat_map(f).collect();
        assert_eq!(ex.action.unwrap().as_slice(), want.as_slice());
        for (img, (cam, png)) in ex.images.iter().zip(item["images"].as_object().unwrap()) {
            let (w, h, buf) = read_png(&fixtures().join("ref").join(png.as_str().unwrap()));
            assert_eq!((img.width(), img.height()), (w, h), "{cam}");
            let d = mad(img.as_bytes(), &buf);
            assert!(d <= tolerance, "{name}: {cam}[{i}]: {d}");
        }
    }
}

#[test]
fn failed_reads_are_retried_and_counted() {
    let tmp = tempfile::tempdir().unwrap();
    copy_dir(&fixtures().join("v21"), &tmp.path().join("v21"));
    // Episode 1 (13 of 31 frames) loses its wrist video: draws landing there fail and are retried.
    std::fs::remove_file(tmp.path().join("v21/videos/chunk-000/observation.images.wrist/episode_000001.mp4")).unwrap();
    let entries = vec![starvla_data::mixture::MixtureEntry { dataset: "v21".into(), weight: 1.0, robot_type: "panda".into() }];
    let cfg = vla_cfg(serde_json::json!({}));
    let mix = Mixture::open(tmp.path(), &entries, &cfg, &MixtureOptions::from_config(&cfg, 2, 3)).unwrap();
    for i in 0..30 {
        let ex = mix.get(0, i).unwrap();
        assert_eq!(ex.images.len(), 2);
        assert_eq!((ex.images[1].width(), ex.images[1].height()), (224, 224), "StarVLA's default size");
    }
    assert!(mix.failures() > 0, "some of 30 draws must have hit episode 1");
}

#[test]
fn v20_layout_reads_like_v21() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("v20");
    copy_dir(&fixtures().join("v21"), &root);
    // v2.0: same files, a single meta/stats.json instead of episodes_stats.jsonl.
    std::fs::remove_file(root.join("meta/episodes_stats.jsonl")).unwrap();
    std::fs::write(root.join("meta/stats.json"), "{}").unwrap();
    let info = root.join("meta/info.json");
    let text = std::fs::read_to_string(&info).unwrap().replace("\"v2.1\"", "\"v2.0\"");
    std::fs::write(&info, text).unwrap();
    let (a, b) = (LeRobotDataset::open(&root).unwrap(), LeRobotDataset::open(fixtures().join("v21")).unwrap());
    assert_eq!(a.meta.info.codebase_version, "v2.0");
    let opts = SampleOptions { action_horizon: 3, include_state: true, ..Default::default() };
    for i in [0, 12, 30] {
        assert_eq!(sample(&a, i, &opts).unwrap(), sample(&b, i, &opts).unwrap());
    }
}

#[test]
fn delete_pause_frame_draws_only_moving_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("pauses");
    let cfg = WriterConfig {
        fps: 10,
        robot_type: None,
        cameras: vec![("observation.images.top".into(), 16, 16)],
        state_dim: None,
        action_dim: 4,
        codec: VideoCodec::H264,
        crf: 30,
    };
    let mut w = LeRobotWriter::create(&root, cfg).unwrap();
    // x, y, z, gripper: frames 0-2 still, 3 moves, 4 still, 5 gripper toggles, 6-7 still.
    let actions = [
        [0.0, 0.0, 0.0, 0.0],
        [1e-4, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0],
        [0.0, 0.01, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [0.0, 0.0, 0.0, 1.0],
        [0.0, 0.0, -4e-4, 1.0],
    ];
    for a in &actions {
        w.add_frame(&[picture(16, 16, 0)], None, a, "wait").unwrap();
    }
    w.save_episode().unwrap();
    w.finalize().unwrap();
    std::fs::write(
        root.join("meta/modality.json"),
        r#"{"action": {"x": {"start": 0, "end": 1}, "y": {"start": 1, "end": 2}, "z": {"start": 2, "end": 3},
                       "gripper": {"start": 3, "end": 4}}}"#,
    )
    .unwrap();
    let ds = LeRobotDataset::open(&root).unwrap();
    assert_eq!(ds.moving_frames(starvla_data::mixture::PAUSE_EPSILON).unwrap(), vec![3, 5]);
    let entries = vec![starvla_data::mixture::MixtureEntry { dataset: "pauses".into(), weight: 1.0, robot_type: "r".into() }];
    let c = vla_cfg(serde_json::json!({"delete_pause_frame": true}));
    let mix = Mixture::open(tmp.path(), &entries, &c, &MixtureOptions::from_config(&c, 2, 0)).unwrap();
    assert_eq!(mix.len(), 2);
    let mut frames: Vec<usize> = (0..50).map(|i| mix.draw(0, i, 0).1).collect();
    frames.sort();
    frames.dedup();
    assert_eq!(frames, vec![3, 5]);
}

#[test]
fn action_modes_convert_like_starvla() {
    use starvla_data::sample::{ActionMode, action_chunk};
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("v30");
    copy_dir(&fixtures().join("v30"), &root);
    std::fs::write(
        root.join("meta/modality.json"),
        r#"{"state": {"xyz": {"start": 0, "end": 3}, "joints": {"start": 3, "end": 6}},
            "action": {"xyz": {"start": 0, "end": 3}, "rot": {"start": 3, "end": 6}, "gripper": {"start": 6, "end": 7}}}"#,
    )
    .unwrap();
    let ds = LeRobotDataset::open(&root).unwrap();
    let abs = SampleOptions { action_horizon: 4, include_state: true, ..Default::default() };
    let i = 10; // frame 10 of episode 0 (12 frames): rows 2, 3 are padding
    let a = action_chunk(&ds, i, &abs).unwrap();
    let s0 = ds.state(i).unwrap().unwrap();
    let rel = action_chunk(&ds, i, &SampleOptions { action_mode: ActionMode::Rel, ..abs.clone() }).unwrap();
    let delta = action_chunk(&ds, i, &SampleOptions { action_mode: ActionMode::Delta, ..abs.clone() }).unwrap();
    for k in 0..4 {
        for j in 0..7 {
            let (r, d) = (rel.get(k, j), delta.get(k, j));
            if j < 3 {
                assert_eq!(r, a.get(k, j) - s0.get(0, j));
                let prev = if k == 0 { s0.get(0, j) } else { a.get(k - 1, j) };
                assert_eq!(d, a.get(k, j) - prev);
            } else {
                // rot and gripper have no state partner of the same name: unchanged (as StarVLA).
                assert_eq!((r, d), (a.get(k, j), a.get(k, j)));
            }
        }
    }
    assert!(delta.row(3)[..3].iter().all(|&x| x == 0.0), "delta past the end is zero");
    // rot mapped onto the `joints` state.
    let mut map = std::collections::BTreeMap::new();
    map.insert("action.rot".to_string(), "state.joints".to_string());
    let o = SampleOptions { action_mode: ActionMode::Rel, action_mode_state_map: map, ..abs.clone() };
    let m = action_chunk(&ds, i, &o).unwrap();
    assert_eq!(m.get(1, 4), a.get(1, 4) - s0.get(0, 4));
    // Explicit keys without a partner, and datasets without slices, are errors naming the key.
    let o = SampleOptions { action_mode: ActionMode::Rel, action_mode_apply_keys: Some(vec!["gripper".into()]), ..abs.clone() };
    let err = action_chunk(&ds, i, &o).unwrap_err().to_string();
    assert!(err.contains("action_mode_state_map") && err.contains("gripper"), "{err}");
    let plain = LeRobotDataset::open(fixtures().join("v30")).unwrap();
    let err = action_chunk(&plain, i, &SampleOptions { action_mode: ActionMode::Delta, ..abs.clone() }).unwrap_err().to_string();
    assert!(err.contains("datasets.vla_data.action_mode"), "{err}");
    // Statistics follow the converted actions.
    let st = starvla_data::stats::dataset_stats_for(&ds, &SampleOptions { action_mode: ActionMode::Rel, ..abs.clone() }, &[]).unwrap();
    let raw = dataset_stats(&ds, &[]).unwrap();
    assert_ne!(st.action.mean[0], raw.action.mean[0]);
    assert_eq!(st.num_transitions, raw.num_transitions);
}

#[test]
fn wrist_cameras_come_last_as_in_starvla() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("v30");
    copy_dir(&fixtures().join("v30"), &root);
    std::fs::write(
        root.join("meta/modality.json"),
        r#"{"action": {"all": {"start": 0, "end": 7}},
            "video": {"wrist": {"original_key": "observation.images.wrist"}, "front": {"original_key": "observation.images.front"}}}"#,
    )
    .unwrap();
    let ds = LeRobotDataset::open(&root).unwrap();
    assert_eq!(ds.keys.cameras, vec!["observation.images.front", "observation.images.wrist"]);
}
