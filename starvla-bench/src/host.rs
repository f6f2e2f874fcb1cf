//! The host's cost of one operation, by kind: what a forward that the host cannot queue fast
//! enough (`forward_queued_s_median` close to `forward_s_median`) is made of. Each kind runs
//! `reps` times on small tensors (the GPU's share is negligible) without a synchronisation in
//! between; "queued" is the time until the loop returned, "total" includes the final
//! synchronisation. One JSON line per kind.

use std::time::Instant;

use burn::nn::LinearConfig;
use burn::tensor::{DType, Distribution, Tensor, TensorData, backend::Backend};
use serde_json::{Value, json};
use starvla_core::nn::RmsNormConfig;
use starvla_core::{Error, Result};

fn sync<B: Backend>(device: &B::Device) -> Result<()> {
    B::sync(device).map_err(|e| Error::Input(format!("{e:?}")))
}

/// Microseconds per call, queued and total (medians of 5 rounds after a warm-up round).
fn per_call<B: Backend, T>(device: &B::Device, reps: usize, mut f: impl FnMut() -> T) -> Result<(f64, f64)> {
    let mut rounds = Vec::new();
    for round in 0..6 {
        sync::<B>(device)?;
        let t = Instant::now();
        let mut keep = Vec::with_capacity(reps);
        for _ in 0..reps {
            keep.push(f());
        }
        let queued = t.elapsed().as_secs_f64();
        sync::<B>(device)?;
        let total = t.elapsed().as_secs_f64();
        drop(keep);
        if round > 0 {
            rounds.push((queued * 1e6 / reps as f64, total * 1e6 / reps as f64));
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Ok((median(rounds.iter().map(|r| r.0).collect()), median(rounds.iter().map(|r| r.1).collect())))
}

pub fn run<B: Backend>(device: &B::Device, dtype: DType, reps: usize) -> Result<Vec<Value>> {
    let x = Tensor::<B, 2>::random([8, 64], Distribution::Uniform(-1.0, 1.0), device).cast(dtype);
    let y = Tensor::<B, 2>::random([8, 64], Distribution::Uniform(-1.0, 1.0), device).cast(dtype);
    let w = Tensor::<B, 2>::random([64, 64], Distribution::Uniform(-1.0, 1.0), device).cast(dtype);
    let linear = LinearConfig::new(64, 64).init::<B>(device);
    let linear = burn::nn::Linear { weight: linear.weight.map(|p| p.cast(dtype)), bias: linear.bias.map(|b| b.map(|p| p.cast(dtype))) };
    let norm = RmsNormConfig::new(64).init::<B>(device);
    let norm = starvla_core::nn::RmsNorm { weight: norm.weight.map(|p| p.cast(dtype)), ..norm };
    let x3 = x.clone().reshape([2, 4, 64]);
    let mut out = Vec::new();
    let mut record = |kind: &str, (queued, total): (f64, f64)| {
        eprintln!("[host] {kind:<40} queued {queued:7.1} us, total {total:7.1} us per call");
        out.push(json!({"bench": "host", "kind": kind, "reps": reps, "queued_us": queued, "total_us": total}));
    };
    record("add (one kernel)", per_call::<B, _>(device, reps, || x.clone() + y.clone())?);
    record("mul_scalar (one kernel)", per_call::<B, _>(device, reps, || x.clone().mul_scalar(0.5))?);
    record("swap_dims (a view, no kernel)", per_call::<B, _>(device, reps, || x3.clone().swap_dims(0, 1))?);
    record("swap_dims + reshape (a copy kernel)", per_call::<B, _>(device, reps, || x3.clone().swap_dims(0, 1).reshape([4, 128]))?);
    record("contiguous copy of a transpose", per_call::<B, _>(device, reps, || x3.clone().swap_dims(1, 2).reshape([2, 256]))?);
    record("zeros", per_call::<B, _>(device, reps, || Tensor::<B, 2>::zeros([8, 64], device))?);
    record("from_data (512 floats)", per_call::<B, _>(device, reps, || Tensor::<B, 2>::from_data(TensorData::new(vec![0.5f32; 512], [8, 64]), device))?);
    record("matmul [8,64]x[64,64]", per_call::<B, _>(device, reps, || x.clone().matmul(w.clone()))?);
    record("nn::Linear with bias (matmul + add)", per_call::<B, _>(device, reps, || linear.forward(x.clone()))?);
    record("RmsNorm (its kernel on the GPU)", per_call::<B, _>(device, reps, || norm.forward(x3.clone()))?);
    record("softmax over the last axis (tensor ops)", per_call::<B, _>(device, reps, || burn::tensor::activation::softmax(x.clone(), 1))?);
    Ok(out)
}
