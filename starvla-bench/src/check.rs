//! The cuBLASLt matmul against burn's own kernels on the same inputs (CUDA only): plain, batched,
//! broadcast, transposed and odd-shaped products, and a Linear's forward and both gradients
//! through autodiff. Every case reports its largest error relative to the largest reference value.
//! Then the gradient norm's sum-of-squares kernel against the host, and the shared modules'
//! kernels (RMSNorm, LayerNorm, attention's softmax, rotary, GELU, SwiGLU) against burn's tensor
//! ops.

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
        // f32: burn's own f32 matmul (the reference) rounds like TF32 on Hopper, ~2.5e-4 from
        // cuBLASLt's strict f32 at these sizes in every call so far; bf16: within its rounding
        // (a Linear's bias added in cuBLASLt's epilogue is rounded once, burn's add twice).
        let tol = if dtype == DType::BF16 { 2e-2 } else { 5e-4 };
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
    fused_modules(&mut out);
    // A product accepted on the calling thread and refused on CubeCL's server thread leaves its
    // output unwritten: report it as a failed case of its own.
    let failed = cublas::failures();
    eprintln!("[check] products that failed on the server thread: {failed}");
    out.push(json!({"bench": "check", "case": "server-thread launches", "failures": failed, "ok": failed == 0}));
    Ok(out)
}

/// Every output and gradient of the shared modules at Qwen3-VL-4B's shapes (batch 8), flattened.
fn module_results(dtype: DType, fused: bool, inputs: &ModuleInputs) -> Vec<(&'static str, Tensor<C, 1>)> {
    use burn::module::Param;
    use starvla_core::nn::{LayerNormConfig, RmsNormConfig, apply_rotary, attention, gelu_tanh, silu_mul};
    starvla_core::gpu::set_fused_kernels(fused);
    let device = Default::default();
    let leaf = |t: &Tensor<C, 4>| Tensor::<AC, 4>::from_inner(t.clone().cast(dtype)).require_grad();
    let param = |t: &Tensor<C, 1>| Param::from_tensor(Tensor::<AC, 1>::from_inner(t.clone().cast(dtype)).require_grad());
    let flat = |t: Tensor<C, 4>| t.cast(DType::F32).flatten::<1>(0, 3);
    let flat1 = |t: Tensor<C, 1>| t.cast(DType::F32);
    let mut out = Vec::new();
    // A loss weighing every output differently.
    let loss = |y: &Tensor<AC, 4>| (y.clone().cast(DType::F32) * Tensor::<AC, 4>::from_inner(inputs.loss_weights(y.dims()))).sum();

    let mut norm = RmsNormConfig::new(2560).init::<AC>(&device);
    norm.weight = param(&inputs.norm_weight);
    let x = leaf(&inputs.hidden);
    let y = norm.forward(x.clone());
    let g = loss(&y).backward();
    out.push(("RMSNorm output", flat(y.inner())));
    out.push(("RMSNorm grad x", flat(x.grad(&g).unwrap())));
    out.push(("RMSNorm grad weight", flat1(norm.weight.val().grad(&g).unwrap())));

    let mut ln = LayerNormConfig::new(1024).with_eps(1e-6).init::<AC>(&device);
    ln.weight = Some(param(&inputs.ln_weight));
    ln.bias = Some(param(&inputs.ln_bias));
    let x = leaf(&inputs.vision);
    let y = ln.forward(x.clone());
    let g = loss(&y).backward();
    out.push(("LayerNorm output", flat(y.inner())));
    out.push(("LayerNorm grad x", flat(x.grad(&g).unwrap())));
    out.push(("LayerNorm grad weight", flat1(ln.weight.as_ref().unwrap().val().grad(&g).unwrap())));
    out.push(("LayerNorm grad bias", flat1(ln.bias.as_ref().unwrap().val().grad(&g).unwrap())));

    // Queries as the text model hands them: the projection [B, L, H, D] seen as [B, H, L, D].
    let (q, k, v) = (leaf(&inputs.q), leaf(&inputs.k), leaf(&inputs.v));
    let (cos, sin) = (Tensor::<AC, 3>::from_inner(inputs.cos.clone()), Tensor::<AC, 3>::from_inner(inputs.sin.clone()));
    let qr = apply_rotary(q.clone().swap_dims(1, 2), &cos, &sin);
    let kr = apply_rotary(k.clone().swap_dims(1, 2), &cos, &sin);
    let mask = Tensor::<AC, 2, burn::tensor::Bool>::from_inner(inputs.key_mask.clone());
    let o = attention(qr, kr, v.clone().swap_dims(1, 2), Some(&mask), true, None);
    let g = loss(&o).backward();
    out.push(("rotary + attention output", flat(o.inner())));
    out.push(("rotary + attention grad q", flat(q.grad(&g).unwrap())));
    out.push(("rotary + attention grad k", flat(k.grad(&g).unwrap())));
    out.push(("attention grad v", flat(v.grad(&g).unwrap())));

    let (a, gate, up) = (leaf(&inputs.act), leaf(&inputs.gate), leaf(&inputs.up));
    let y = gelu_tanh(a.clone());
    let s = silu_mul(gate.clone(), up.clone());
    let g = (loss(&y) + loss(&s)).backward();
    out.push(("GELU(tanh) output", flat(y.inner())));
    out.push(("GELU(tanh) grad", flat(a.grad(&g).unwrap())));
    out.push(("silu(gate) * up output", flat(s.inner())));
    out.push(("silu(gate) * up grad gate", flat(gate.grad(&g).unwrap())));
    out.push(("silu(gate) * up grad up", flat(up.grad(&g).unwrap())));
    out
}

/// The inputs of [`module_results`], drawn once (f32).
struct ModuleInputs {
    hidden: Tensor<C, 4>,
    norm_weight: Tensor<C, 1>,
    vision: Tensor<C, 4>,
    ln_weight: Tensor<C, 1>,
    ln_bias: Tensor<C, 1>,
    q: Tensor<C, 4>,
    k: Tensor<C, 4>,
    v: Tensor<C, 4>,
    cos: Tensor<C, 3>,
    sin: Tensor<C, 3>,
    key_mask: Tensor<C, 2, burn::tensor::Bool>,
    act: Tensor<C, 4>,
    gate: Tensor<C, 4>,
    up: Tensor<C, 4>,
    weights: std::cell::RefCell<Vec<([usize; 4], Tensor<C, 4>)>>,
}

impl ModuleInputs {
    fn new() -> Self {
        let device = Default::default();
        let r = |shape: [usize; 4], lo: f64, hi: f64| Tensor::<C, 4>::random(shape, Distribution::Uniform(lo, hi), &device);
        let r1 = |n: usize, lo: f64, hi: f64| Tensor::<C, 1>::random([n], Distribution::Uniform(lo, hi), &device);
        let (b, l) = (8, 150);
        // Left padding of 0..35 tokens per row (the causal mask then leaves some rows no key).
        let mask: Vec<bool> = (0..b).flat_map(|i| (0..l).map(move |j| j >= i * 5)).collect();
        let angles = Tensor::<C, 3>::random([b, l, 128], Distribution::Uniform(-3.0, 3.0), &device);
        Self {
            hidden: r([8, 150, 1, 2560], -3.0, 3.0),
            norm_weight: r1(2560, 0.5, 1.5),
            vision: r([1, 1, 3136, 1024], -2.0, 4.0),
            ln_weight: r1(1024, 0.5, 1.5),
            ln_bias: r1(1024, -0.5, 0.5),
            q: r([b, l, 32, 128], -2.0, 2.0),
            k: r([b, l, 8, 128], -2.0, 2.0),
            v: r([b, l, 8, 128], -1.0, 1.0),
            cos: angles.clone().cos(),
            sin: angles.sin(),
            key_mask: Tensor::from_data(burn::tensor::TensorData::new(mask, [b, l]), &device),
            act: r([1, 1, 3136, 4096], -4.0, 4.0),
            gate: r([1, 1, 1200, 9728], -6.0, 6.0),
            up: r([1, 1, 1200, 9728], -2.0, 2.0),
            weights: Default::default(),
        }
    }

    /// The same loss weights for every run at a shape.
    fn loss_weights(&self, shape: [usize; 4]) -> Tensor<C, 4> {
        let mut w = self.weights.borrow_mut();
        if let Some((_, t)) = w.iter().find(|(s, _)| *s == shape) {
            return t.clone();
        }
        let t = Tensor::<C, 4>::random(shape, Distribution::Uniform(-1.0, 1.0), &Default::default());
        w.push((shape, t.clone()));
        t
    }
}

/// The modules' kernels against burn's tensor ops: in bf16, both against burn's ops in f32 on the
/// same inputs (the kernels compute in f32 and round once, so their error should be at most
/// burn's); in f32, the kernels against burn's ops directly.
fn fused_modules(out: &mut Vec<Value>) {
    let before = starvla_core::gpu::fused_kernels();
    let inputs = ModuleInputs::new();
    let reference = module_results(DType::F32, false, &inputs);
    let ours_f32 = module_results(DType::F32, true, &inputs);
    let burn_bf16 = module_results(DType::BF16, false, &inputs);
    let ours_bf16 = module_results(DType::BF16, true, &inputs);
    starvla_core::gpu::set_fused_kernels(before);
    for (i, (name, r)) in reference.iter().enumerate() {
        let e32 = rel_err(ours_f32[i].1.clone(), r.clone());
        let e_ours = rel_err(ours_bf16[i].1.clone(), r.clone());
        let e_burn = rel_err(burn_bf16[i].1.clone(), r.clone());
        // f32: within the products' own differences (where cuBLASLt declines a layout burn's f32
        // matmul runs, and the products above show it ~3e-4 from cuBLASLt's strict f32: TF32-sized).
        let ok = e32 <= 5e-4 && e_ours <= 1.5 * e_burn + 2e-3;
        eprintln!("[check] kernels {name:<28} f32 rel. error {e32:.2e}; bf16 against f32: kernels {e_ours:.2e}, burn's ops {e_burn:.2e}");
        out.push(json!({"bench": "check", "case": format!("kernel: {name}"), "dtype": "F32 and BF16", "rel_err": e32,
                        "bf16_rel_err": e_ours, "burn_bf16_rel_err": e_burn, "ok": ok}));
    }
}
