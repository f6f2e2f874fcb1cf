//! The cuBLASLt matmul against burn's own kernels on the same inputs (CUDA only): plain, batched,
//! broadcast, transposed and odd-shaped products, and a Linear's forward and both gradients
//! through autodiff. Every case reports its largest error relative to the largest reference value.
//! Then the gradient norm's sum-of-squares kernel against the host.

use burn::backend::Autodiff;
use burn::module::Module;
use burn::nn::LinearConfig;
use burn::tensor::backend::Backend;
use burn::tensor::{DType, Distribution, Tensor};
use serde_json::{Value, json};
use starvla_core::Result;
use starvla_core::gpu::cublas;

type C = burn::backend::Cuda;
type AC = Autodiff<C>;

fn rel_err<const D: usize>(a: Tensor<C, D>, b: Tensor<C, D>) -> f64 {
    let a = a.cast(DType::F32).into_data().to_vec::<f32>().unwrap_or_default();
    let b = b.cast(DType::F32).into_data().to_vec::<f32>().unwrap_or_default();
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-30) as f64;
    a.iter().zip(&b).map(|(x, y)| (x - y).abs() as f64).fold(0.0, f64::max) / scale
}

/// Runs `f` once with burn's kernels and once with cuBLASLt.
fn both<const D: usize>(f: impl Fn() -> Tensor<C, D>) -> (Tensor<C, D>, Tensor<C, D>, u64) {
    cublas::uninstall();
    let reference = f();
    cublas::install();
    let before = cublas::counts().0;
    let ours = f();
    let _ = C::sync(&Default::default());
    (ours, reference, cublas::counts().0 - before)
}

fn rand<const D: usize>(shape: [usize; D], dtype: DType) -> Tensor<C, D> {
    Tensor::<C, D>::random(shape, Distribution::Uniform(-1.0, 1.0), &Default::default()).cast(dtype)
}

/// One JSON line per case; `ok` when the error is within the dtype's rounding.
pub fn run() -> Result<Vec<Value>> {
    let mut out = Vec::new();
    for dtype in [DType::BF16, DType::F32] {
        let tol = if dtype == DType::BF16 { 2e-2 } else { 1e-4 };
        let mut case = |name: &str, (a, b, taken): (Tensor<C, 4>, Tensor<C, 4>, u64)| {
            let e = rel_err(a, b);
            eprintln!("[check] {dtype:?} {name:<34} rel. error {e:.2e} ({taken} cuBLASLt calls)");
            out.push(json!({"bench": "check", "case": name, "dtype": format!("{dtype:?}"), "rel_err": e, "cublas_calls": taken, "ok": e <= tol}));
        };
        let x = rand([1, 1, 257, 1024], dtype);
        let w = rand([1, 1, 1024, 3072], dtype);
        case("2-D 257x1024x3072", both(|| x.clone().matmul(w.clone())));
        let xb = rand([2, 4, 137, 1024], dtype);
        let shared = rand([1, 1, 1024, 512], dtype);
        case("batch x shared weight (folded)", both(|| xb.clone().matmul(shared.clone())));
        let q = rand([2, 16, 137, 128], dtype);
        let k = rand([2, 16, 137, 128], dtype);
        case("attention q k^T (batched, transposed)", both(|| q.clone().matmul(k.clone().swap_dims(2, 3))));
        let p = rand([2, 16, 137, 137], dtype);
        case("attention p v (batched)", both(|| p.clone().matmul(k.clone())));
        let kv = rand([2, 1, 137, 128], dtype);
        case("broadcast batch (GQA-style)", both(|| q.clone().matmul(kv.clone().swap_dims(2, 3))));
        let xt = rand([1, 1, 300, 1024], dtype);
        let dy = rand([1, 1, 300, 64], dtype);
        case("transposed lhs (dW = X^T dY)", both(|| xt.clone().swap_dims(2, 3).matmul(dy.clone())));
        let odd_a = rand([3, 1, 1, 7], dtype);
        let odd_b = rand([3, 1, 7, 5], dtype);
        case("odd shapes 1x7x5, batch 3", both(|| odd_a.clone().matmul(odd_b.clone())));
        let narrow = rand([1, 4, 200, 96], dtype);
        let rhs = rand([1, 4, 96, 40], dtype);
        case("narrowed (offset) lhs", both(|| narrow.clone().narrow(2, 3, 150).matmul(rhs.clone())));

        // A Linear through autodiff: output and both gradients.
        let device = Default::default();
        let lin = LinearConfig::new(640, 1152).init::<AC>(&device);
        let lin = starvla_models::qwen3_vl::weights::cast_module(lin, dtype);
        let xin = Tensor::<AC, 3>::random([4, 33, 640], Distribution::Uniform(-1.0, 1.0), &device).cast(dtype).require_grad();
        let grads = |on: bool| {
            if on {
                cublas::install();
            } else {
                cublas::uninstall();
            }
            let y = lin.forward(xin.clone());
            let g = y.clone().cast(DType::F32).square().sum().backward();
            let gx = xin.grad(&g).expect("x grad");
            let gw = lin.weight.val().grad(&g).expect("w grad");
            (y.inner(), gx, gw)
        };
        let (y0, gx0, gw0) = grads(false);
        let before = cublas::counts().0;
        let (y1, gx1, gw1) = grads(true);
        let taken = cublas::counts().0 - before;
        for (name, e) in [("Linear forward (autodiff)", rel_err(y1, y0)), ("Linear grad input", rel_err(gx1, gx0)), ("Linear grad weight", rel_err(gw1, gw0))] {
            eprintln!("[check] {dtype:?} {name:<34} rel. error {e:.2e} ({taken} cuBLASLt calls in all three)");
            out.push(json!({"bench": "check", "case": name, "dtype": format!("{dtype:?}"), "rel_err": e, "cublas_calls": taken, "ok": e <= tol}));
        }
        let _ = lin.num_params();
    }
    cublas::install();
    // The gradient norm's sum of squares (f32 accumulation, one launch per tensor) against the
    // host's f64 sum of the same values; burn's `square().sum()` in the tensor's dtype beside it.
    for dtype in [DType::BF16, DType::F32] {
        let lens = [1usize, 7, 255, 4097, 1 << 20, 3_000_001, 25_000_000];
        let ts: Vec<Tensor<C, 1>> = lens.iter().map(|&n| rand([n], dtype)).collect();
        let host_sum = |t: &Tensor<C, 1>| -> f64 {
            t.clone().cast(DType::F32).into_data().to_vec::<f32>().unwrap_or_default().iter().map(|x| (*x as f64) * (*x as f64)).sum()
        };
        let host: f64 = ts.iter().map(host_sum).sum();
        let read = |t: Tensor<C, 1>| t.cast(DType::F32).into_data().to_vec::<f32>().ok().and_then(|v| v.first().copied()).map(f64::from);
        let ours = starvla_core::gpu::sum_of_squares(&ts).and_then(read);
        let burn_sum = ts.iter().map(|t| t.clone().square().sum()).reduce(|a, b| a + b).and_then(read);
        let e = |x: Option<f64>| x.map_or(f64::INFINITY, |x| (x - host).abs() / host);
        let (ours_e, burn_e) = (e(ours), e(burn_sum));
        eprintln!("[check] {dtype:?} sum of squares of {} tensors     rel. error {ours_e:.2e} (burn's square().sum(): {burn_e:.2e})", lens.len());
        out.push(json!({"bench": "check", "case": "sum of squares (gradient norm)", "dtype": format!("{dtype:?}"), "rel_err": ours_e,
                        "burn_square_sum_rel_err": burn_e, "ok": ours_e <= 1e-5}));
    }
    // A product accepted on the calling thread and refused on CubeCL's server thread leaves its
    // output unwritten: report it as a failed case of its own.
    let failed = cublas::failures();
    eprintln!("[check] products that failed on the server thread: {failed}");
    out.push(json!({"bench": "check", "case": "server-thread launches", "failures": failed, "ok": failed == 0}));
    Ok(out)
}
