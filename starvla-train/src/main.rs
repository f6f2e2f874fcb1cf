//! `starvla-train [--config FILE] [--a.b value ...] [--backend cpu|wgpu|cuda] [--max-steps N]
//!  [--make-demos N [--heldout-demos H]]`
//!
//! With no `--config`, runs the embedded default job (`configs/default_job.yaml`: simulator
//! demonstrations, training, closed-loop evaluation), or without the `sim` feature the built-in
//! reach task (`configs/builtin_reach.yaml`).

use starvla_core::config::{TrainConfig, parse_override_args};
use starvla_core::{Error, Result};
use starvla_train::backend::BackendChoice;
use starvla_train::builtin_reach::{BUILTIN_MIX, JobReport, run_builtin};
use starvla_train::trainer::TrainOptions;

const USAGE: &str = "usage: starvla-train [--config FILE] [--a.b value ...] [--backend cpu|wgpu|cuda] [--max-steps N]
                    [--make-demos N [--heldout-demos H]]
  no --config: the embedded default job: the simulator's expert records (or the cache in
               data/default-job gives) 16 MetaWorld button-press-topdown demonstrations, a small VitOFT
               policy learns them from scratch and is evaluated closed loop (about 7 min on 2 CPU cores)
  --a.b value: override any config key (StarVLA's CLI convention)
  --max-steps N (or STARVLA_MAX_STEPS): stop after N optimizer steps
  --make-demos N (or STARVLA_DEMOS): first record (or reuse) N expert demonstrations of
               trainer.sim_eval.task into datasets.vla_data.data_root_dir as the mixture data_mix,
               and H held-out ones (default 2) for the action error
  STARVLA_EVAL_EPISODES=N: closed-loop episodes of trainer.sim_eval, unless
               --trainer.sim_eval.episodes is given";

struct Cli {
    config: Option<String>,
    backend: BackendChoice,
    max_steps: Option<u64>,
    make_demos: Option<usize>,
    heldout_demos: Option<usize>,
    eval_episodes: Option<usize>,
    overrides: Vec<String>,
}

fn count(source: &str, key: &str, v: &str) -> Result<usize> {
    v.parse().map_err(|_| Error::config(source, key, format!("not a count: {v}")))
}

fn parse_cli(args: &[String]) -> Result<Cli> {
    let mut cli = Cli {
        config: None,
        backend: BackendChoice::Cpu,
        max_steps: std::env::var("STARVLA_MAX_STEPS")
            .ok()
            .map(|v| v.parse().map_err(|_| Error::config("environment", "STARVLA_MAX_STEPS", format!("not a step count: {v}"))))
            .transpose()?,
        make_demos: std::env::var("STARVLA_DEMOS").ok().map(|v| count("environment", "STARVLA_DEMOS", &v)).transpose()?,
        heldout_demos: None,
        eval_episodes: std::env::var("STARVLA_EVAL_EPISODES").ok().map(|v| count("environment", "STARVLA_EVAL_EPISODES", &v)).transpose()?,
        overrides: Vec::new(),
    };
    let mut i = 0;
    while i < args.len() {
        let value = |i: usize| args.get(i + 1).cloned().ok_or_else(|| Error::config("command line", args[i].clone(), "needs a value"));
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
            "--make-demos" => {
                cli.make_demos = Some(count("command line", "--make-demos", &value(i)?)?);
                i += 2;
            }
            "--heldout-demos" => {
                cli.heldout_demos = Some(count("command line", "--heldout-demos", &value(i)?)?);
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

#[allow(dead_code)]
fn print_mixture_report(r: &starvla_train::lerobot_job::MixtureReport) {
    println!("\n== what the policy learned ==");
    println!("steps                 {}", r.steps);
    println!("objective             {:.4} -> {:.4}", r.first_loss, r.final_loss);
    if r.eval_heldout {
        println!("held-out action MSE   {:.5} (normalised, held-out episodes)", r.eval_action_mse);
    } else {
        println!("eval action MSE       {:.5} (normalised, one batch of the mixture)", r.eval_action_mse);
    }
    if let Some(c) = &r.closed_loop {
        println!(
            "closed-loop success   {}/{} = {:.1}% on {} (95% CI {:.1}-{:.1}%; {})",
            c.successes,
            c.episodes,
            100.0 * c.success_rate,
            c.task,
            100.0 * c.ci95[0],
            100.0 * c.ci95[1],
            c.results.display()
        );
        for v in &c.videos {
            println!("rollout video         {}  (the final policy, first evaluation episode)", v.display());
        }
    }
    println!("run directory         {}  (metrics.jsonl, training_curves.png, report.json, checkpoints/)", r.run_dir.display());
}

/// `STARVLA_EVAL_EPISODES`: the closed-loop evaluation's episode count, for a shortened run.
fn shorten_eval(mut cfg: TrainConfig, episodes: Option<usize>) -> Result<TrainConfig> {
    if let Some(n) = episodes {
        let sim_eval = cfg
            .trainer
            .sim_eval
            .as_mut()
            .ok_or_else(|| Error::config("environment", "STARVLA_EVAL_EPISODES", "the config has no trainer.sim_eval closed-loop evaluation to shorten"))?;
        sim_eval.episodes = n;
    }
    Ok(cfg)
}

fn run(args: &[String]) -> Result<()> {
    let mut cli = parse_cli(args)?;
    let overrides = parse_override_args(&cli.overrides)?;
    // An override that sets the episodes (or the map holding them) wins over the environment.
    if overrides.iter().any(|o| ["trainer", "trainer.sim_eval", "trainer.sim_eval.episodes"].contains(&o.key.as_str())) {
        cli.eval_episodes = None;
    }
    let cfg = match &cli.config {
        Some(path) => shorten_eval(TrainConfig::load(std::path::Path::new(path), &overrides)?, cli.eval_episodes)?,
        #[cfg(feature = "sim")]
        None => {
            use starvla_train::default_job::{DEFAULT_CONFIG, DEFAULT_DEMOS};
            let cfg =
                shorten_eval(TrainConfig::from_yaml_with_overrides(DEFAULT_CONFIG, "configs/default_job.yaml (embedded)", &overrides)?, cli.eval_episodes)?;
            let demos = *cli.make_demos.get_or_insert(DEFAULT_DEMOS);
            let (task, episodes) = cfg.trainer.sim_eval.as_ref().map_or(("?", 0), |s| (s.task.as_str(), s.episodes));
            eprintln!(
                "starvla-train: no --config given, running the embedded default job: the simulator's expert \
                 records {demos} demonstrations of {task} (or reuses them from {}), a small VitOFT policy learns \
                 them from scratch ({} steps), then it is evaluated on held-out episodes and closed loop on \
                 {episodes} unseen seeds. About 7 minutes on 2 CPU cores (5 when the demonstrations are cached).",
                cfg.datasets.vla_data.as_ref().map_or("?".into(), |v| v.data_root_dir.clone()),
                cli.max_steps.unwrap_or(cfg.trainer.max_train_steps),
            );
            cfg
        }
        #[cfg(not(feature = "sim"))]
        None => {
            eprintln!(
                "starvla-train: no --config given and built without the simulator (`sim` feature): running \
                 the built-in reach task instead (configs/builtin_reach.yaml): a VitOFT policy learns it from \
                 scratch and is evaluated on held-out scenes (about 3 minutes on 2 CPU cores)."
            );
            TrainConfig::from_yaml_with_overrides(starvla_train::builtin_reach::BUILTIN_CONFIG, "configs/builtin_reach.yaml (embedded)", &overrides)?
        }
    };
    if cli.heldout_demos.is_some() && cli.make_demos.is_none() {
        return Err(Error::config("command line", "--heldout-demos", "goes with --make-demos"));
    }
    #[cfg(not(feature = "sim"))]
    if cli.make_demos.is_some() {
        return Err(Error::Unsupported("--make-demos: recording demonstrations needs the `sim` feature of starvla-train".into()));
    }
    let builtin = cfg.datasets.vla_data.as_ref().is_some_and(|v| v.data_mix == BUILTIN_MIX);
    if !builtin && !cfg!(feature = "lerobot") {
        return Err(Error::Unsupported("datasets.vla_data: LeRobot datasets need the `lerobot` feature of starvla-train".into()));
    }
    if !cli.backend.compiled() {
        return Err(cli.backend.not_compiled());
    }
    let options = TrainOptions { max_steps: cli.max_steps, progress: true };
    // Demonstrations first (CPU rendering), so a config error surfaces before the backend starts.
    #[cfg(feature = "sim")]
    let heldout = match cli.make_demos {
        Some(n) => {
            if builtin {
                return Err(Error::config("command line", "--make-demos", "the builtin_reach task makes its own data"));
            }
            let request =
                starvla_train::sim_demos::DemoRequest { episodes: n, heldout: cli.heldout_demos.unwrap_or(starvla_train::default_job::DEFAULT_HELDOUT_DEMOS) };
            starvla_train::sim_demos::prepare(&cfg, request, true)?.heldout
        }
        None => None,
    };
    #[cfg(not(feature = "sim"))]
    let heldout: Option<std::path::PathBuf> = None;
    let heldout = heldout.as_deref();
    if cfg.framework.qwenvl.as_ref().and_then(|q| q.enable_gradient_checkpointing).unwrap_or(false) {
        eprintln!(
            "activation checkpointing: on (framework.qwenvl.enable_gradient_checkpointing): QwenOFT, QwenGR00T and QwenPI recompute the Qwen-VL backbone's activations layer by layer in the backward pass"
        );
    }
    match cli.backend {
        #[cfg(feature = "ndarray")]
        BackendChoice::Cpu => run_on::<burn::backend::Autodiff<burn::backend::NdArray<f32>>>(&cfg, builtin, &options, heldout),
        #[cfg(feature = "wgpu")]
        BackendChoice::Wgpu => run_on::<burn::backend::Autodiff<burn::backend::Wgpu>>(&cfg, builtin, &options, heldout),
        #[cfg(any(feature = "cuda", feature = "cuda-unfused"))]
        BackendChoice::Cuda => run_on::<burn::backend::Autodiff<burn::backend::Cuda>>(&cfg, builtin, &options, heldout),
        #[allow(unreachable_patterns)]
        other => Err(other.not_compiled()),
    }
}

#[allow(dead_code)]
fn run_on<AB: burn::tensor::backend::AutodiffBackend>(
    cfg: &TrainConfig,
    builtin: bool,
    options: &TrainOptions,
    heldout: Option<&std::path::Path>,
) -> Result<()> {
    let device = Default::default();
    if builtin {
        print_report(&run_builtin::<AB>(cfg, &device, options)?);
        return Ok(());
    }
    #[cfg(feature = "lerobot")]
    {
        print_mixture_report(&starvla_train::lerobot_job::run_mixture_with::<AB>(cfg, &device, options, heldout)?);
        Ok(())
    }
    #[cfg(not(feature = "lerobot"))]
    {
        let _ = heldout;
        unreachable!("checked before")
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let Err(e) = run(&args) {
        eprintln!("starvla-train: error: {e}");
        std::process::exit(1);
    }
}
