//! Attention with its own backward pass under burn's autodiff.
//!
//! burn 0.21's autodiff runs `module::attention` as a chain of tensor ops (`attention_fallback`),
//! and keeps what each link needs: the scores, their masked copies, the softmax's exponentials and
//! sums, the probabilities, and the repeated keys and values of grouped-query attention. Here the
//! forward is the same arithmetic (scores in f32, a NaN-safe softmax) and the saved state is the
//! probabilities `P` plus the query, key and value; the backward is
//! `dV = P^T dO`, `dS = P * (dP - rowsum(dP * P))` with `dP = dO V^T`, `dQ = s dS K`,
//! `dK = s dS^T Q`. Grouped-query heads are never repeated: the `rep` query heads of one key/value
//! head are stacked along the query axis, so one product per group serves them all and the
//! gradients of K and V come out summed over the group.

use burn::backend::Autodiff;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::tensor::backend::{Backend, BackendTypes};
use burn::tensor::{DType, Tensor, TensorPrimitive};

/// `softmax(s q k^T + bias) v` with grouped query heads: `q` `[B, H, Lq, D]`, `k` `[B, Hkv, Lk, D]`,
/// `v` `[B, Hkv, Lk, Dv]`, `bias` `[B, 1, Lq, Lk]` (f32, 0 or -inf), H a multiple of Hkv.
/// Returns the output `[B, H, Lq, Dv]` and the probabilities `[B, Hkv, rep * Lq, Lk]` (the
/// input dtype).
pub fn forward<B: Backend>(q: Tensor<B, 4>, k: Tensor<B, 4>, v: Tensor<B, 4>, bias: Option<&Tensor<B, 4>>, scale: f64) -> (Tensor<B, 4>, Tensor<B, 4>) {
    let [b, h, lq, d] = q.dims();
    let [_, hkv, lk, _] = k.dims();
    let dv = v.dims()[3];
    let rep = h / hkv;
    let dtype = q.dtype();
    let qg = q.reshape([b, hkv, rep * lq, d]);
    let scores = qg.matmul(k.swap_dims(2, 3));
    // One kernel on the GPU backends (scale, bias, softmax, rounding).
    if let Some(p) = crate::gpu::attention_softmax(&scores, bias, lq, scale) {
        let o = p.clone().matmul(v).reshape([b, h, lq, dv]);
        return (o, p);
    }
    let mut s = scores.cast(DType::F32).mul_scalar(scale);
    if let Some(bias) = bias {
        s = (s.reshape([b, hkv, rep, lq, lk]) + bias.clone().reshape([b, 1, 1, lq, lk])).reshape([b, hkv, rep * lq, lk]);
    }
    // A row that sees no key (left padding under the causal mask) gives zeros, not NaN.
    let m = s.clone().max_dim(3).clamp_min(f32::MIN);
    let e = (s - m).exp();
    let z = e.clone().sum_dim(3).clamp_min(f32::MIN_POSITIVE);
    let p = (e / z).cast(dtype);
    let o = p.clone().matmul(v).reshape([b, h, lq, dv]);
    (o, p)
}

#[derive(Debug)]
struct AttentionBackward;

static NODES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// How many attention calls became one autodiff node (the rest ran as tensor ops).
pub fn nodes_built() -> u64 {
    NODES.load(std::sync::atomic::Ordering::Relaxed)
}

/// What the backward pass reads: Q (grouped), K, V, P, and the scale.
type State<B> = (
    <B as BackendTypes>::FloatTensorPrimitive,
    <B as BackendTypes>::FloatTensorPrimitive,
    <B as BackendTypes>::FloatTensorPrimitive,
    <B as BackendTypes>::FloatTensorPrimitive,
    f64,
);

fn wrap<B: Backend, const D: usize>(p: B::FloatTensorPrimitive) -> Tensor<B, D> {
    Tensor::from_primitive(TensorPrimitive::Float(p))
}

fn unwrap<B: Backend, const D: usize>(t: Tensor<B, D>) -> B::FloatTensorPrimitive {
    t.into_primitive().tensor()
}

impl<B: Backend> Backward<B, 3> for AttentionBackward {
    type State = State<B>;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_q, node_k, node_v] = ops.parents;
        let grad: Tensor<B, 4> = wrap(grads.consume::<B>(&ops.node));
        let (qg, k, v, p, scale) = ops.state;
        let (qg, k, v, p): (Tensor<B, 4>, Tensor<B, 4>, Tensor<B, 4>, Tensor<B, 4>) = (wrap(qg), wrap(k), wrap(v), wrap(p));
        let [b, h, lq, dv] = grad.dims();
        let [_, hkv, rows, _] = qg.dims();
        let dtype = p.dtype();
        let dog = grad.reshape([b, hkv, rows, dv]);
        if let Some(node) = node_v {
            grads.register::<B>(node.id, unwrap(p.clone().swap_dims(2, 3).matmul(dog.clone())));
        }
        if node_q.is_none() && node_k.is_none() {
            return;
        }
        let dp = dog.matmul(v.swap_dims(2, 3));
        let ds = crate::gpu::softmax_backward(&p, &dp, scale).unwrap_or_else(|| {
            let (dp, pf) = (dp.cast(DType::F32), p.cast(DType::F32));
            (pf.clone() * (dp.clone() - (dp * pf).sum_dim(3))).mul_scalar(scale).cast(dtype)
        });
        if let Some(node) = node_q {
            let dq = ds.clone().matmul(k).reshape([b, h, lq, qg.dims()[3]]);
            grads.register::<B>(node.id, unwrap(dq));
        }
        if let Some(node) = node_k {
            grads.register::<B>(node.id, unwrap(ds.swap_dims(2, 3).matmul(qg)));
        }
    }
}

/// [`forward`] as one autodiff node (see the module docs). `bias` carries no gradient.
pub fn attention_autodiff<B: Backend, C: CheckpointStrategy>(
    q: Tensor<Autodiff<B, C>, 4>,
    k: Tensor<Autodiff<B, C>, 4>,
    v: Tensor<Autodiff<B, C>, 4>,
    bias: Option<&Tensor<B, 4>>,
    scale: f64,
) -> Tensor<Autodiff<B, C>, 4> {
    NODES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let [b, h, lq, d] = q.dims();
    let hkv = k.dims()[1];
    let (qa, ka, va) = (unwrap(q), unwrap(k), unwrap(v));
    let qi: Tensor<B, 4> = wrap(qa.primitive.clone());
    let (ki, vi): (Tensor<B, 4>, Tensor<B, 4>) = (wrap(ka.primitive.clone()), wrap(va.primitive.clone()));
    // Contiguous keys and values: the products with them then all go to cuBLASLt.
    let ki = crate::gpu::contiguous(&ki).unwrap_or(ki);
    let vi = crate::gpu::contiguous(&vi).unwrap_or(vi);
    let (o, p) = forward(qi.clone(), ki.clone(), vi.clone(), bias, scale);
    let out = match AttentionBackward.prepare::<C>([qa.node.clone(), ka.node.clone(), va.node.clone()]).compute_bound().stateful() {
        OpsKind::Tracked(prep) => {
            let qg = qi.reshape([b, hkv, (h / hkv) * lq, d]);
            prep.finish((unwrap(qg), unwrap(ki), unwrap(vi), unwrap(p), scale), unwrap(o))
        }
        OpsKind::UnTracked(prep) => prep.finish(unwrap(o)),
    };
    wrap(out)
}
