//! Qwen3-VL on an accelerator: fixture parity in bf16, and the prefill benchmark of the real
//! Qwen3-VL-4B architecture (random weights) to set beside `benches/qwen3_vl_prefill.py`.
//!
//! ```text
//! starvla-qwen3vl-gpu parity FIXTURES_DIR [--dtype bf16|f32]
//! starvla-qwen3vl-gpu prefill [--config CONFIG.json] [--runs 20] [--warmup 5] [--dtype bf16|f32]
//! ```
//! Built with `--features cuda` it runs on CUDA, otherwise on the CPU (ndarray, f32 only).
//! Each result is one JSON line on stdout.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::tensor::backend::Backend;
use starvla_core::tensor_io::TensorSource;
use starvla_core::{Error, Result, RgbImage};
use starvla_models::qwen3_vl::config::{QWEN3_VL_4B_CONFIG, Qwen3VlConfig};
use starvla_models::qwen3_vl::generate::{GenerateOptions, greedy};
use starvla_models::qwen3_vl::processor::ProcessedImage;
use starvla_models::qwen3_vl::weights::cast_module;
use starvla_models::qwen3_vl::{MultimodalBatch, Precision, Qwen3Vl, Qwen3VlForConditionalGeneration};

#[cfg(feature = "cuda")]
type B = burn::backend::Cuda;
#[cfg(not(feature = "cuda"))]
type B = burn::backend::NdArray<f32>;

fn arg(args: &[String], flag: &str) -> Option<String> {
    args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1).cloned())
}

fn png(path: &Path) -> Result<RgbImage> {
    let img = image::open(path).map_err(|e| Error::Input(format!("{}: {e}", path.display())))?.to_rgb8();
    RgbImage::new(img.width() as usize, img.height() as usize, img.into_raw())
}

fn host(t: burn::tensor::Tensor<B, 3>) -> Vec<f32> {
    t.cast(burn::tensor::DType::F32).into_data().iter::<f32>().collect()
}

/// Fixture parity: every hidden state's relative error on real tokens, argmax agreement, greedy
/// tokens, against transformers' f32 reference.
fn parity(dir: &Path, precision: Precision) -> Result<()> {
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).map_err(|e| Error::io(dir.join("meta.json"), e))?)
        .map_err(|e| Error::Input(e.to_string()))?;
    let prompts: Vec<(Vec<RgbImage>, String)> = meta["prompts"]
        .as_array()
        .ok_or_else(|| Error::Input("meta.json has no prompts".into()))?
        .iter()
        .map(|p| {
            let imgs = p["images"].as_array().into_iter().flatten().map(|n| png(&dir.join(n.as_str().unwrap_or("")))).collect::<Result<Vec<_>>>()?;
            Ok((imgs, p["text"].as_str().unwrap_or("").to_string()))
        })
        .collect::<Result<_>>()?;
    let device = Default::default();
    for kind in ["a", "b"] {
        let vlm = Qwen3Vl::<B>::from_dir(&dir.join(format!("model_{kind}")), precision, &device)?;
        let reference = TensorSource::from_file(&dir.join(format!("ref_{kind}.safetensors")))?;
        let get = |n: &str| reference.get(n).ok_or_else(|| Error::Input(format!("reference has no {n}")));
        let batch = vlm.prepare(&prompts)?;
        let mask: Vec<i64> = get("attention_mask")?.data.iter::<i64>().collect();
        let out = vlm.model.forward(&vlm.config, &batch, true, None)?;
        let mut errors = Vec::new();
        for (i, hs) in out.hidden_states.iter().enumerate() {
            let r = get(&format!("hidden.{i}"))?;
            let h = r.shape[2];
            let rv: Vec<f32> = r.data.iter::<f32>().collect();
            let ov = host(hs.clone());
            let (mut num, mut den) = (0f64, 0f64);
            for (t, &m) in mask.iter().enumerate() {
                if m == 1 {
                    for j in t * h..(t + 1) * h {
                        num += (ov[j] as f64 - rv[j] as f64).powi(2);
                        den += (rv[j] as f64).powi(2);
                    }
                }
            }
            errors.push((num / den).sqrt());
        }
        let logits = vlm.model.logits(out.hidden_states.last().unwrap().clone());
        let argmax: Vec<i64> = logits.argmax(2).into_data().iter::<i64>().collect();
        let argmax_ref: Vec<i64> = get("logits_argmax")?.data.iter::<i64>().collect();
        let real = mask.iter().filter(|&&m| m == 1).count();
        let agree = (0..mask.len()).filter(|&t| mask[t] == 1 && argmax[t] == argmax_ref[t]).count();
        let gen_ref = get("generated_ids")?;
        let opts = GenerateOptions { max_new_tokens: gen_ref.shape[1], eos_token_ids: vec![], pad_token_id: vlm.tokenizer.pad_id };
        let generated: Vec<i64> = greedy(&vlm.model, &vlm.config, &batch, &opts)?.into_iter().flatten().map(|x| x as i64).collect();
        let gen_ref: Vec<i64> = gen_ref.data.iter::<i64>().collect();
        let same_tokens = generated.iter().zip(&gen_ref).filter(|(a, b)| a == b).count();
        println!(
            "{}",
            serde_json::json!({
                "check": "parity", "model": kind, "dtype": format!("{precision:?}"),
                "hidden_rel_err": errors, "argmax_agree": agree, "argmax_total": real,
                "greedy_same": same_tokens, "greedy_total": gen_ref.len(),
            })
        );
    }
    Ok(())
}

fn prefill(config: Option<PathBuf>, runs: usize, warmup: usize, precision: Precision) -> Result<()> {
    let (json, origin) = match &config {
        Some(p) => (std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?, p.display().to_string()),
        None => (QWEN3_VL_4B_CONFIG.to_string(), "Qwen3-VL-4B".to_string()),
    };
    let cfg = Qwen3VlConfig::from_json_str(&json, &origin)?;
    let device = Default::default();
    let t0 = Instant::now();
    let mut model = Qwen3VlForConditionalGeneration::<B>::init(&cfg, &device);
    if precision == Precision::Bf16 {
        model = cast_module(model, precision.dtype());
    }
    let params = burn::module::Module::num_params(&model);
    let init_s = t0.elapsed().as_secs_f64();
    // Two 224x224 images -> 256x256 (min_pixels) -> 16x16 patches -> 64 tokens each; 30 text tokens.
    let (im_start, im_end, nl, user, assistant) = (151644u32, 151645, 198, 872, 77091);
    let (vs, ve, pad) = (cfg.vision_start_token_id, cfg.vision_end_token_id, cfg.image_token_id);
    let patch = cfg.vision_config.patch_size;
    let merge = cfg.vision_config.spatial_merge_size;
    let side = 256 / patch;
    let tokens_per_image = side * side / (merge * merge);
    let mut ids = vec![im_start, user, nl];
    for _ in 0..2 {
        ids.push(vs);
        ids.extend(std::iter::repeat_n(pad, tokens_per_image));
        ids.push(ve);
    }
    ids.extend((0..30u32).map(|i| 1000 + 37 * i));
    ids.extend([im_end, nl, im_start, assistant, nl]);
    let row = 3 * cfg.vision_config.temporal_patch_size * patch * patch;
    let mut seed = 1u64;
    let mut rnd = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    };
    let images: Vec<ProcessedImage> =
        (0..2).map(|_| ProcessedImage { patches: (0..side * side * row).map(|_| rnd()).collect(), grid_thw: [1, side, side] }).collect();
    // A small test config has a small vocabulary: fold plain tokens into it.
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
    let l = ids.len();
    let batch = MultimodalBatch { input_ids: vec![ids], attention_mask: vec![vec![true; l]], images };
    let run = || -> Result<()> {
        let out = model.forward(&cfg, &batch, false, None)?;
        let last = out.hidden_states.last().unwrap().clone().narrow(1, l - 1, 1);
        let logits = model.logits(last);
        let _ = logits.into_data(); // synchronises
        Ok(())
    };
    for _ in 0..warmup {
        run()?;
    }
    let mut times = Vec::with_capacity(runs);
    for _ in 0..runs {
        B::sync(&device).map_err(|e| Error::Input(format!("{e:?}")))?;
        let t = Instant::now();
        run()?;
        times.push(t.elapsed().as_secs_f64() * 1000.0);
    }
    times.sort_by(f64::total_cmp);
    println!(
        "{}",
        serde_json::json!({
            "impl": "starvla", "backend": if cfg!(feature = "cuda") { "cuda" } else { "ndarray" },
            "dtype": format!("{precision:?}"), "config": origin, "params": params, "seq_len": l,
            "init_s": init_s, "median_ms": times[times.len() / 2], "min_ms": times[0], "runs": runs,
        })
    );
    Ok(())
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let precision = match arg(&args, "--dtype").map(|d| Precision::parse(&d)).transpose() {
        Ok(p) => p.unwrap_or(if cfg!(feature = "cuda") { Precision::Bf16 } else { Precision::F32 }),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    let result = match args.first().map(String::as_str) {
        Some("parity") => match args.get(1) {
            Some(dir) => parity(Path::new(dir), precision),
            None => Err(Error::Input("parity needs the fixtures directory".into())),
        },
        Some("prefill") => prefill(
            arg(&args, "--config").map(PathBuf::from),
            arg(&args, "--runs").and_then(|v| v.parse().ok()).unwrap_or(20),
            arg(&args, "--warmup").and_then(|v| v.parse().ok()).unwrap_or(5),
            precision,
        ),
        _ => Err(Error::Input(
            "usage: starvla-qwen3vl-gpu parity FIXTURES_DIR [--dtype bf16|f32] | prefill [--config F] [--runs N] [--warmup N] [--dtype bf16|f32]".into(),
        )),
    };
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
