//! The shared modules on burn's wgpu backend, where their GPU kernels run (`src/gpu`: RMSNorm,
//! LayerNorm, attention's softmax, tanh-GELU, SwiGLU's product, each with its autodiff node in
//! `src/nn/fused.rs`), against the same modules on the CPU backend, where burn's tensor ops run:
//! outputs and every gradient, in f32. Built only with `--features wgpu`; Mesa's lavapipe runs
//! them on a CPU: `cargo test --release -p starvla-core --features wgpu --test integration gpu_modules::`.

use burn::backend::{Autodiff, NdArray, Wgpu};
use burn::module::Param;
use burn::tensor::backend::AutodiffBackend;
use burn::tensor::{Bool, Tensor, TensorData};
use starvla_core::nn::{AttentionMask, LayerNormConfig, RmsNormConfig, attention, attention_masked, gelu_tanh, silu_mul};

type Cpu = Autodiff<NdArray<f32>>;
type Gpu = Autodiff<Wgpu>;

/// Deterministic values in [-scale, scale) plus `offset`, without a random generator.
fn values(n: usize, seed: usize, scale: f32, offset: f32) -> Vec<f32> {
    (0..n).map(|i| (((i * 7919 + seed * 104_729) % 2000) as f32 / 1000.0 - 1.0) * scale + offset).collect()
}

fn tensor<B: AutodiffBackend, const D: usize>(v: &[f32], shape: [usize; D], device: &B::Device) -> Tensor<B, D> {
    Tensor::from_data(TensorData::new(v.to_vec(), shape), device).require_grad()
}

fn host<B: burn::tensor::backend::Backend, const D: usize>(t: Tensor<B, D>) -> Vec<f32> {
    t.into_data().convert::<f32>().to_vec::<f32>().unwrap()
}

/// Runs `f` on the GPU backend, checking that the kernels produced at least `min` results (not
/// burn's tensor ops, which the modules fall back to).
fn on_gpu<T>(min: u64, f: impl FnOnce() -> T) -> T {
    let before = starvla_core::gpu::fused_launches_on_this_thread();
    let out = f();
    let ran = starvla_core::gpu::fused_launches_on_this_thread() - before;
    assert!(ran >= min, "{ran} kernel results, expected at least {min}");
    out
}

/// `max |a - b| <= tol * max(1, max |b|)`.
fn assert_close(what: &str, a: &[f32], b: &[f32], tol: f32) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    let scale = b.iter().fold(1.0f32, |m, x| m.max(x.abs()));
    let worst = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(a.iter().all(|x| x.is_finite()), "{what}: non-finite values on the GPU backend");
    assert!(worst <= tol * scale, "{what}: max difference {worst} (scale {scale})");
}

/// Output, input gradient and the weight's gradient of an RMSNorm over `[rows..., width]`.
fn rms_norm_run<B: AutodiffBackend>(x: &[f32], w: &[f32], shape: [usize; 3], device: &B::Device) -> [Vec<f32>; 3] {
    let mut norm = RmsNormConfig::new(shape[2]).with_eps(1e-6).init::<B>(device);
    norm.weight = Param::from_tensor(tensor::<B, 1>(w, [shape[2]], device));
    let x = tensor::<B, 3>(x, shape, device);
    let y = norm.forward(x.clone());
    // A loss that weighs every output differently, so a wrong gradient cannot cancel.
    let weights = Tensor::<B, 3>::from_data(TensorData::new(values(y.dims().iter().product(), 9, 1.0, 0.0), shape), device);
    let grads = (y.clone() * weights).sum().backward();
    [host(y), host(x.grad(&grads).unwrap()), host(norm.weight.val().grad(&grads).unwrap())]
}

#[test]
fn rms_norm_matches_the_cpu() {
    // Widths of Qwen3's head (q/k norms), a short odd row, the 4B's hidden size, and many rows
    // (the weight gradient's sum over row chunks).
    for (k, shape) in [[2, 3, 128], [1, 5, 3], [3, 7, 100], [2, 4, 2560], [4, 301, 40]].into_iter().enumerate() {
        let n: usize = shape.iter().product();
        let x = values(n, k, 3.0, 0.0);
        let w = values(shape[2], k + 1, 0.5, 1.0);
        let cpu = rms_norm_run::<Cpu>(&x, &w, shape, &Default::default());
        let gpu = on_gpu(3, || rms_norm_run::<Gpu>(&x, &w, shape, &Default::default()));
        for (i, what) in ["output", "grad x", "grad weight"].iter().enumerate() {
            assert_close(&format!("rms_norm {shape:?} {what}"), &gpu[i], &cpu[i], 1e-5);
        }
    }
}

fn layer_norm_run<B: AutodiffBackend>(x: &[f32], affine: Option<(&[f32], &[f32])>, shape: [usize; 2], device: &B::Device) -> Vec<Vec<f32>> {
    let mut norm = LayerNormConfig::new(shape[1]).with_affine(affine.is_some()).init::<B>(device);
    if let Some((w, b)) = affine {
        norm.weight = Some(Param::from_tensor(tensor::<B, 1>(w, [shape[1]], device)));
        norm.bias = Some(Param::from_tensor(tensor::<B, 1>(b, [shape[1]], device)));
    }
    let x = tensor::<B, 2>(x, shape, device);
    let y = norm.forward(x.clone());
    let weights = Tensor::<B, 2>::from_data(TensorData::new(values(shape[0] * shape[1], 5, 1.0, 0.0), shape), device);
    let grads = (y.clone() * weights).sum().backward();
    let mut out = vec![host(y), host(x.grad(&grads).unwrap())];
    if let (Some(w), Some(b)) = (&norm.weight, &norm.bias) {
        out.push(host(w.val().grad(&grads).unwrap()));
        out.push(host(b.val().grad(&grads).unwrap()));
    }
    out
}

#[test]
fn layer_norm_matches_the_cpu() {
    // The vision tower's width; rows far from zero mean (the two-pass statistics); no affine map
    // (diffusers' AdaLayerNorm).
    for (k, (shape, offset, affine)) in [([6, 1024], 0.0, true), ([5, 77], 40.0, true), ([4, 64], 2.0, false), ([1203, 33], 1.0, true)].into_iter().enumerate()
    {
        let x = values(shape[0] * shape[1], k, 2.0, offset);
        let (w, b) = (values(shape[1], k + 3, 0.5, 1.0), values(shape[1], k + 4, 0.5, 0.0));
        let affine = affine.then_some((w.as_slice(), b.as_slice()));
        let cpu = layer_norm_run::<Cpu>(&x, affine, shape, &Default::default());
        let gpu = on_gpu(4, || layer_norm_run::<Gpu>(&x, affine, shape, &Default::default()));
        assert_eq!(cpu.len(), gpu.len());
        for (i, (g, c)) in gpu.iter().zip(&cpu).enumerate() {
            assert_close(&format!("layer_norm {shape:?} output/grads [{i}]"), g, c, 1e-4);
        }
    }
}

/// Output and the gradients of q, k, v of masked grouped-query attention.
fn attention_run<B: AutodiffBackend>(shapes: ([usize; 4], [usize; 4]), causal: bool, pad: &[usize], device: &B::Device) -> [Vec<f32>; 4] {
    let (qs, ks) = shapes;
    let q = tensor::<B, 4>(&values(qs.iter().product(), 1, 2.0, 0.0), qs, device);
    let k = tensor::<B, 4>(&values(ks.iter().product(), 2, 2.0, 0.0), ks, device);
    let v = tensor::<B, 4>(&values(ks.iter().product(), 3, 1.0, 0.0), ks, device);
    let (b, lk) = (ks[0], ks[2]);
    // Left padding: the first `pad[i]` keys of batch row i are not real tokens.
    let mask: Vec<bool> = (0..b).flat_map(|i| (0..lk).map(move |j| j >= pad[i])).collect();
    let mask = Tensor::<B, 2, Bool>::from_data(TensorData::new(mask, [b, lk]), device);
    let o = attention(q.clone(), k.clone(), v.clone(), Some(&mask), causal, None);
    let weights = Tensor::<B, 4>::from_data(TensorData::new(values(o.dims().iter().product(), 7, 1.0, 0.0), o.dims()), device);
    let grads = (o.clone() * weights).sum().backward();
    [host(o), host(q.grad(&grads).unwrap()), host(k.grad(&grads).unwrap()), host(v.grad(&grads).unwrap())]
}

#[test]
fn attention_matches_the_cpu() {
    // Grouped queries (4 heads on 2), causal with left padding (fully masked rows give zeros),
    // and a cross-attention shape (more keys than queries, no causal mask).
    let cases = [(([2, 4, 9, 16], [2, 2, 9, 16]), true, [3usize, 0]), (([2, 2, 5, 8], [2, 2, 300, 8]), false, [0, 17])];
    for (shapes, causal, pad) in cases {
        let cpu = attention_run::<Cpu>(shapes, causal, &pad, &Default::default());
        let gpu = on_gpu(2, || attention_run::<Gpu>(shapes, causal, &pad, &Default::default()));
        for (i, what) in ["output", "grad q", "grad k", "grad v"].iter().enumerate() {
            assert_close(&format!("attention {shapes:?} {what}"), &gpu[i], &cpu[i], 1e-4);
        }
        // Without autodiff (inference) the GPU backend runs the same forward through the softmax
        // kernel, with one mask shared by two calls (a model's layers).
        let plain = on_gpu(2, || attention_inference(shapes, causal, &pad));
        assert_close(&format!("attention {shapes:?} without autodiff"), &plain, &cpu[0], 1e-4);
    }
}

/// [`attention_run`]'s output on the plain wgpu backend, through one [`AttentionMask`] used twice.
fn attention_inference(shapes: ([usize; 4], [usize; 4]), causal: bool, pad: &[usize]) -> Vec<f32> {
    let device = Default::default();
    let (qs, ks) = shapes;
    let t = |seed, scale, s: [usize; 4]| Tensor::<Wgpu, 4>::from_data(TensorData::new(values(s.iter().product(), seed, scale, 0.0), s), &device);
    let (q, k, v) = (t(1, 2.0, qs), t(2, 2.0, ks), t(3, 1.0, ks));
    let (b, lk) = (ks[0], ks[2]);
    let mask: Vec<bool> = (0..b).flat_map(|i| (0..lk).map(move |j| j >= pad[i])).collect();
    let mask = AttentionMask::new(Some(Tensor::<Wgpu, 2, Bool>::from_data(TensorData::new(mask, [b, lk]), &device)), causal);
    let first = attention_masked(q.clone(), k.clone(), v.clone(), &mask, None);
    let second = attention_masked(q, k, v, &mask, None);
    assert_eq!(host(first), host(second.clone()), "the shared mask gives the same output twice");
    host(second)
}

fn activations_run<B: AutodiffBackend>(n: [usize; 2], device: &B::Device) -> [Vec<f32>; 5] {
    let x = tensor::<B, 2>(&values(n[0] * n[1], 1, 5.0, 0.0), n, device);
    let gate = tensor::<B, 2>(&values(n[0] * n[1], 2, 6.0, 0.0), n, device);
    let up = tensor::<B, 2>(&values(n[0] * n[1], 3, 2.0, 0.0), n, device);
    let weights = Tensor::<B, 2>::from_data(TensorData::new(values(n[0] * n[1], 4, 1.0, 0.0), n), device);
    let g = gelu_tanh(x.clone());
    let s = silu_mul(gate.clone(), up.clone());
    let grads = (g.clone() * weights.clone() + s.clone() * weights).sum().backward();
    [host(g), host(x.grad(&grads).unwrap()), host(s), host(gate.grad(&grads).unwrap()), host(up.grad(&grads).unwrap())]
}

#[test]
fn activations_match_the_cpu() {
    let cpu = activations_run::<Cpu>([33, 70], &Default::default());
    let gpu = on_gpu(5, || activations_run::<Gpu>([33, 70], &Default::default()));
    for (i, what) in ["gelu", "gelu grad", "silu*up", "grad gate", "grad up"].iter().enumerate() {
        assert_close(what, &gpu[i], &cpu[i], 1e-5);
    }
}

/// The MLP as the text model runs it, and graphless on the plain backend (the kernels without a
/// node).
#[test]
fn swiglu_mlp_matches_the_cpu_with_and_without_autodiff() {
    fn run<B: AutodiffBackend>(device: &B::Device) -> Vec<Vec<f32>> {
        use burn::module::AutodiffModule;
        let mlp = mlp::<B>(device);
        let x = tensor::<B, 3>(&values(2 * 5 * 24, 8, 2.0, 0.0), [2, 5, 24], device);
        let y = mlp.forward(x.clone());
        let grads = y.clone().sum().backward();
        let inner = mlp.valid().forward(x.clone().inner());
        vec![host(y), host(x.grad(&grads).unwrap()), host(mlp.up_proj.parts.base.weight.val().grad(&grads).unwrap()), host(inner)]
    }
    let (cpu, gpu) = (run::<Cpu>(&Default::default()), on_gpu(4, || run::<Gpu>(&Default::default())));
    for (i, what) in ["output", "grad x", "grad up_proj", "graphless output"].iter().enumerate() {
        assert_close(&format!("mlp {what}"), &gpu[i], &cpu[i], 1e-4);
    }
}

/// The same weights on either backend, from the host.
fn mlp<B: AutodiffBackend>(device: &B::Device) -> starvla_core::nn::SwiGluMlp<B> {
    let lin = |i: usize, o: usize, seed: usize| -> starvla_core::nn::LoraLinear<B> {
        let mut l = burn::nn::LinearConfig::new(i, o).with_bias(false).init::<B>(device);
        l.weight = Param::from_tensor(Tensor::from_data(TensorData::new(values(i * o, seed, 0.3, 0.0), [i, o]), device));
        l.into()
    };
    starvla_core::nn::SwiGluMlp { gate_proj: lin(24, 40, 20), up_proj: lin(24, 40, 21), down_proj: lin(40, 24, 22) }
}

/// Rotary embeddings on the layouts the models hand them: the projection `[B, L, H, D]` seen as
/// `[B, H, L, D]` (text), and one of q/k/v picked from a permuted `[3, ...]` tensor (vision),
/// with tables of batch B or 1.
fn rotary_run<B: AutodiffBackend>(bsz: usize, table_batch: usize, device: &B::Device) -> [Vec<f32>; 4] {
    use starvla_core::nn::{apply_rotary, apply_rotary_f32};
    let (h, l, d) = (3, 5, 8);
    let x = tensor::<B, 4>(&values(bsz * l * h * d, 1, 2.0, 0.0), [bsz, l, h, d], device);
    let cos = Tensor::<B, 3>::from_data(TensorData::new(values(table_batch * l * d, 2, 1.0, 0.0), [table_batch, l, d]), device);
    let sin = Tensor::<B, 3>::from_data(TensorData::new(values(table_batch * l * d, 3, 1.0, 0.0), [table_batch, l, d]), device);
    let y = apply_rotary(x.clone().swap_dims(1, 2), &cos, &sin);
    let qkv = tensor::<B, 4>(&values(l * 3 * h * d * bsz, 4, 2.0, 0.0), [bsz * l, 3, h, d], device);
    let picked = qkv.clone().permute([1, 2, 0, 3]).narrow(0, 1, 1).reshape([h, bsz, l, d]).swap_dims(0, 1);
    let z = apply_rotary_f32(picked, &cos, &sin);
    let wy = Tensor::<B, 4>::from_data(TensorData::new(values(y.dims().iter().product(), 5, 1.0, 0.0), y.dims()), device);
    let wz = Tensor::<B, 4>::from_data(TensorData::new(values(z.dims().iter().product(), 6, 1.0, 0.0), z.dims()), device);
    let grads = ((y.clone() * wy).sum() + (z.clone() * wz).sum()).backward();
    [host(y), host(x.grad(&grads).unwrap()), host(z), host(qkv.grad(&grads).unwrap())]
}

#[test]
fn rotary_matches_the_cpu() {
    for (bsz, table_batch) in [(2, 2), (2, 1), (1, 1)] {
        let cpu = rotary_run::<Cpu>(bsz, table_batch, &Default::default());
        let gpu = on_gpu(4, || rotary_run::<Gpu>(bsz, table_batch, &Default::default()));
        for (i, what) in ["text output", "text grad", "vision output", "vision grad"].iter().enumerate() {
            assert_close(&format!("rotary b{bsz} table {table_batch} {what}"), &gpu[i], &cpu[i], 1e-5);
        }
    }
}
