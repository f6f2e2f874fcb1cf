//! The built-in "reach" task, which needs no simulator and no dataset (`data_mix: builtin_reach`):
//! a VitOFT policy learns it from random initialisation, then is evaluated on held-out scenes.
//! Tests use it, and `starvla-train` runs it with no arguments when built without `sim`.
//!
//! The task: a 32x32 scene holds one coloured 8x8 block at a random cell; the instruction says
//! what to do with it: "pick up the block" (go to it and close the gripper), "touch the left side
//! of the block" or "touch the right side of the block" (go beside it, gripper open). The 4-step
//! action chunk `(x, y, gripper)` moves the end effector from the centre to the goal in equal
//! steps. The image alone or the instruction alone does not decide the action: a policy that
//! succeeds reads both.

use std::path::PathBuf;

use burn::module::AutodiffModule;
use burn::tensor::backend::AutodiffBackend;
use starvla_core::checkpoint::RunDir;
use starvla_core::config::TrainConfig;
use starvla_core::normalize::KeyNormalizer;
use starvla_core::statistics::{DatasetStatistics, EmbodimentStats, KeyStats};
use starvla_core::{Error, Example, Framework, Matrix, Result, RgbImage};
use starvla_models::frameworks::{AnyFramework, build};
use starvla_models::policy::Policy;

use crate::data::{InMemorySource, mix};
use crate::trainer::{TrainOptions, action_mse, train};

/// The built-in task's config (`configs/builtin_reach.yaml`).
pub const BUILTIN_CONFIG: &str = include_str!("../../configs/builtin_reach.yaml");

/// The name under which the built-in task appears as `datasets.vla_data.data_mix`.
pub const BUILTIN_MIX: &str = "builtin_reach";
/// The embodiment tag of the built-in task.
pub const ROBOT_TAG: &str = "builtin_reach";

const COLOURS: [[u8; 3]; 3] = [[220, 40, 40], [40, 200, 60], [50, 70, 230]];
/// Instructions and the goal offset (in block widths) and final gripper state of each.
const SKILLS: [(&str, f32, f32); 3] =
    [("pick up the block", 0.0, 1.0), ("touch the left side of the block", -1.0, 0.0), ("touch the right side of the block", 1.0, 0.0)];
const SIZE: usize = 32;
const CELL: usize = 8;

/// One scene of the built-in task, with its un-normalised action chunk.
pub fn reach_example(seed: u64, horizon: usize) -> Example {
    let grid = SIZE / CELL;
    let cell = (mix(seed) % (grid * grid) as u64) as usize;
    let rgb = COLOURS[(mix(seed ^ 0xC010) % COLOURS.len() as u64) as usize];
    let (skill, dx, grip) = SKILLS[(mix(seed ^ 0x5C11) % SKILLS.len() as u64) as usize];
    let mut img = vec![128u8; SIZE * SIZE * 3];
    let (cx, cy) = ((cell % grid) * CELL, (cell / grid) * CELL);
    for y in cy..cy + CELL {
        for x in cx..cx + CELL {
            img[(y * SIZE + x) * 3..(y * SIZE + x) * 3 + 3].copy_from_slice(&rgb);
        }
    }
    let goal = [(cx as f32 + CELL as f32 * (0.5 + dx)) / SIZE as f32, (cy + CELL / 2) as f32 / SIZE as f32];
    let rows: Vec<Vec<f32>> = (1..=horizon)
        .map(|t| {
            let f = t as f32 / horizon as f32;
            let g = if t == horizon { grip } else { 0.0 };
            vec![0.5 + (goal[0] - 0.5) * f, 0.5 + (goal[1] - 0.5) * f, g]
        })
        .collect();
    Example::new(vec![RgbImage::new(SIZE, SIZE, img).expect("scene size")], skill)
        .with_action(Matrix::from_rows(&rows).expect("rows"))
        .with_robot_tag(ROBOT_TAG)
}

/// numpy's default (linear) quantile of sorted values.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = (sorted.len() - 1) as f64 * q;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// Statistics of the action rows of `examples`; `binary_dims` are masked out of normalisation.
pub fn action_statistics(examples: &[Example], binary_dims: &[usize]) -> Result<KeyStats> {
    let first = examples.first().ok_or_else(|| Error::Input("no examples".into()))?.require_action(0)?;
    let d = first.cols();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); d];
    for (i, ex) in examples.iter().enumerate() {
        let a = ex.require_action(i)?;
        for r in 0..a.rows() {
            for (c, col) in cols.iter_mut().enumerate() {
                col.push(a.get(r, c) as f64);
            }
        }
    }
    let mut s = KeyStats {
        mean: vec![],
        std: vec![],
        max: vec![],
        min: vec![],
        q01: vec![],
        q99: vec![],
        mask: Some((0..d).map(|c| !binary_dims.contains(&c)).collect()),
        extra: Default::default(),
    };
    for mut col in cols {
        let n = col.len() as f64;
        let mean = col.iter().sum::<f64>() / n;
        s.mean.push(mean);
        s.std.push((col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt());
        col.sort_by(f64::total_cmp);
        s.min.push(col[0]);
        s.max.push(*col.last().unwrap());
        s.q01.push(quantile(&col, 0.01));
        s.q99.push(quantile(&col, 0.99));
    }
    Ok(s)
}

/// Normalises every example's action in place.
fn normalize_all(examples: &mut [Example], norm: &KeyNormalizer) -> Result<()> {
    for ex in examples {
        if let Some(a) = ex.action.as_mut() {
            norm.normalize(a)?;
        }
    }
    Ok(())
}

/// What the default job reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct JobReport {
    pub run_dir: PathBuf,
    pub steps: u64,
    pub first_loss: f64,
    pub final_loss: f64,
    /// Held-out action MSE in the task's own units, and that of always predicting the mean.
    pub heldout_mse: f64,
    pub mean_baseline_mse: f64,
    /// Held-out action MSE in normalised units.
    pub heldout_mse_normalized: f64,
    /// Share of held-out scenes whose predicted final position is within a quarter block of the goal.
    pub reach_accuracy: f64,
    /// Share whose gripper is open until the last step and then as the instruction asks.
    pub gripper_accuracy: f64,
}

/// The task's data for one run: normalised training examples, the held-out scenes (raw and
/// normalised) and the statistics a checkpoint carries.
struct BuiltinData {
    train_set: Vec<Example>,
    heldout_raw: Vec<Example>,
    heldout: Vec<Example>,
    statistics: DatasetStatistics,
}

/// The settings the built-in task can honour: 3-D actions, no state.
fn check_config(cfg: &TrainConfig) -> Result<&starvla_core::config::VlaDataConfig> {
    let am = &cfg.framework.action_model;
    if am.action_dim != 3 {
        return Err(Error::config(
            "config",
            "framework.action_model.action_dim",
            format!("the builtin_reach task has 3 action dims (x, y, gripper), not {}", am.action_dim),
        ));
    }
    let vla = cfg.datasets.vla_data.as_ref().ok_or_else(|| Error::config("config", "datasets.vla_data", "missing"))?;
    if vla.include_state {
        return Err(Error::config("config", "datasets.vla_data.include_state", "the builtin_reach task has no state"));
    }
    Ok(vla)
}

impl BuiltinData {
    /// 512 training scenes and 64 held-out ones from other seeds, normalised with the training
    /// statistics (`datasets.vla_data.action_norm`; the gripper is binary and passes through).
    fn generate(cfg: &TrainConfig, vla: &starvla_core::config::VlaDataConfig, horizon: usize) -> Result<Self> {
        let (mode, _) = vla.norm_modes();
        let train_n = 512;
        let mut train_set: Vec<Example> = (0..train_n).map(|i| reach_example(mix(cfg.seed) ^ i, horizon)).collect();
        let heldout_raw: Vec<Example> = (0..64).map(|i| reach_example(mix(cfg.seed ^ 0xE7A1) ^ (i + 1_000_000), horizon)).collect();
        let stats = action_statistics(&train_set, &[2])?;
        let norm = KeyNormalizer::new(mode, &stats)?;
        normalize_all(&mut train_set, &norm)?;
        let mut heldout = heldout_raw.clone();
        normalize_all(&mut heldout, &norm)?;
        let mut statistics = DatasetStatistics::default();
        statistics.tags.insert(
            ROBOT_TAG.to_string(),
            EmbodimentStats { action: stats, state: None, num_transitions: train_n, num_trajectories: train_n, extra: Default::default() },
        );
        Ok(Self { train_set, heldout_raw, heldout, statistics })
    }
}

/// Trains and evaluates on the built-in task (`datasets.vla_data.data_mix: builtin_reach`).
pub fn run_builtin<AB>(cfg: &TrainConfig, device: &AB::Device, options: &TrainOptions) -> Result<JobReport>
where
    AB: AutodiffBackend,
{
    let vla = check_config(cfg)?;
    let data = BuiltinData::generate(cfg, vla, cfg.framework.action_model.horizon_or(4))?;
    let run = RunDir::create(cfg.run_dir())?;
    run.write_config(cfg)?;
    run.write_statistics(&data.statistics)?;
    for line in cfg.ignored_report() {
        eprintln!("note: {line}");
    }
    // `seed` makes a run repeatable (initial weights and the heads' training noise).
    AB::seed(device, cfg.seed);
    let model: AnyFramework<AB> = build(cfg, device)?;
    // QwenFast fits its action BPE on the training chunks (saved in the run directory).
    let model = model.fit_to_data(&data.train_set, run.root())?;
    let eval_batch = &data.heldout[..32];
    let source = InMemorySource::new(data.train_set.clone(), vla.per_device_batch_size, cfg.seed);
    let outcome = match crate::data::conversation_source(cfg)? {
        Some(vlm) => train::<AB, _>(cfg, model, &mut crate::data::CoTrainSource::new(source, vlm), Some(eval_batch), &run, options)?,
        None => train::<AB, _>(cfg, model, &mut { source }, Some(eval_batch), &run, options)?,
    };
    let scores = evaluate_in_task_units(outcome.model.valid(), cfg, &data)?;
    let report = JobReport {
        run_dir: run.root().to_path_buf(),
        steps: outcome.steps,
        first_loss: outcome.history.first().map_or(f64::NAN, |l| l.loss),
        final_loss: outcome.history.last().map_or(f64::NAN, |l| l.loss),
        heldout_mse: scores.heldout_mse,
        mean_baseline_mse: scores.mean_baseline_mse,
        heldout_mse_normalized: action_mse(&outcome.model.valid(), &data.heldout)?,
        reach_accuracy: scores.reach_accuracy,
        gripper_accuracy: scores.gripper_accuracy,
    };
    let path = run.root().join("report.json");
    starvla_core::atomic::write_atomic(&path, serde_json::to_string_pretty(&report).expect("json").as_bytes())?;
    Ok(report)
}

/// The held-out scenes in the task's units.
struct TaskUnitScores {
    heldout_mse: f64,
    mean_baseline_mse: f64,
    reach_accuracy: f64,
    gripper_accuracy: f64,
}

/// The held-out scenes through the policy (the checkpoint's statistics un-normalise, as when
/// served): action MSE against the mean predictor's, and whether the final position and the
/// gripper timing are right.
fn evaluate_in_task_units<B: burn::tensor::backend::Backend, M: Framework<B>>(model: M, cfg: &TrainConfig, data: &BuiltinData) -> Result<TaskUnitScores> {
    let policy = Policy::new(model, cfg, data.statistics.clone())?;
    let keys = vec![ROBOT_TAG; data.heldout_raw.len()];
    let chunks = policy.predict(&data.heldout_raw, &keys)?;
    let mean = &data.statistics.tags[ROBOT_TAG].action.mean;
    let (mut se, mut se_base, mut n, mut reached, mut grip) = (0.0, 0.0, 0.0, 0, 0);
    for (i, (ex, m)) in data.heldout_raw.iter().zip(&chunks).enumerate() {
        let target = ex.require_action(i)?;
        let [t, d] = m.shape();
        for r in 0..t {
            for (c, mean_c) in mean.iter().enumerate().take(d) {
                se += ((m.get(r, c) - target.get(r, c)) as f64).powi(2);
                se_base += (mean_c - target.get(r, c) as f64).powi(2);
                n += 1.0;
            }
        }
        let last = t - 1;
        let tol = (CELL as f32 / 4.0) / SIZE as f32;
        if (m.get(last, 0) - target.get(last, 0)).abs() < tol && (m.get(last, 1) - target.get(last, 1)).abs() < tol {
            reached += 1;
        }
        if (m.get(last, 2) > 0.5) == (target.get(last, 2) > 0.5) && (m.get(0, 2) > 0.5) == (target.get(0, 2) > 0.5) {
            grip += 1;
        }
    }
    let b = chunks.len().max(1) as f64;
    Ok(TaskUnitScores { heldout_mse: se / n, mean_baseline_mse: se_base / n, reach_accuracy: reached as f64 / b, gripper_accuracy: grip as f64 / b })
}
