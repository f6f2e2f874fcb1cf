//! The kernels of `src/gpu` on burn's wgpu backend, against the host (f32: wgpu has no bf16).
//! Built only with `--features wgpu`; any Vulkan adapter runs them, Mesa's lavapipe on a CPU
//! included: `cargo test --release -p starvla-core --features wgpu --test integration gpu_kernels::`.

use burn::backend::Wgpu;
use burn::tensor::{Tensor, TensorData};
use starvla_core::gpu;

type W = Wgpu;

/// Deterministic values in [-1, 1) without a random generator.
fn values(n: usize, seed: usize) -> Vec<f32> {
    (0..n).map(|i| ((i * 7919 + seed * 104_729) % 2000) as f32 / 1000.0 - 1.0).collect()
}

#[test]
fn sum_of_squares_matches_the_host() {
    let device = Default::default();
    // Lengths below, at and above one cube's units, and long enough for many cubes (grid stride).
    let lens = [1usize, 7, 255, 256, 4097, 100_003, 1 << 20, 3_000_001];
    let hosts: Vec<Vec<f32>> = lens.iter().enumerate().map(|(k, &n)| values(n, k)).collect();
    let tensors: Vec<Tensor<W, 1>> = hosts.iter().map(|h| Tensor::from_data(TensorData::new(h.clone(), [h.len()]), &device)).collect();
    let want: f64 = hosts.iter().flatten().map(|x| f64::from(*x) * f64::from(*x)).sum();
    let got = gpu::sum_of_squares(&tensors).expect("wgpu is a CubeCL backend");
    let got = f64::from(got.into_data().to_vec::<f32>().unwrap()[0]);
    assert!((got - want).abs() / want < 1e-5, "sum of squares {got}, host {want}");
    // Each tensor alone too (one cube for the short ones).
    for (h, t) in hosts.iter().zip(&tensors) {
        let want: f64 = h.iter().map(|x| f64::from(*x) * f64::from(*x)).sum();
        let got = f64::from(gpu::sum_of_squares(std::slice::from_ref(t)).unwrap().into_data().to_vec::<f32>().unwrap()[0]);
        assert!((got - want).abs() <= 1e-5 * want.max(1e-30), "length {}: {got} vs {want}", h.len());
    }
    // More tensors than one launch takes (groups of 16 of similar lengths, and a shorter last
    // group), in an order the grouping sorts, with empty ones among them.
    let lens: Vec<usize> = (0..41).map(|i| [0usize, 3, 129, 5000, 70_001][i % 5] + i * 31).collect();
    let hosts: Vec<Vec<f32>> = lens.iter().enumerate().map(|(k, &n)| values(n, k + 10)).collect();
    let tensors: Vec<Tensor<W, 1>> = hosts.iter().map(|h| Tensor::from_data(TensorData::new(h.clone(), [h.len()]), &device)).collect();
    let want: f64 = hosts.iter().flatten().map(|x| f64::from(*x) * f64::from(*x)).sum();
    let got = f64::from(gpu::sum_of_squares(&tensors).unwrap().into_data().to_vec::<f32>().unwrap()[0]);
    assert!((got - want).abs() / want < 1e-5, "41 tensors: {got}, host {want}");
}

/// `torch.optim.AdamW` on the host in f64, for one step from the given moments.
#[allow(clippy::too_many_arguments)]
fn adamw_host(p: &[f32], g: &[f32], m: &[f32], v: &[f32], s: gpu::AdamWStep, clip: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (b1, b2) = (f64::from(s.beta1), f64::from(s.beta2));
    let bc1 = 1.0 - b1.powi(s.t as i32);
    let bc2 = 1.0 - b2.powi(s.t as i32);
    let (lr, eps, wd) = (f64::from(s.lr), f64::from(s.eps), f64::from(s.weight_decay));
    let mut out = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..p.len() {
        let gi = f64::from(g[i]) * clip;
        let mi = b1 * f64::from(m[i]) + (1.0 - b1) * gi;
        let vi = b2 * f64::from(v[i]) + (1.0 - b2) * gi * gi;
        let pi = f64::from(p[i]) * (1.0 - lr * wd) - lr * (mi / bc1) / ((vi / bc2).sqrt() + eps);
        out.0.push(pi);
        out.1.push(mi);
        out.2.push(vi);
    }
    out
}

#[test]
fn fused_adamw_matches_the_host() {
    let device = Default::default();
    let n = 10_007;
    let t = |v: &[f32]| Tensor::<W, 1>::from_data(TensorData::new(v.to_vec(), [v.len()]), &device);
    let read = |t: &Tensor<W, 1>| t.clone().into_data().to_vec::<f32>().unwrap();
    let (p, g) = (values(n, 1), values(n, 2));
    let m: Vec<f32> = values(n, 3).iter().map(|x| x * 0.1).collect();
    let v: Vec<f32> = values(n, 4).iter().map(|x| x * x * 0.01).collect();
    let step = gpu::AdamWStep { lr: 1e-3, beta1: 0.9, beta2: 0.95, eps: 1e-8, weight_decay: 0.1, t: 3 };
    let close = |what: &str, got: &[f32], want: &[f64]| {
        for (i, (a, b)) in got.iter().zip(want).enumerate() {
            assert!((f64::from(*a) - b).abs() <= 1e-6 * (1.0 + b.abs()), "{what}[{i}]: {a} vs {b}");
        }
    };
    for with_master in [false, true] {
        let (tp, tg, tm, tv) = (t(&p), t(&g), t(&m), t(&v));
        let master = with_master.then(|| t(&p));
        let clip = t(&[0.5]);
        let out = gpu::fused_adamw(&tg, &clip, &tm, &tv, master.as_ref(), &tp, step).expect("wgpu runs the fused kernel");
        let (want_p, want_m, want_v) = adamw_host(&p, &g, &m, &v, step, 0.5);
        close("parameter", &read(&out), &want_p);
        close("m", &read(&tm), &want_m);
        close("v", &read(&tv), &want_v);
        if let Some(master) = &master {
            close("master", &read(master), &want_p);
        }
        // The parameter passed in is read, never written.
        assert_eq!(read(&tp), p);
    }
    // A non-finite clipping factor (a NaN gradient norm) changes nothing.
    let (tp, tg, tm, tv) = (t(&p), t(&g), t(&m), t(&v));
    let out = gpu::fused_adamw(&tg, &t(&[f32::NAN]), &tm, &tv, None, &tp, step).unwrap();
    assert_eq!(read(&out), p);
    assert_eq!(read(&tm), m);
    assert_eq!(read(&tv), v);
}
