//! The GEMMs of a Qwen3-VL training step at its own shapes: every projection of the LLM and the
//! vision tower, forward `Y = X W` and both backward products `dX = dY W^T`, `dW = X^T dY`, in
//! bf16 (f32 where the backend has no bf16), as burn's `matmul` runs them on this backend (with
//! the `cublas` feature: cuBLASLt).

use std::time::Instant;

use burn::tensor::backend::Backend;
use burn::tensor::{DType, Distribution, Tensor};
use serde_json::{Value, json};
use starvla_core::{Error, Result};

/// `(name, in, out)` of each projection (LLM width `h`, MLP `i`, `q`/`kv` widths; vision `vh`,
/// `vi`).
pub fn projections(h: usize, i: usize, q: usize, kv: usize, vh: usize, vi: usize) -> Vec<(String, usize, usize)> {
    vec![
        ("llm.q_proj".into(), h, q),
        ("llm.k_proj".into(), h, kv),
        ("llm.o_proj".into(), q, h),
        ("llm.gate_proj".into(), h, i),
        ("llm.down_proj".into(), i, h),
        ("vision.qkv".into(), vh, 3 * vh),
        ("vision.fc1".into(), vh, vi),
        ("vision.fc2".into(), vi, vh),
    ]
}

/// Seconds per product, back to back: `reps` products queued, then one sync (the median of five
/// such rounds), as the products of a training step run. The host's cost per call counts only
/// where it outruns the GPU's.
fn time<B: Backend>(device: &B::Device, reps: usize, mut f: impl FnMut() -> Tensor<B, 2>) -> Result<f64> {
    let sync = || B::sync(device).map_err(|e| Error::Input(format!("{e:?}")));
    for _ in 0..3 {
        drop(f());
    }
    sync()?;
    let mut ts = Vec::with_capacity(5);
    for _ in 0..5 {
        let t = Instant::now();
        for _ in 0..reps {
            drop(f());
        }
        sync()?;
        ts.push(t.elapsed().as_secs_f64() / reps as f64);
    }
    ts.sort_by(|a, b| a.total_cmp(b));
    Ok(ts[ts.len() / 2])
}

/// One JSON line per (projection, token count, product).
pub fn run<B: Backend>(device: &B::Device, dtype: DType, shapes: &[(String, usize, usize)], tokens: &[usize], reps: usize) -> Result<Vec<Value>> {
    let mut out = Vec::new();
    for (name, k, n) in shapes {
        for &m in tokens {
            let x = Tensor::<B, 2>::random([m, *k], Distribution::Uniform(-1.0, 1.0), device).cast(dtype);
            let w = Tensor::<B, 2>::random([*k, *n], Distribution::Uniform(-1.0, 1.0), device).cast(dtype);
            let dy = Tensor::<B, 2>::random([m, *n], Distribution::Uniform(-1.0, 1.0), device).cast(dtype);
            let flops = 2.0 * (m * k * n) as f64;
            for (product, s) in [
                ("forward", time::<B>(device, reps, || x.clone().matmul(w.clone()))?),
                ("grad_input", time::<B>(device, reps, || dy.clone().matmul(w.clone().transpose()))?),
                ("grad_weight", time::<B>(device, reps, || x.clone().transpose().matmul(dy.clone()))?),
            ] {
                let tflops = flops / s / 1e12;
                eprintln!("[gemm] {name:<14} M={m:<5} K={k:<5} N={n:<5} {product:<11} {:8.3} ms {tflops:7.1} TFLOP/s", s * 1e3);
                out.push(json!({"bench": "gemm", "name": name, "m": m, "k": k, "n": n, "product": product,
                                "dtype": format!("{dtype:?}"), "ms": s * 1e3, "tflops": tflops}));
            }
        }
    }
    Ok(out)
}
