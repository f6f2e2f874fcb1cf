//! `starvla-train [--config FILE] [--a.b value ...] [--backend cpu|wgpu|cuda] [--max-steps N]`
//!
//! With no `--config`, runs the embedded default job (`configs/default_job.yaml`).

use starvla_core::config::{TrainConfig, parse_override_args};
use starvla_core::{Error, Result};
use starvla_train::backend::BackendChoice;
use starvla_train::default_job::{BUILTIN_MIX, DEFAULT_CONFIG, JobReport, run_builtin};
use starvla_train::trainer::TrainOptions;

const USAGE: &str = "usage: starvla-train [--config FILE] [--a.b value ...] [--backend cpu|wgpu|cuda] [--max-steps N]
  no --config: the embedded default job (a VitOFT policy learns the built-in reach task)
  --a.b value: override any config key (StarVLA's CLI convention)
  --max-steps N (or STARVLA_MAX_STEPS): stop after N optimizer steps";

struct Cli {
    config: Option<String>,
    backend: BackendChoice,
    max_steps: Option<u64>,
    overrides: Vec<String>,
}

fn parse_cli(args: &[String]) -> Result<Cli> {
    let mut cli = Cli {
        config: None,
        backend: BackendChoice::Cpu,
        max_steps: std::env::var("STARVLA_MAX_STEPS").ok().map(|v| {
            v.parse().map_err(|_| Error::config("environment", "STARVLA_MAX_STEPS", format!("not a step count: {v}")))
        }).transpose()?,
        overrides: Vec::new(),
    };
    let mut i = 0;
    while i < args.len() {
        let value = |i: usize| {
            args.get(i + 1)
                .cloned()
                .ok_or_else(|| Error::config("command line", args[i].clone(), "needs a value"))
        };
        match args[i].as_str() {
            "-h" | "--help" => {
                println!("{USAGE}");
                std::process::exit(0);
            }
            "--config" => {
                cli.config = Some(value(i)?);
                i += 2;
            }
            "--backend" => {
                cli.backend = BackendChoice::parse(&value(i)?)?;
                i += 2;
            }
            "--max-steps" => {
                let v = value(i)?;
                cli.max_steps = Some(v.parse().map_err(|_| Error::config("command line", "--max-steps", format!("not a step count: {v}")))?);
                i += 2;
            }
            _ => {
                cli.overrides.push(args[i].clone());
                i += 1;
            }
        }
    }
    Ok(cli)
}

fn print_report(r: &JobReport) {
    println!("\n== what the policy learned ==");
    println!("steps                     {}", r.steps);
    println!("objective                 {:.4} -> {:.4}", r.first_loss, r.final_loss);
    println!("held-out action MSE       {:.5}  (always predicting the mean: {:.5})", r.heldout_mse, r.mean_baseline_mse);
    println!("held-out MSE, normalised  {:.5}", r.heldout_mse_normalized);
    println!("reaches the goal          {:.1}% of held-out scenes (within a quarter block)", 100.0 * r.reach_accuracy);
    println!("gripper timing correct    {:.1}%", 100.0 * r.gripper_accuracy);
    println!("run directory             {}  (metrics.jsonl, report.json, checkpoints/)", r.run_dir.display());
}

fn run(args: &[String]) -> Result<()> {
    let cli = parse_cli(args)?;
    let overrides = parse_override_args(&cli.overrides)?;
    let cfg = match &cli.config {
        Some(path) => TrainConfig::load(std::path::Path::new(path), &overrides)?,
        None => {
            eprintln!(
                "starvla-train: no --config given, running the embedded default job: a VitOFT policy \
                 learns the built-in reach task (one block, three instructions) from scratch and is evaluated on \
                 held-out scenes (about 3 minutes on 2 CPU cores)."
            );
            TrainConfig::from_yaml_with_overrides(DEFAULT_CONFIG, "configs/default_job.yaml (embedded)", &overrides)?
        }
    };
    let builtin = cfg.datasets.vla_data.as_ref().is_some_and(|v| v.data_mix == BUILTIN_MIX);
    if !builtin && !cfg!(feature = "lerobot") {
        return Err(Error::Unsupported(
            "datasets.vla_data: LeRobot datasets need the `lerobot` feature of starvla-train".into(),
        ));
    }
    if !cli.backend.compiled() {
        return Err(cli.backend.not_compiled());
    }
    let options = TrainOptions {
        max_steps: cli.max_steps,
        progress: true,
    };
    match cli.backend {
        #[cfg(feature = "ndarray")]
        BackendChoice::Cpu => run_on::<burn::backend::Autodiff<burn::backend::NdArray<f32>>>(&cfg, builtin, &options),
        #[cfg(feature = "wgpu")]
        BackendChoice::Wgpu => run_on::<burn::backend::Autodiff<burn::backend::Wgpu>>(&cfg, builtin, &options),
        #[cfg(any(feature = "cuda", feature = "cuda-unfused"))]
        BackendChoice::Cuda => run_on::<burn::backend::Autodiff<burn::backend::Cuda>>(&cfg, builtin, &options),
        #[allow(unreachable_patterns)]
        other => Err(other.not_compiled()),
    }
}

#[allow(dead_code)]
fn run_on<AB: burn::tensor::backend::AutodiffBackend>(cfg: &TrainConfig, builtin: bool, options: &TrainOptions) -> Result<()> {
    let device = Default::default();
    if builtin {
        print_report(&run_builtin::<AB>(cfg, &device, options)?);
        return Ok(());
    }
    #[cfg(feature = "lerobot")]
    {
        let r = starvla_train::lerobot_job::run_mixture::<AB>(cfg, &device, options)?;
        println!("\n== training finished ==");
        println!("steps                 {}", r.steps);
        println!("objective             {:.4} -> {:.4}", r.first_loss, r.final_loss);
        println!("eval action MSE       {:.5} (normalised, one batch of the mixture)", r.eval_action_mse);
        println!("run directory         {}", r.run_dir.display());
        Ok(())
    }
    #[cfg(not(feature = "lerobot"))]
    unreachable!("checked before")
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let Err(e) = run(&args) {
        eprintln!("starvla-train: error: {e}");
        std::process::exit(1);
    }
}
