//! The `starvla-sim` command line: thin wrappers over library calls that tests also make.

use std::path::PathBuf;
use std::time::Instant;

use starvla_data::lerobot::writer::VideoCodec;

use crate::error::{Result, SimError};
use crate::render::save_png;
use crate::tasks::{self, Env};

const USAGE: &str = "usage: starvla-sim <command> [options]
commands:
  tasks                                        list suites, tasks and their instructions
  render --task T --seed S --out img.png [--size 224]
                                               render the policy camera after a seeded reset
  bench-render --task T --frames N [--size 224]
                                               print rendering speed (frames/s, one physics step per frame)
  demo --task T --episodes N --out DIR [--seed S] [--size 224] [--codec av1|h264|png] [--max-seconds S]
       [--handover-jitter M] [--full-horizon | --stop-at-success]
                                               record scripted-expert demonstrations (LeRobot v3.0;
                                               png: frames in the parquet, no FFmpeg needed;
                                               --max-seconds: start no episode after S s, keep those recorded;
                                               episodes run to the horizon for ALOHA (as ACT's and LeRobot's
                                               ALOHA datasets do) and end at the first success for MetaWorld;
                                               --full-horizon / --stop-at-success: the other way;
                                               --handover-jitter: ALOHA only, move the arms' meeting point
                                               per seed by up to M metres per axis, default 0 = ACT's script)
  expert-check --task T --episodes N [--seed S] [--handover-jitter M]
                                               the scripted expert's success over seeds, no rendering
  eval --task T (--ckpt DIR | --server ws://HOST:PORT [--api-key KEY]) --episodes N --out DIR
       [--seed S] [--size 224] [--videos K] [--ensemble] [--chunk C] [--max-steps M]
                                               closed-loop evaluation (--max-steps: end episodes
                                               before the task's horizon)";

/// `--name value` options after the command.
struct Options {
    pairs: Vec<(String, Option<String>)>,
}

impl Options {
    fn parse(args: &[String]) -> Result<Self> {
        let mut pairs = Vec::new();
        let mut i = 0;
        while i < args.len() {
            let Some(name) = args[i].strip_prefix("--") else {
                return Err(SimError::Input(format!("unexpected argument `{}`\n{USAGE}", args[i])));
            };
            let value = args.get(i + 1).filter(|v| !v.starts_with("--")).cloned();
            i += if value.is_some() { 2 } else { 1 };
            pairs.push((name.to_string(), value));
        }
        Ok(Self { pairs })
    }
    fn get(&self, name: &str) -> Option<&str> {
        self.pairs.iter().find(|(n, _)| n == name).and_then(|(_, v)| v.as_deref())
    }
    fn flag(&self, name: &str) -> bool {
        self.pairs.iter().any(|(n, _)| n == name)
    }
    fn required(&self, name: &str) -> Result<&str> {
        self.get(name).ok_or_else(|| SimError::Input(format!("missing --{name}\n{USAGE}")))
    }
    fn number<T: std::str::FromStr>(&self, name: &str, default: Option<T>) -> Result<T> {
        match self.get(name) {
            Some(v) => v.parse().map_err(|_| SimError::Input(format!("--{name}: `{v}` is not a number"))),
            None => default.ok_or_else(|| SimError::Input(format!("missing --{name}\n{USAGE}"))),
        }
    }
    fn check_known(&self, known: &[&str]) -> Result<()> {
        for (n, _) in &self.pairs {
            if !known.contains(&n.as_str()) {
                return Err(SimError::Input(format!("unknown option --{n}; this command takes --{}", known.join(", --"))));
            }
        }
        Ok(())
    }
}

/// Runs one command; `args` excludes the program name.
pub fn run(args: Vec<String>) -> Result<()> {
    let Some(command) = args.first() else {
        println!("{USAGE}");
        return Ok(());
    };
    let opts = Options::parse(&args[1..])?;
    match command.as_str() {
        "-h" | "--help" | "help" => {
            println!("{USAGE}");
            Ok(())
        }
        "tasks" => cmd_tasks(&opts),
        "render" => cmd_render(&opts),
        "bench-render" => cmd_bench_render(&opts),
        "demo" => cmd_demo(&opts),
        "expert-check" => cmd_expert_check(&opts),
        "eval" => cmd_eval(&opts),
        other => Err(SimError::Input(format!("unknown command `{other}`\n{USAGE}"))),
    }
}

/// `starvla-sim tasks`: list the suites, tasks and instructions.
fn cmd_tasks(opts: &Options) -> Result<()> {
    opts.check_known(&[])?;
    let mut suite = "";
    for (s, name, instruction) in tasks::list() {
        if s != suite {
            println!("{s}:");
            suite = s;
        }
        println!("  {name:<28} {instruction}");
    }
    Ok(())
}

/// `starvla-sim render`: render the policy camera after a seeded reset.
fn cmd_render(opts: &Options) -> Result<()> {
    opts.check_known(&["task", "seed", "out", "size"])?;
    let mut env = tasks::make(opts.required("task")?)?;
    let size = opts.number("size", Some(224usize))?;
    env.reset(opts.number("seed", Some(0u64))?)?;
    let mut cam = tasks::camera(env.as_mut(), size, size)?;
    let image = tasks::observe(env.as_mut(), &mut cam)?;
    let out = PathBuf::from(opts.required("out")?);
    save_png(&image, &out)?;
    println!("wrote {} ({size}x{size}, camera {})", out.display(), env.info().camera);
    Ok(())
}

/// `starvla-sim bench-render`: print the rendering speed.
fn cmd_bench_render(opts: &Options) -> Result<()> {
    opts.check_known(&["task", "frames", "size"])?;
    let mut env = tasks::make(opts.required("task")?)?;
    let size = opts.number("size", Some(224usize))?;
    let frames = opts.number("frames", Some(100usize))?;
    let fps = bench_render(env.as_mut(), size, frames)?;
    println!("{}: {frames} frames at {size}x{size}: {fps:.1} frames/s ({:.2} ms/frame, incl. one control step each)", env.info().name, 1000.0 / fps);
    Ok(())
}

/// `starvla-sim demo`: record scripted-expert demonstrations.
fn cmd_demo(opts: &Options) -> Result<()> {
    opts.check_known(&["task", "episodes", "out", "seed", "size", "codec", "max-seconds", "handover-jitter", "full-horizon", "stop-at-success"])?;
    let full_horizon = match (opts.flag("full-horizon"), opts.flag("stop-at-success")) {
        (true, true) => return Err(SimError::Input("--full-horizon and --stop-at-success: give one of them".into())),
        (true, false) => Some(true),
        (false, true) => Some(false),
        (false, false) => None,
    };
    let default_codec = if cfg!(feature = "video") { "av1" } else { "png" };
    let codec = VideoCodec::parse(opts.get("codec").unwrap_or(default_codec)).map_err(|e| SimError::Input(format!("--codec: {e}")))?;
    let report = crate::demo::record(&crate::demo::DemoConfig {
        task: opts.required("task")?.to_string(),
        episodes: opts.number("episodes", None)?,
        first_seed: opts.number("seed", Some(0u64))?,
        size: opts.number("size", Some(224usize))?,
        out: PathBuf::from(opts.required("out")?),
        codec,
        max_seconds: opts.get("max-seconds").map(|v| v.parse::<f64>()).transpose().map_err(|_| SimError::Input("--max-seconds: not a number".into()))?,
        handover_jitter: opts.number("handover-jitter", Some(0.0f64))?,
        full_horizon,
    })?;
    println!("{}", serde_json::to_string_pretty(&report).expect("json"));
    Ok(())
}

/// `starvla-sim expert-check`: the scripted expert's success over seeds.
fn cmd_expert_check(opts: &Options) -> Result<()> {
    opts.check_known(&["task", "episodes", "seed", "handover-jitter"])?;
    let mut env = tasks::make(opts.required("task")?)?;
    env.set_handover_jitter(opts.number("handover-jitter", Some(0.0f64))?)?;
    let report = expert_check(env.as_mut(), opts.number("seed", Some(0u64))?, opts.number("episodes", None)?)?;
    println!("{}", serde_json::to_string_pretty(&report).expect("json"));
    Ok(())
}

/// `starvla-sim eval`: closed-loop evaluation from a checkpoint or a policy server.
fn cmd_eval(opts: &Options) -> Result<()> {
    opts.check_known(&["task", "ckpt", "server", "api-key", "episodes", "out", "seed", "size", "videos", "ensemble", "chunk", "backend", "max-steps"])?;
    let (ckpt, server) = (opts.get("ckpt"), opts.get("server"));
    let config = crate::eval::EvalConfig {
        task: opts.required("task")?.to_string(),
        episodes: opts.number("episodes", None)?,
        first_seed: opts.number("seed", Some(1000u64))?,
        size: opts.number("size", Some(224usize))?,
        videos: opts.number("videos", Some(0usize))?,
        ensemble: opts.flag("ensemble"),
        execute: opts.get("chunk").map(|c| c.parse()).transpose().map_err(|_| SimError::Input("--chunk: not a number".into()))?,
        out: PathBuf::from(opts.required("out")?),
        checkpoint: ckpt.map(PathBuf::from),
        max_steps: opts.get("max-steps").map(|c| c.parse()).transpose().map_err(|_| SimError::Input("--max-steps: not a number".into()))?,
    };
    // Options this build cannot honour fail before a checkpoint loads or a server is dialled.
    crate::eval::check_options(&config)?;
    let mut policy: Box<dyn crate::policy::Controller> = match (ckpt, server) {
        (Some(_), Some(_)) => return Err(SimError::Input(format!("give either --ckpt or --server, not both\n{USAGE}"))),
        (None, None) => return Err(SimError::Input(format!("missing --ckpt DIR or --server ws://HOST:PORT\n{USAGE}"))),
        (Some(dir), None) => Box::new(crate::policy::InProcess::load(std::path::Path::new(dir))?),
        (None, Some(url)) => Box::new(crate::remote::RemotePolicy::connect(url, opts.get("api-key"))?),
    };
    let report = crate::eval::evaluate(&config, policy.as_mut())?;
    println!("{}", serde_json::to_string_pretty(&report).expect("json"));
    Ok(())
}

/// Frames per second of reset-free rendering: each frame one control step (the expert's action)
/// plus one render, as a rollout does. The first frame (context warm-up) is not timed.
pub fn bench_render(env: &mut dyn Env, size: usize, frames: usize) -> Result<f64> {
    if frames == 0 {
        return Err(SimError::Input("--frames must be at least 1".into()));
    }
    env.reset(0)?;
    let mut cam = tasks::camera(env, size, size)?;
    tasks::observe(env, &mut cam)?;
    let start = Instant::now();
    for _ in 0..frames {
        let a = env.expert_action()?;
        if env.step(&a)?.truncated {
            env.reset(0)?;
        }
        tasks::observe(env, &mut cam)?;
    }
    Ok(frames as f64 / start.elapsed().as_secs_f64())
}

/// The scripted expert run on seeds `first..first + n` without rendering: successes, the failed
/// seeds, the mean success step and the wall time.
pub fn expert_check(env: &mut dyn Env, first: u64, n: usize) -> Result<serde_json::Value> {
    if n == 0 {
        return Err(SimError::Input("--episodes must be at least 1".into()));
    }
    let start = Instant::now();
    let (mut successes, mut failed, mut steps) = (0usize, Vec::new(), 0usize);
    for seed in first..first + n as u64 {
        env.reset(seed)?;
        let mut done = None;
        for t in 0..env.info().horizon {
            let a = env.expert_action()?;
            if env.step(&a)?.success {
                done = Some(t + 1);
                break;
            }
        }
        match done {
            Some(t) => {
                successes += 1;
                steps += t;
            }
            None => failed.push(seed),
        }
    }
    Ok(serde_json::json!({
        "task": env.info().name,
        "seeds": [first, first + n as u64 - 1],
        "episodes": n,
        "successes": successes,
        "failed_seeds": failed,
        "mean_success_step": (successes > 0).then(|| steps as f64 / successes as f64),
        "wall_s": start.elapsed().as_secs_f64(),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(a: &[&str]) -> Vec<String> {
        a.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn demo_takes_one_episode_end() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("d");
        let err = run(args(&["demo", "--task", "reach-v3", "--episodes", "1", "--out", out.to_str().unwrap(), "--full-horizon", "--stop-at-success"]))
            .unwrap_err()
            .to_string();
        assert!(err.contains("--full-horizon and --stop-at-success"), "{err}");
        assert!(!out.exists(), "nothing is recorded");
    }
}
