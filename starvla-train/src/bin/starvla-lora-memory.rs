//! `starvla-lora-memory --mode full|lora [--config config.json] [--rank 16] [--steps 3] [--dtype bf16|f32]`
//!
//! Benchmark (not a test): trainable parameters, step time and peak GPU memory of full
//! fine-tuning against LoRA on a Qwen3-VL architecture (default: Qwen3-VL-4B, random weights),
//! training the causal-LM loss of one 2-image prompt (170 tokens) with the trainer's AdamW
//! (f32 moments and f32 master weights for bf16 parameters). Peak memory is sampled from
//! `nvidia-smi` while the steps run (after initialisation and a pool cleanup), so it includes
//! the allocator's reserve: compare the two modes with each other, not with PyTorch's
//! `max_memory_allocated`. Without the `cuda` feature it runs on the CPU (for a quick check
//! with a tiny `--config`) and reports no memory.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use burn::optim::GradientsParams;
use burn::tensor::backend::Backend;
use burn::tensor::{DType, Int, Tensor, TensorData, activation::log_softmax};
use starvla_core::config::{LoraConfig, TrainerConfig};
use starvla_core::nn::attach_lora;
use starvla_core::{Error, Result};
use starvla_models::qwen3_vl::config::{QWEN3_VL_4B_CONFIG, Qwen3VlConfig};
use starvla_models::qwen3_vl::processor::ProcessedImage;
use starvla_models::qwen3_vl::weights::cast_module;
use starvla_models::qwen3_vl::{MultimodalBatch, Qwen3VlForConditionalGeneration};
use starvla_train::optim::{GroupedAdamW, ParamGroups};

#[cfg(any(feature = "cuda", feature = "cuda-unfused"))]
type AB = burn::backend::Autodiff<burn::backend::Cuda>;
#[cfg(not(any(feature = "cuda", feature = "cuda-unfused")))]
type AB = burn::backend::Autodiff<burn::backend::NdArray<f32>>;

fn arg(args: &[String], flag: &str) -> Option<String> {
    args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1).cloned())
}

/// Samples `nvidia-smi`'s used memory (MiB) every 100 ms while `on` is set; keeps the maximum.
fn memory_sampler(on: Arc<AtomicBool>, stop: Arc<AtomicBool>, peak: Arc<AtomicU64>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            if on.load(Ordering::Relaxed)
                && let Ok(out) = std::process::Command::new("nvidia-smi").args(["--query-gpu=memory.used", "--format=csv,noheader,nounits", "--id=0"]).output()
                && let Ok(mib) = String::from_utf8_lossy(&out.stdout).trim().parse::<u64>()
            {
                peak.fetch_max(mib, Ordering::Relaxed);
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    })
}

/// One 2-image chat prompt as the prefill benchmark builds it (`starvla-qwen3vl-gpu`).
fn batch(cfg: &Qwen3VlConfig) -> MultimodalBatch {
    let (im_start, im_end, nl, user, assistant) = (151644u32, 151645, 198, 872, 77091);
    let (vs, ve, pad) = (cfg.vision_start_token_id, cfg.vision_end_token_id, cfg.image_token_id);
    let patch = cfg.vision_config.patch_size;
    let merge = cfg.vision_config.spatial_merge_size;
    let side = 256 / patch;
    let mut ids = vec![im_start, user, nl];
    for _ in 0..2 {
        ids.push(vs);
        ids.extend(std::iter::repeat_n(pad, side * side / (merge * merge)));
        ids.push(ve);
    }
    ids.extend((0..30u32).map(|i| 1000 + 37 * i));
    ids.extend([im_end, nl, im_start, assistant, nl]);
    let vocab = cfg.text_config.vocab_size as u32;
    let special = [vs, ve, pad];
    let ids: Vec<u32> = ids
        .into_iter()
        .map(|t| {
            if special.contains(&t) || t < vocab {
                t
            } else {
                let f = t % vocab;
                if special.contains(&f) { 0 } else { f }
            }
        })
        .collect();
    let row = 3 * cfg.vision_config.temporal_patch_size * patch * patch;
    let mut seed = 1u64;
    let mut rnd = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    };
    let images = (0..2).map(|_| ProcessedImage { patches: (0..side * side * row).map(|_| rnd()).collect(), grid_thw: [1, side, side] }).collect();
    let l = ids.len();
    MultimodalBatch { input_ids: vec![ids], attention_mask: vec![vec![true; l]], images }
}

fn run(args: &[String]) -> Result<()> {
    let mode = arg(args, "--mode").unwrap_or_else(|| "lora".into());
    if mode != "full" && mode != "lora" {
        return Err(Error::Input(format!("--mode must be full or lora, got {mode}")));
    }
    let rank: usize = arg(args, "--rank").and_then(|v| v.parse().ok()).unwrap_or(16);
    let steps: usize = arg(args, "--steps").and_then(|v| v.parse().ok()).unwrap_or(3);
    let dtype = match arg(args, "--dtype").as_deref().unwrap_or(if cfg!(any(feature = "cuda", feature = "cuda-unfused")) { "bf16" } else { "f32" }) {
        "bf16" => DType::BF16,
        "f32" => DType::F32,
        other => return Err(Error::Input(format!("--dtype must be bf16 or f32, got {other}"))),
    };
    let (json, origin) = match arg(args, "--config") {
        Some(p) => (std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?, p),
        None => (QWEN3_VL_4B_CONFIG.to_string(), "Qwen3-VL-4B".to_string()),
    };
    let cfg = Qwen3VlConfig::from_json_str(&json, &origin)?;
    let device = Default::default();
    let (on, stop, peak) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicBool::new(false)), Arc::new(AtomicU64::new(0)));
    let sampler = cfg!(any(feature = "cuda", feature = "cuda-unfused")).then(|| memory_sampler(on.clone(), stop.clone(), peak.clone()));

    let t0 = Instant::now();
    let mut model = cast_module(Qwen3VlForConditionalGeneration::<AB>::init(&cfg, &device), dtype);
    let mut lora = None;
    if mode == "lora" {
        let mut spec = LoraConfig::new(rank, 2.0 * rank as f64, &["q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj"]);
        spec.base_modules = vec!["model".into(), "lm_head".into()];
        spec.base_modules.retain(|m| m != "lm_head" || !cfg.tied_embeddings());
        model = attach_lora::<AB, _>(model, &spec)?.0;
        lora = Some(spec);
    }
    let tcfg = TrainerConfig::default();
    let groups = ParamGroups::with_lora::<AB, _>(&model, &tcfg, lora.as_ref())?;
    let (trainable, frozen) = (groups.trainable(), groups.frozen_count);
    let mut model = groups.stop_frozen_gradients::<AB, _>(model);
    let mut opt = GroupedAdamW::<AB>::new(groups, &tcfg)?;
    let b = batch(&cfg);
    let l = b.seq_len();
    // Next-token labels over the whole prompt (a stand-in objective with the LM's real cost).
    let ids: Vec<i64> = b.input_ids[0].iter().map(|&t| t as i64).collect();
    let labels = Tensor::<AB, 1, Int>::from_data(TensorData::new(ids[1..].to_vec(), [l - 1]), &device);
    AB::sync(&device).map_err(|e| Error::Input(format!("{e:?}")))?;
    let init_s = t0.elapsed().as_secs_f64();
    // Progress on stderr: the first step compiles every kernel and can take minutes.
    eprintln!("[{mode}] init {init_s:.1} s, {trainable} trainable / {frozen} frozen parameters, {l} tokens");
    AB::memory_cleanup(&device);
    on.store(true, Ordering::Relaxed);

    let mut times = Vec::new();
    let mut losses = Vec::new();
    for _ in 0..steps {
        let t = Instant::now();
        let out = model.forward(&cfg, &b, false, None)?;
        let hidden = out.hidden_states.last().expect("hidden").clone().narrow(1, 0, l - 1);
        let logits = model.logits(hidden).cast(DType::F32).reshape([l - 1, cfg.text_config.vocab_size]);
        let logp = log_softmax(logits, 1);
        let loss = logp.gather(1, labels.clone().reshape([l - 1, 1])).mean().neg();
        let value: f32 = loss.clone().into_scalar();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        let (m, _) = opt.step(model, grads, 1.0)?;
        model = m;
        AB::sync(&device).map_err(|e| Error::Input(format!("{e:?}")))?;
        times.push(t.elapsed().as_secs_f64() * 1000.0);
        losses.push(value);
        eprintln!(
            "[{mode}] step {} {:.0} ms loss {value:.4} peak so far {} MiB (t = {:.1} s)",
            times.len(),
            times[times.len() - 1],
            peak.load(Ordering::Relaxed),
            t0.elapsed().as_secs_f64()
        );
    }
    on.store(false, Ordering::Relaxed);
    stop.store(true, Ordering::Relaxed);
    if let Some(s) = sampler {
        let _ = s.join();
    }
    println!(
        "{}",
        serde_json::json!({
            "bench": "lora_memory", "mode": mode, "config": origin, "dtype": format!("{dtype:?}"),
            "rank": if mode == "lora" { Some(rank) } else { None },
            "trainable_params": trainable, "frozen_params": frozen, "seq_len": l,
            "init_s": init_s, "step_ms": times, "loss": losses,
            "peak_gpu_mib_nvidia_smi": if cfg!(any(feature = "cuda", feature = "cuda-unfused")) { Some(peak.load(Ordering::Relaxed)) } else { None },
        })
    );
    Ok(())
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let Err(e) = run(&args) {
        eprintln!("starvla-lora-memory: error: {e}");
        std::process::exit(1);
    }
}
