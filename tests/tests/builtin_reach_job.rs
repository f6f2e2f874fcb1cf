//! The whole path on the built-in reach job, shortened: embedded YAML -> framework from the registry ->
//! training -> StarVLA run directory -> reload the checkpoint and reproduce the predictions.

use burn::backend::{Autodiff, NdArray};
use starvla_core::Framework;
use starvla_core::checkpoint::{RunDir, resolve_weights};
use starvla_core::config::{Override, TrainConfig};
use starvla_core::statistics::DatasetStatistics;
use starvla_core::tensor_io::{LoadOptions, TensorSource, load_module};
use starvla_models::frameworks::build;
use starvla_train::builtin_reach::{BUILTIN_CONFIG, ROBOT_TAG, reach_example, run_builtin};
use starvla_train::trainer::TrainOptions;

#[test]
#[ignore = "slow learning test: cargo test --release --workspace -- --ignored (CI's slow-test step)"]
fn builtin_reach_job_runs_end_to_end_and_its_checkpoint_reloads() {
    let tmp = tempfile::tempdir().unwrap();
    let steps = std::env::var("STARVLA_TEST_BUILTIN_STEPS").unwrap_or_else(|_| "150".into());
    let ov = |k: &str, v: &str| Override { key: k.into(), value: v.into() };
    let cfg = TrainConfig::from_yaml_with_overrides(
        BUILTIN_CONFIG,
        "builtin_reach.yaml",
        &[
            ov("run_root_dir", tmp.path().to_str().unwrap()),
            ov("trainer.max_train_steps", &steps),
            ov("trainer.save_interval", "50"),
            ov("trainer.eval_interval", "50"),
        ],
    )
    .unwrap();
    let report = run_builtin::<Autodiff<NdArray<f32>>>(&cfg, &Default::default(), &TrainOptions::default()).unwrap();
    // It learned: the held-out chunks (in the task's units, through the checkpoint's statistics)
    // are much closer than always predicting the training mean. (The last step's loss is one
    // micro-batch, too noisy over 150 steps to compare with the first.)
    println!(
        "{steps} steps: loss {:.4} -> {:.4}; held-out MSE {:.5} vs {:.5} for the mean; reach {:.0}%",
        report.first_loss,
        report.final_loss,
        report.heldout_mse,
        report.mean_baseline_mse,
        100.0 * report.reach_accuracy
    );
    assert!(report.final_loss.is_finite() && report.first_loss.is_finite(), "non-finite loss");
    assert!(report.heldout_mse < 0.5 * report.mean_baseline_mse, "held-out error not well below the mean predictor's");

    let run = RunDir::open(cfg.run_dir()).unwrap();
    for f in ["config.yaml", "config.full.yaml", "dataset_statistics.json", "summary.jsonl", "metrics.jsonl", "report.json"] {
        assert!(run.root().join(f).is_file(), "{f} missing");
    }
    let stats = DatasetStatistics::load(&run.statistics_path()).unwrap();
    assert_eq!(stats.get(ROBOT_TAG).unwrap().action.mask, Some(vec![true, true, false]));
    let last: u64 = steps.parse().unwrap();
    assert_eq!(run.latest_step().unwrap(), Some(last));

    // The saved config and weights rebuild the same policy.
    let cfg2 = run.read_config().unwrap();
    let fresh = build::<NdArray<f32>>(&cfg2, &Default::default()).unwrap();
    let weights = TensorSource::from_file(&resolve_weights(run.root()).unwrap()).unwrap();
    let (model, report) = load_module(fresh, &weights, &LoadOptions::default()).unwrap();
    report.strict("checkpoint").unwrap();
    let ex = vec![reach_example(99, 4)];
    let a = model.predict_action(&ex).unwrap();
    assert_eq!(a.dims(), [1, 4, 3]);
    let b = model.predict_action(&ex).unwrap();
    assert_eq!(a.into_data(), b.into_data());
}

#[test]
fn every_config_in_configs_loads() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs");
    let mut n = 0;
    let mut stack = vec![std::path::PathBuf::from(dir)];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "yaml") {
                TrainConfig::load(&p, &[]).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                n += 1;
            }
        }
    }
    assert!(n >= 2, "found {n} configs");
}
