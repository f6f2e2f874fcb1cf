//! `starvla-serve --ckpt DIR [--step N] [--host 127.0.0.1] [--port 10093] [--backend cpu|wgpu|cuda]
//! [--dtype f32|bf16] [--api-key KEY] [--max-message-mb N] [--max-batch N] [--max-wait-ms MS]
//! [--max-connections N]`
//!
//! Loads a starvla run directory (config.yaml, dataset_statistics.json,
//! checkpoints/steps_N_model.safetensors) and serves `predict_action` over WebSocket + msgpack.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use starvla_models::policy::Policy;
use starvla_serve::batching::BatchConfig;
use starvla_serve::server::{ServerConfig, serve};
use starvla_serve::{Error, Result};

const USAGE: &str = "usage: starvla-serve --ckpt RUN_DIR [--step N] [--host 127.0.0.1] [--port 10093] \
[--backend cpu|wgpu|cuda] [--dtype f32|bf16] [--api-key KEY] [--max-message-mb N] [--max-batch N] \
[--max-wait-ms MS] [--max-connections N] [--threads N]";

struct Args {
    ckpt: std::path::PathBuf,
    step: Option<u64>,
    host: String,
    port: u16,
    backend: String,
    dtype: String,
    threads: usize,
    cfg: ServerConfig,
}

fn parse_args() -> Result<Args> {
    let mut argv = std::env::args().skip(1);
    let mut ckpt = None;
    let mut a = Args {
        ckpt: Default::default(),
        step: None,
        host: "127.0.0.1".into(),
        port: 10093,
        backend: "cpu".into(),
        dtype: "f32".into(),
        threads: 2,
        cfg: ServerConfig::default(),
    };
    let mut batch = BatchConfig::default();
    let bad = |flag: &str, v: &str| Error::Request(format!("{flag}: `{v}` is not valid\n{USAGE}"));
    while let Some(flag) = argv.next() {
        if flag == "-h" || flag == "--help" {
            println!("{USAGE}");
            std::process::exit(0);
        }
        let v = argv.next().ok_or_else(|| Error::Request(format!("{flag} needs a value\n{USAGE}")))?;
        match flag.as_str() {
            "--ckpt" => ckpt = Some(std::path::PathBuf::from(&v)),
            "--step" => a.step = Some(v.parse().map_err(|_| bad(&flag, &v))?),
            "--host" => a.host = v,
            "--port" => a.port = v.parse().map_err(|_| bad(&flag, &v))?,
            "--backend" => a.backend = v,
            "--dtype" => a.dtype = v,
            "--api-key" => a.cfg.api_key = Some(v),
            "--max-message-mb" => {
                let mb: f64 = v.parse().map_err(|_| bad(&flag, &v))?;
                if !(mb > 0.0 && mb <= 4096.0) {
                    return Err(bad(&flag, &v));
                }
                a.cfg.max_message_bytes = (mb * (1 << 20) as f64) as usize;
            }
            "--max-batch" => batch.max_batch = v.parse().map_err(|_| bad(&flag, &v))?,
            "--max-wait-ms" => batch.max_wait = Duration::from_secs_f64(v.parse::<f64>().map_err(|_| bad(&flag, &v))? / 1e3),
            "--max-connections" => a.cfg.max_connections = v.parse().map_err(|_| bad(&flag, &v))?,
            "--threads" => a.threads = v.parse().map_err(|_| bad(&flag, &v))?,
            other => return Err(Error::Request(format!("unknown flag `{other}`\n{USAGE}"))),
        }
    }
    a.ckpt = ckpt.ok_or_else(|| Error::Request(format!("--ckpt is required\n{USAGE}")))?;
    a.cfg.batch = batch;
    if !matches!(a.dtype.as_str(), "f32" | "bf16") {
        return Err(Error::Request(format!("--dtype must be f32 or bf16, not `{}`", a.dtype)));
    }
    Ok(a)
}

fn not_compiled(backend: &str, feature: &str) -> Error {
    Error::Request(format!("backend `{backend}` was not compiled into this binary; rebuild with `--features {feature}`"))
}

fn main() {
    if let Err(e) = run() {
        eprintln!("starvla-serve: {e}");
        std::process::exit(2);
    }
}

fn run() -> Result<()> {
    let args = parse_args()?;
    let bf16 = args.dtype == "bf16";
    match args.backend.as_str() {
        "cpu" | "ndarray" => {
            if bf16 {
                return Err(Error::Request("--dtype bf16 is not available on the cpu (ndarray) backend; use --dtype f32 or --backend cuda".into()));
            }
            #[cfg(feature = "ndarray")]
            return start::<burn::backend::NdArray<f32>>(&args, Default::default());
            #[cfg(not(feature = "ndarray"))]
            return Err(not_compiled("cpu", "ndarray"));
        }
        "wgpu" => {
            if bf16 {
                return Err(Error::Request("burn's wgpu backend has no bf16; use --dtype f32".into()));
            }
            #[cfg(feature = "wgpu")]
            return start::<burn::backend::Wgpu>(&args, Default::default());
            #[cfg(not(feature = "wgpu"))]
            return Err(not_compiled("wgpu", "wgpu"));
        }
        "cuda" => {
            #[cfg(feature = "cuda")]
            {
                if bf16 {
                    return start::<burn::backend::Cuda<half::bf16>>(&args, Default::default());
                }
                return start::<burn::backend::Cuda>(&args, Default::default());
            }
            #[cfg(not(feature = "cuda"))]
            return Err(not_compiled("cuda", "cuda"));
        }
        other => Err(Error::Request(format!("unknown backend `{other}`; known: cpu, wgpu, cuda"))),
    }
}

#[allow(dead_code)]
fn start<B: burn::tensor::backend::Backend>(args: &Args, device: B::Device) -> Result<()>
where
    starvla_models::frameworks::AnyFramework<B>: Send,
{
    let t0 = Instant::now();
    let policy = Policy::<B>::load(&args.ckpt, args.step, &device)?;
    let step = policy.info().checkpoint.as_ref().map_or(0, |c| c.1);
    let addr: SocketAddr = format!("{}:{}", args.host, args.port)
        .parse()
        .or_else(|_| {
            std::net::ToSocketAddrs::to_socket_addrs(&(args.host.as_str(), args.port))
                .map_err(|e| e.to_string())
                .and_then(|mut a| a.next().ok_or_else(|| "no address".to_string()))
        })
        .map_err(|e| Error::Request(format!("--host {}: {e}", args.host)))?;
    let rt =
        tokio::runtime::Builder::new_multi_thread().worker_threads(args.threads.max(1)).enable_all().build().map_err(|e| Error::Transport(e.to_string()))?;
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(addr).await.map_err(|e| Error::Transport(format!("binding {addr}: {e}")))?;
        eprintln!(
            "starvla-serve: {} step {} loaded in {:.2} s; listening on ws://{} (GET /healthz){}",
            args.ckpt.display(),
            step,
            t0.elapsed().as_secs_f64(),
            listener.local_addr().map_err(|e| Error::Transport(e.to_string()))?,
            if args.cfg.api_key.is_some() { ", api key required" } else { "" }
        );
        serve(listener, policy, args.cfg.clone()).await
    })
}
