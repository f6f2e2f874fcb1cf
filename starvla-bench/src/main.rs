//! `starvla-bench [all|vla|gemm|check|table] [options]`: the performance benchmark. One JSON line
//! per measurement on stdout (and in `--out FILE`), progress on stderr; `table` sets a run beside
//! the PyTorch reference (`benches/torch_vla_bench.py`) and prints the ratios. See
//! `benches/PERF-NOTES.md` and `benches/gpu_bench.sh` (the whole measurement in one device call).

mod check_dispatch {
    #[cfg(feature = "cublas")]
    pub use crate::check::run;
    #[cfg(not(feature = "cublas"))]
    pub fn run() -> starvla_core::Result<Vec<serde_json::Value>> {
        Err(starvla_core::Error::Unsupported("`check` compares cuBLASLt with burn's kernels: build with `--features cublas` (scripts/gpu-build.sh)".into()))
    }
}
#[cfg(feature = "cublas")]
mod check;
mod gemm;
mod host;
mod memory;
mod panics;
mod profile;
mod table;
mod vla;
mod workload;

use std::io::Write;

use burn::tensor::DType;
use burn::tensor::backend::AutodiffBackend;
use serde_json::Value;
use starvla_core::{Error, Result};
use workload::Size;

const USAGE: &str = "usage: starvla-bench [all|vla|gemm|check|table] [options]
  all (default)       check (cuBLASLt builds), gemm, then vla for each framework
  vla                 training samples/s, peak GPU memory and predict_action latency per framework
  gemm                the model's GEMMs (forward, grad input, grad weight) at batch 1 and --batch
  check               cuBLASLt against burn's kernels (CUDA, `cublas` feature)
  host                the host's time per operation by kind (queued and total), on small tensors
  table --ours F --torch F   our JSON lines beside the PyTorch reference's, with the ratios
options:
  --backend cpu|cuda|wgpu   (default: cuda when compiled in, else cpu)
  --size 4b|2b|tiny         (default: 4b on a GPU, tiny on the CPU)
  --frameworks A,B          QwenGR00T,QwenOFT,QwenPI,QwenFast (default); NAME:frozen freezes the VLM,
                            NAME:recompute recomputes its activations per layer (enable_gradient_checkpointing)
  --batch N (8)  --views N (2)  --side PX (224)  --steps N (10)  --warmup N (3)
  --infer-batches 1,8  --infer-runs N (10)  --gemm-reps N (20)  --out FILE (append JSON lines)
  --profile FILE     sample the process's stacks (SIGPROF, 1 per ms of CPU time) into FILE; symbolise
                     with benches/symbolize_profile.py against the unstripped build
  --profile-scope predict|forward|all   what is sampled: predict_action at batch 1 (default for
                     vla), the step split's forwards without a graph, or the whole run (default otherwise)
  --checkpointing none|balanced   burn's BalancedCheckpointing strategy (recomputes the ops it
                      marks memory-bound; not what enable_gradient_checkpointing does)";

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum BackendChoice {
    Cpu,
    Cuda,
    Wgpu,
}

struct Cli {
    command: String,
    backend: BackendChoice,
    size: Option<Size>,
    frameworks: Vec<String>,
    batch: usize,
    views: usize,
    side: usize,
    steps: usize,
    warmup: usize,
    infer_batches: Vec<usize>,
    infer_runs: usize,
    gemm_reps: usize,
    out: Option<std::path::PathBuf>,
    ours: Option<String>,
    torch: Option<String>,
    checkpointing: bool,
    profile: Option<std::path::PathBuf>,
    profile_scope: Option<profile::Scope>,
}

fn parse_num(flag: &str, v: &str) -> Result<usize> {
    v.parse().map_err(|_| Error::config("command line", flag, format!("not a count: `{v}`")))
}

fn parse(args: &[String]) -> Result<Cli> {
    let mut cli = Cli {
        command: "all".into(),
        backend: if cfg!(feature = "cuda") { BackendChoice::Cuda } else { BackendChoice::Cpu },
        size: None,
        frameworks: workload::FRAMEWORK_CONFIGS.iter().map(|(n, _)| n.to_string()).collect(),
        batch: 8,
        views: 2,
        side: 224,
        steps: 10,
        warmup: 3,
        infer_batches: vec![1, 8],
        infer_runs: 10,
        gemm_reps: 20,
        out: None,
        ours: None,
        torch: None,
        checkpointing: false,
        profile: None,
        profile_scope: None,
    };
    let mut i = 0;
    if let Some(first) = args.first()
        && !first.starts_with("--")
    {
        cli.command = first.clone();
        i = 1;
    }
    while i < args.len() {
        let flag = args[i].as_str();
        if flag == "-h" || flag == "--help" {
            println!("{USAGE}");
            std::process::exit(0);
        }
        let v = args.get(i + 1).cloned().ok_or_else(|| Error::config("command line", flag, "needs a value"))?;
        match flag {
            "--backend" => {
                cli.backend = match v.as_str() {
                    "cpu" | "ndarray" => BackendChoice::Cpu,
                    "cuda" => BackendChoice::Cuda,
                    "wgpu" => BackendChoice::Wgpu,
                    other => return Err(Error::Unknown { kind: "backend", name: other.into(), known: "cpu, cuda, wgpu".into() }),
                }
            }
            "--size" => cli.size = Some(Size::parse(&v)?),
            "--frameworks" => cli.frameworks = v.split(',').map(str::to_string).filter(|s| !s.is_empty()).collect(),
            "--batch" => cli.batch = parse_num(flag, &v)?,
            "--views" => cli.views = parse_num(flag, &v)?,
            "--side" => cli.side = parse_num(flag, &v)?,
            "--steps" => cli.steps = parse_num(flag, &v)?,
            "--warmup" => cli.warmup = parse_num(flag, &v)?,
            "--infer-batches" => cli.infer_batches = v.split(',').map(|b| parse_num(flag, b)).collect::<Result<_>>()?,
            "--infer-runs" => cli.infer_runs = parse_num(flag, &v)?,
            "--gemm-reps" => cli.gemm_reps = parse_num(flag, &v)?,
            "--out" => cli.out = Some(v.into()),
            "--ours" => cli.ours = Some(v),
            "--torch" => cli.torch = Some(v),
            "--profile" => cli.profile = Some(v.into()),
            "--profile-scope" => cli.profile_scope = Some(profile::Scope::parse(&v)?),
            "--checkpointing" => {
                cli.checkpointing = match v.as_str() {
                    "none" => false,
                    "balanced" => true,
                    other => return Err(Error::Unknown { kind: "checkpointing", name: other.into(), known: "none, balanced".into() }),
                }
            }
            other => return Err(Error::config("command line", other, format!("unknown option\n{USAGE}"))),
        }
        i += 2;
    }
    Ok(cli)
}

fn emit(cli: &Cli, v: &Value) -> Result<()> {
    let line = serde_json::to_string(v).expect("json");
    println!("{line}");
    if let Some(path) = &cli.out {
        let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(|e| Error::io(path, e))?;
        writeln!(f, "{line}").map_err(|e| Error::io(path, e))?;
    }
    Ok(())
}

fn run_on<AB: AutodiffBackend>(cli: &Cli, bf16: bool) -> Result<()>
where
    starvla_models::frameworks::AnyFramework<AB>: burn::module::AutodiffModule<AB, InnerModule = starvla_models::frameworks::AnyFramework<AB::InnerBackend>>,
{
    let device = AB::Device::default();
    let size = cli.size.unwrap_or(if cli.backend == BackendChoice::Cpu { Size::Tiny } else { Size::B4 });
    let gpu = memory::gpu_name();
    emit(
        cli,
        &serde_json::json!({"bench": "env", "gpu": gpu, "backend": std::any::type_name::<AB>(), "size": size.name(),
        "commit": option_env!("STARVLA_COMMIT"), "cublas": cfg!(feature = "cublas"), "bf16": bf16, "checkpointing": cli.checkpointing,
        "qwen_config": size.config_json()}),
    )?;
    let all = cli.command == "all";
    if cli.command == "check" || (all && cfg!(feature = "cublas")) {
        for v in check_dispatch::run()? {
            emit(cli, &v)?;
        }
    }
    if all || cli.command == "gemm" {
        let c = size.config_json();
        let (t, v) = (&c["text_config"], &c["vision_config"]);
        let n = |x: &Value| x.as_u64().unwrap_or(0) as usize;
        let (h, i, heads, kvh, hd) =
            (n(&t["hidden_size"]), n(&t["intermediate_size"]), n(&t["num_attention_heads"]), n(&t["num_key_value_heads"]), n(&t["head_dim"]));
        let shapes = gemm::projections(h, i, heads * hd, kvh * hd, n(&v["hidden_size"]), n(&v["intermediate_size"]));
        // Text tokens of a batch of 1 and of `--batch` (two 224x224 views + ~40 text tokens each).
        let per = 2 * (cli.side / 32) * (cli.side / 32) + 40;
        let dtype = if bf16 { DType::BF16 } else { DType::F32 };
        for v in gemm::run::<AB::InnerBackend>(&device, dtype, &shapes, &[per, per * cli.batch], cli.gemm_reps)? {
            emit(cli, &v)?;
        }
    }
    if cli.command == "host" {
        let dtype = if bf16 { DType::BF16 } else { DType::F32 };
        for v in host::run::<AB::InnerBackend>(&device, dtype, 2000)? {
            emit(cli, &v)?;
        }
    }
    if all || cli.command == "vla" {
        let snapshot = workload::Snapshot::new(size)?;
        let sampler = memory::MemorySampler::start(memory::pool_probe::<AB>(&device));
        for spec in &cli.frameworks {
            // NAME[:VARIANT...]: `frozen` (the VLM frozen), `recompute` (per-layer recomputation),
            // `f32head` (the action head kept in f32 beside a bf16 backbone, the A/B of bf16 heads).
            let (name, variant) = match spec.split_once(':') {
                Some((n, v)) => (n, Some(v.to_string())),
                None => (spec.as_str(), None),
            };
            let mut overrides = Vec::new();
            for part in variant.as_deref().map(|v| v.split(':').collect()).unwrap_or_else(Vec::new) {
                overrides.extend(
                    match part {
                        "frozen" => ["--trainer.freeze_modules", "qwen_vl_interface"],
                        // StarVLA's switch for per-layer recomputation (PyTorch: HF's gradient checkpointing).
                        "recompute" => ["--framework.qwenvl.enable_gradient_checkpointing", "true"],
                        "f32head" => ["--framework.action_model.use_bf16", "false"],
                        other => {
                            return Err(Error::config(
                                "command line",
                                "--frameworks",
                                format!("unknown variant `{other}` (known: frozen, recompute, f32head)"),
                            ));
                        }
                    }
                    .map(String::from),
                );
            }
            if size == Size::Tiny {
                overrides.extend(workload::tiny_head_overrides(name));
            }
            let args = vla::VlaArgs {
                size,
                batch: cli.batch,
                views: cli.views,
                side: cli.side,
                steps: cli.steps,
                warmup: cli.warmup,
                infer_batches: cli.infer_batches.clone(),
                infer_runs: cli.infer_runs,
                bf16,
                overrides,
                variant,
            };
            let v = vla::run::<AB>(name, &args, &snapshot.path, &device, sampler.as_ref(), &mut |v| emit(cli, v))?;
            emit(cli, &v)?;
        }
    }
    #[cfg(feature = "cublas")]
    {
        let (taken, declined) = starvla_core::gpu::cublas::counts();
        let failures = starvla_core::gpu::cublas::failures();
        eprintln!("cuBLASLt: {taken} products, {declined} declined, {failures} failed on the server thread");
        emit(cli, &serde_json::json!({"bench": "cublas", "taken": taken, "declined": declined, "failures": failures}))?;
    }
    Ok(())
}

fn run(args: &[String]) -> Result<()> {
    let cli = parse(args)?;
    if cli.command == "table" {
        let (ours, torch) = (cli.ours.as_deref(), cli.torch.as_deref());
        let (Some(o), Some(t)) = (ours, torch) else {
            return Err(Error::config("command line", "table", "needs --ours FILE and --torch FILE"));
        };
        print!("{}", table::render(std::path::Path::new(o), std::path::Path::new(t))?);
        return Ok(());
    }
    if !["all", "vla", "gemm", "check", "host"].contains(&cli.command.as_str()) {
        return Err(Error::config("command line", cli.command.clone(), format!("unknown command\n{USAGE}")));
    }
    if cli.checkpointing && cli.backend != BackendChoice::Cuda {
        return Err(Error::Unsupported("--checkpointing balanced is built for the CUDA backend only".into()));
    }
    if let Some(path) = &cli.profile {
        let scope = cli.profile_scope.unwrap_or(if cli.command == "vla" { profile::Scope::Predict } else { profile::Scope::All });
        // 2^18 stacks: ~260 s of one busy thread at one sample per millisecond.
        profile::start(scope, 1 << 18, 1000)?;
        eprintln!("profiling {scope:?} into {}", path.display());
    }
    let result = run_backend(&cli);
    if let Some(path) = &cli.profile {
        profile::finish(path)?;
    }
    result
}

fn run_backend(cli: &Cli) -> Result<()> {
    match cli.backend {
        #[cfg(feature = "ndarray")]
        BackendChoice::Cpu => run_on::<burn::backend::Autodiff<burn::backend::NdArray<f32>>>(cli, false),
        #[cfg(feature = "cuda")]
        BackendChoice::Cuda => {
            #[cfg(feature = "cublas")]
            eprintln!("cuBLASLt GEMMs: {}", if starvla_core::gpu::cublas::install() { "on" } else { "off (STARVLA_CUBLAS=0)" });
            if cli.checkpointing {
                run_on::<burn::backend::Autodiff<burn::backend::Cuda, burn::backend::autodiff::checkpoint::strategy::BalancedCheckpointing>>(cli, true)
            } else {
                run_on::<burn::backend::Autodiff<burn::backend::Cuda>>(cli, true)
            }
        }
        // burn's wgpu backend has no bf16: f32 there.
        #[cfg(feature = "wgpu")]
        BackendChoice::Wgpu => run_on::<burn::backend::Autodiff<burn::backend::Wgpu>>(cli, false),
        #[allow(unreachable_patterns)]
        other => Err(Error::Unsupported(format!("backend {other:?} was not compiled into this binary"))),
    }
}

fn main() {
    panics::install();
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let Err(e) = run(&args) {
        eprintln!("starvla-bench: error: {e}");
        std::process::exit(1);
    }
}
