//! Broken datasets give errors (and `verify` problems) naming the file and the episode.

use crate::common;
use common::*;

use std::path::{Path, PathBuf};

use starvla_data::lerobot::LeRobotDataset;
use starvla_data::sample::{SampleOptions, sample};
use starvla_data::verify::verify;

fn copy_of(name: &str) -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join(name);
    copy_dir(&fixtures().join(name), &root);
    (tmp, root)
}

fn opts() -> SampleOptions {
    SampleOptions { action_horizon: 4, include_state: true, ..Default::default() }
}

fn truncate(path: &Path) {
    let bytes = std::fs::read(path).unwrap();
    std::fs::write(path, &bytes[..bytes.len() / 2]).unwrap();
}

#[track_caller]
fn assert_names(msg: &str, file: &str, episode: i64) {
    assert!(msg.contains(file), "error should name {file}: {msg}");
    assert!(msg.contains(&format!("episode {episode}")), "error should name episode {episode}: {msg}");
}

#[test]
fn clean_fixtures_verify_without_problems() {
    for name in ["v30", "v21", "v30_multi"] {
        let ds = LeRobotDataset::open(fixtures().join(name)).unwrap();
        let rep = verify(&ds);
        assert!(rep.problems.is_empty(), "{name}: {:?}", rep.problems);
        assert_eq!(rep.decoded_frames, 2 * ds.len(), "{name}: every frame of both cameras decoded");
    }
    let ds = LeRobotDataset::open(fixtures().join("images")).unwrap();
    let rep = verify(&ds);
    assert!(rep.problems.is_empty(), "images: {:?}", rep.problems);
    assert_eq!(rep.decoded_frames, ds.len());
}

#[test]
fn truncated_parquet_names_file_and_episode() {
    let (_t, root) = copy_of("v30");
    let file = root.join("data/chunk-000/file-000.parquet");
    truncate(&file);
    let ds = LeRobotDataset::open(&root).unwrap();
    let err = sample(&ds, 13, &opts()).unwrap_err().to_string();
    assert_names(&err, "data/chunk-000/file-000.parquet", 1);
    let rep = verify(&ds);
    assert_eq!(rep.problems.len(), 4, "one problem per episode of the file: {:?}", rep.problems);
    assert_eq!(rep.problems[2].episode, Some(2));
}

#[test]
fn broken_mp4_names_file_and_episode() {
    let (_t, root) = copy_of("v30");
    let file = root.join("videos/observation.images.wrist/chunk-000/file-000.mp4");
    truncate(&file);
    let ds = LeRobotDataset::open(&root).unwrap();
    let err = sample(&ds, 25, &opts()).unwrap_err().to_string();
    assert_names(&err, "observation.images.wrist/chunk-000/file-000.mp4", 2);
    let rep = verify(&ds);
    assert!(!rep.problems.is_empty());
    assert!(rep.problems.iter().all(|p| p.file.ends_with("observation.images.wrist/chunk-000/file-000.mp4")), "{:?}", rep.problems);
}

#[test]
fn garbage_inside_mp4_is_reported() {
    let (_t, root) = copy_of("v21");
    let file = root.join("videos/chunk-000/observation.images.front/episode_000001.mp4");
    let mut bytes = std::fs::read(&file).unwrap();
    let n = bytes.len();
    for b in &mut bytes[n / 4..n] {
        *b = 0x5a;
    }
    std::fs::write(&file, bytes).unwrap();
    let ds = LeRobotDataset::open(&root).unwrap();
    let rep = verify(&ds);
    assert!(rep.problems.iter().any(|p| p.file.ends_with("episode_000001.mp4") && p.episode == Some(1)), "{:?}", rep.problems);
}

#[test]
fn listed_but_missing_episode_names_file_and_episode() {
    let (_t, root) = copy_of("v21");
    std::fs::remove_file(root.join("data/chunk-000/episode_000001.parquet")).unwrap();
    let ds = LeRobotDataset::open(&root).unwrap();
    sample(&ds, 0, &opts()).unwrap();
    let err = sample(&ds, 12, &opts()).unwrap_err().to_string();
    assert_names(&err, "data/chunk-000/episode_000001.parquet", 1);
    let rep = verify(&ds);
    assert_eq!(rep.problems.len(), 1, "{:?}", rep.problems);
    assert!(rep.problems[0].message.contains("missing"), "{:?}", rep.problems);
}

#[test]
fn missing_video_names_file_and_episode() {
    let (_t, root) = copy_of("v21");
    std::fs::remove_file(root.join("videos/chunk-000/observation.images.wrist/episode_000002.mp4")).unwrap();
    let ds = LeRobotDataset::open(&root).unwrap();
    let err = sample(&ds, 25, &opts()).unwrap_err().to_string();
    assert_names(&err, "observation.images.wrist/episode_000002.mp4", 2);
}

#[test]
fn wrong_feature_shape_names_file_and_episode() {
    let (_t, root) = copy_of("v30");
    let info = root.join("meta/info.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&info).unwrap()).unwrap();
    v["features"]["action"]["shape"] = serde_json::json!([6]);
    std::fs::write(&info, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    v["total_frames"] = serde_json::json!(44);
    std::fs::write(&info, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    let ds = LeRobotDataset::open(&root).unwrap();
    let rep = verify(&ds);
    assert!(rep.problems.iter().any(|p| p.file.ends_with("info.json") && p.message.contains("total_frames is 44")), "{:?}", rep.problems);
    let err = sample(&ds, 22, &opts()).unwrap_err().to_string();
    assert_names(&err, "data/chunk-000/file-000.parquet", 2);
    assert!(err.contains("`action`") && err.contains("7 values"), "{err}");
}

#[test]
fn wrong_image_shape_names_file_and_episode() {
    let (_t, root) = copy_of("v30");
    let info = root.join("meta/info.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&info).unwrap()).unwrap();
    v["features"]["observation.images.front"]["shape"] = serde_json::json!([64, 48, 3]);
    std::fs::write(&info, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    let ds = LeRobotDataset::open(&root).unwrap();
    let err = sample(&ds, 3, &opts()).unwrap_err().to_string();
    assert_names(&err, "observation.images.front/chunk-000/file-000.mp4", 0);
    let rep = verify(&ds);
    assert_eq!(rep.problems.len(), 4, "one per episode: {:?}", rep.problems);
    assert!(rep.problems[0].message.contains("48x64 (HxW), meta/info.json says 64x48"), "{:?}", rep.problems[0]);
}

#[test]
fn non_finite_values_name_file_episode_and_frame() {
    use std::sync::Arc;
    let (_t, root) = copy_of("v21");
    let file = root.join("data/chunk-000/episode_000002.parquet");
    // Rewrite episode 2 with a NaN in action[3] of frame 4.
    let t = starvla_data::lerobot::table::Table::read(&file, None).unwrap();
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&file).unwrap()).unwrap().build().unwrap();
    let batch = reader.into_iter().next().unwrap().unwrap();
    let schema = batch.schema();
    let mut cols = batch.columns().to_vec();
    let ai = schema.index_of("action").unwrap();
    let starvla_data::lerobot::table::Column::Num { values, .. } = &t.columns["action"] else { panic!() };
    let mut v: Vec<f32> = values.iter().map(|&x| x as f32).collect();
    v[4 * 7 + 3] = f32::NAN;
    let field = match schema.field(ai).data_type() {
        arrow_schema::DataType::FixedSizeList(f, _) => f.clone(),
        _ => panic!(),
    };
    cols[ai] = Arc::new(arrow_array::FixedSizeListArray::new(field, 7, Arc::new(arrow_array::Float32Array::from(v)), None));
    let batch = arrow_array::RecordBatch::try_new(schema.clone(), cols).unwrap();
    let mut w = parquet::arrow::ArrowWriter::try_new(std::fs::File::create(&file).unwrap(), schema, None).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
    let ds = LeRobotDataset::open(&root).unwrap();
    let err = starvla_data::stats::dataset_stats(&ds, &[]).unwrap_err().to_string();
    assert_names(&err, "episode_000002.parquet", 2);
    assert!(err.contains("frame 4") && err.contains("`action`[3]") && err.contains("NaN"), "{err}");
}
