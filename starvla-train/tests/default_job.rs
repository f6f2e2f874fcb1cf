//! The default job (`starvla-train` with no arguments) end to end, shortened so that CI runs it:
//! the simulator's expert records demonstrations, the policy trains on them, the held-out action
//! error and the closed-loop success are reported (stdout, report.json, metrics.jsonl); a second
//! run reuses the recorded demonstrations and, with the same seed, trains the same way; a wrong
//! simulator task fails before anything is made.

use std::path::Path;
use std::process::{Command, Output};

fn starvla_train(dir: &Path, steps: &str, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_starvla-train"))
        .current_dir(dir)
        .env("STARVLA_DEMOS", "1")
        .env("STARVLA_MAX_STEPS", steps)
        .env_remove("STARVLA_EVAL_EPISODES")
        .args(["--heldout-demos", "1", "--trainer.sim_eval.episodes", "1", "--trainer.sim_eval.max_steps", "30", "--trainer.save_interval", "3"])
        .args(extra)
        .output()
        .expect("run starvla-train")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn default_job_runs_shortened_and_reuses_its_demonstrations() {
    let dir = tempfile::tempdir().unwrap();
    let out = starvla_train(dir.path(), "4", &[]);
    let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stderr.contains("running the embedded default job"), "{stderr}");
    assert!(stderr.contains("recording 1 expert demonstrations of button-press-topdown-v3"), "{stderr}");
    assert!(stdout.contains("held-out action MSE") && stdout.contains("closed-loop success"), "{stdout}");

    let data = dir.path().join("data/default-job");
    let mixtures: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(data.join("mixtures.json")).unwrap()).unwrap();
    assert_eq!(mixtures["default_job"], serde_json::json!([["button-press-topdown-v3_64px_1eps", 1.0, "sawyer"]]));
    assert!(data.join("button-press-topdown-v3_64px_heldout1/meta/info.json").is_file());

    let run = dir.path().join("runs/default-job");
    for f in [
        "config.yaml",
        "dataset_statistics.json",
        "metrics.jsonl",
        "training_curves.png",
        "report.json",
        "checkpoints/steps_3_model.safetensors",
        "checkpoints/steps_4_model.safetensors",
    ] {
        assert!(run.join(f).is_file(), "{f} missing");
    }
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["steps"], 4);
    assert_eq!(report["eval_heldout"], true);
    assert!(report["eval_action_mse"].as_f64().unwrap().is_finite());
    let closed = &report["closed_loop"];
    assert_eq!((closed["task"].as_str(), closed["episodes"].as_u64()), (Some("button-press-topdown-v3"), Some(1)));
    // The simulator's results: protocol (capped episode length) and the one episode.
    let results: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("sim_eval/steps_4/results.json")).unwrap()).unwrap();
    assert_eq!(results["protocol"]["horizon"], 30);
    assert_eq!(results["protocol"]["policy"]["kind"], "in-training");
    assert_eq!(results["protocol"]["seeds"], serde_json::json!([1000]));
    assert_eq!(results["successes"], closed["successes"]);
    // The rollout video of the final policy (`trainer.sim_eval.videos: 1`), named in the report.
    let video = run.join("sim_eval/steps_4/episode_000_seed1000.mp4");
    assert!(video.is_file() && std::fs::metadata(&video).unwrap().len() > 1000, "no rollout video");
    assert_eq!(closed["videos"][0].as_str().map(Path::new), Some(video.strip_prefix(dir.path()).unwrap()));
    assert!(stdout.contains("rollout video"), "{stdout}");
    // metrics.jsonl carries the closed-loop result at the evaluation step (the last one).
    let last = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap().lines().last().unwrap().to_string();
    let last: serde_json::Value = serde_json::from_str(&last).unwrap();
    assert_eq!((last["step"].as_u64(), last["closed_loop"]["episodes"].as_u64()), (Some(4), Some(1)));

    // A second run finds the demonstrations and records nothing; with the same `seed` it trains
    // the same way (same loss, gradient norm and held-out error).
    let out = starvla_train(dir.path(), "4", &["--run_id", "again"]);
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("reusing 1 demonstrations of button-press-topdown-v3") && !stderr.contains("recording"), "{stderr}");
    let again = dir.path().join("runs/again");
    let last_metrics = |run: &Path| -> serde_json::Value {
        serde_json::from_str(std::fs::read_to_string(run.join("metrics.jsonl")).unwrap().lines().last().unwrap()).unwrap()
    };
    let (first, second) = (last_metrics(&run), last_metrics(&again));
    for key in ["loss", "grad_norm", "eval_action_mse"] {
        assert_eq!(first[key], second[key], "{key}: the same seed and data trained differently");
    }

    // The same config from its file, on those demonstrations, asked to evaluate in a task whose
    // actions do not fit the data: an error before the run directory is made.
    let out = Command::new(env!("CARGO_BIN_EXE_starvla-train"))
        .current_dir(dir.path())
        .env_remove("STARVLA_DEMOS")
        .env_remove("STARVLA_EVAL_EPISODES")
        .env("STARVLA_MAX_STEPS", "1")
        .args(["--config", concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/default_job.yaml")])
        .args(["--trainer.sim_eval.task", "AlohaTransferCube-v0", "--run_id", "wrong"])
        .output()
        .unwrap();
    let stderr = text(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("trainer.sim_eval.task") && stderr.contains("14-D") && stderr.contains("`sawyer` has 4"), "{stderr}");
    assert!(!dir.path().join("runs/wrong").exists());
}

#[test]
fn an_unknown_simulator_task_fails_before_recording_or_training() {
    let dir = tempfile::tempdir().unwrap();
    let out = starvla_train(dir.path(), "2", &["--trainer.sim_eval.task", "drawer-slam-v3"]);
    let stderr = text(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("trainer.sim_eval.task") && stderr.contains("drawer-slam-v3") && stderr.contains("button-press-topdown-v3"), "{stderr}");
    assert!(!dir.path().join("data").exists() && !dir.path().join("runs").exists());
}
