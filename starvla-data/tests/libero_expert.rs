//! The LIBERO scripted expert (`examples/libero/libero_expert.py`) records one successful
//! episode of libero_object task 0 from a start that is not one of the official init states, as
//! a LeRobot v3.0 dataset shaped like LeRobot's LIBERO datasets; `starvla-data verify` must accept
//! it and its samples must carry the two cameras, the 8-D state, the 7-D action and the task.
//!
//! Python: `$STARVLA_LIBERO_PYTHON`, else `<workspace>/examples/libero/.venv/bin/python`
//! (`bash examples/libero/setup.sh` creates it). Without that venv the test prints why and skips;
//! a venv that exists but cannot import LIBERO fails.

use std::path::{Path, PathBuf};
use std::process::Command;

use starvla_data::lerobot::LeRobotDataset;
use starvla_data::sample::{SampleOptions, sample};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

#[path = "../../tests/support/libero_python.rs"]
mod libero_python_support;
use libero_python_support::libero_python;

#[test]
fn libero_expert_episode_is_a_verified_lerobot_dataset() {
    let Some(py) = libero_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let ds_dir = tmp.path().join("libero_object_expert");
    let summary = tmp.path().join("expert.json");
    let t0 = std::time::Instant::now();
    let out = Command::new(&py)
        .arg(root().join("examples/libero/libero_expert.py"))
        .args(["--task-suite", "libero_object", "--tasks", "0", "--episodes", "1", "--max-attempts", "3", "--camera-size", "64", "--record"])
        .arg(&ds_dir)
        .arg("--out")
        .arg(&summary)
        .env("MUJOCO_GL", "egl")
        .output()
        .unwrap();
    eprintln!("expert: {:.1} s", t0.elapsed().as_secs_f64());
    assert!(out.status.success(), "expert failed:\n{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["per_task"]["0"]["successes"].as_u64(), Some(1), "{s}");
    assert_eq!(s["from_official_init"], false);
    // Every attempt started from a seeded draw of the task's placement sampler, never an official init state.
    for a in s["attempts"].as_array().unwrap() {
        assert!(a.get("seed").is_some() && a.get("init_state_id").is_none(), "{a}");
    }

    let verify = Command::new(env!("CARGO_BIN_EXE_starvla-data")).arg("verify").arg(&ds_dir).output().unwrap();
    let text = String::from_utf8_lossy(&verify.stdout);
    assert!(verify.status.success(), "starvla-data verify:\n{text}\n{}", String::from_utf8_lossy(&verify.stderr));
    assert!(text.contains("1 episodes") && text.contains(" 0 problems"), "{text}");

    let ds = LeRobotDataset::open(&ds_dir).unwrap();
    assert_eq!(ds.episodes().len(), 1);
    let n = ds.len();
    assert!(n > 20 && n <= 280, "{n} frames");
    assert_eq!(s["attempts"].as_array().unwrap().iter().find(|a| a["success"] == true).unwrap()["steps"].as_u64(), Some(n as u64));
    let info: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(ds_dir.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["features"]["observation.state"]["shape"], serde_json::json!([8]));
    assert_eq!(info["features"]["action"]["shape"], serde_json::json!([7]));
    let opts = SampleOptions { action_horizon: 4, include_state: true, ..Default::default() };
    for i in [0, n / 2, n - 1] {
        let ex = sample(&ds, i, &opts).unwrap();
        assert_eq!(ex.instruction, "pick up the alphabet soup and place it in the basket");
        assert_eq!(ex.images.len(), 2, "agent view + wrist");
        for img in &ex.images {
            assert_eq!((img.width(), img.height()), (64, 64));
        }
        let state = ex.state.unwrap();
        assert_eq!(state.as_slice().len(), 8);
        let action = ex.action.unwrap();
        assert_eq!(action.as_slice().len(), 4 * 7);
        // Deltas within the controller's [-1, 1]; the gripper (default convention) 1 open, 0 closed.
        assert!(action.as_slice().iter().all(|v| (-1.0..=1.0).contains(v)), "{:?}", action.as_slice());
        assert!(action.as_slice().chunks(7).all(|a| a[6] == 0.0 || a[6] == 1.0));
    }
    assert_eq!(info["features"]["action"]["names"][6], "gripper_1_open_0_closed");
    // The expert starts open and closes the gripper on the object (the goal may hold before it lets go).
    let grips: Vec<f32> =
        (0..n).map(|i| sample(&ds, i, &SampleOptions { action_horizon: 1, ..Default::default() }).unwrap().action.unwrap().as_slice()[6]).collect();
    assert_eq!(grips[0], 1.0);
    assert!(grips.contains(&0.0), "the gripper never closes");
}
