//! Scaled dot-product attention with the masks PyTorch models use: a key padding mask (HF's
//! `attention_mask`, `true` = real token) and causal masking, with grouped-query key/value heads
//! taken as they are (no `repeat_kv` copies).
//!
//! Under autodiff on the backends this build has (ndarray, CUDA, wgpu) attention is one node with
//! its own backward ([`super::attention_grad`]): the memory a layer keeps for backward is its
//! probabilities, not burn's chain of intermediate score tensors. Elsewhere it is burn's fused
//! `attention` op (flash attention on CubeCL backends where burn selects it), except on the GPU
//! backends with the modules' kernels on, where inference runs the same forward as the node.
//! A model passes one [`AttentionMask`] to all its layers, so the mask's bias is built once.

use std::any::{Any, TypeId};
use std::cell::RefCell;

use super::fused::cast;

use burn::tensor::{Bool, DType, Tensor, TensorData, backend::Backend, module, ops::AttentionModuleOptions};

use super::attention_grad;

/// Which keys each query may see: a key padding mask (HF's `attention_mask`, `[B, Lk]`, `true` =
/// real token) and/or causal masking. A model builds one per forward and hands it to every layer:
/// the additive bias the attention kernels read is then made once, at the first layer, and reused
/// (built per call it was an upload and ~6 launches per layer).
#[derive(Debug)]
pub struct AttentionMask<B: Backend> {
    key_mask: Option<Tensor<B, 2, Bool>>,
    causal: bool,
    biases: RefCell<Vec<BuiltBias>>,
}

/// A bias an [`AttentionMask`] built: `[B, Lq, Lk]` and the `Option<Tensor<X, 4>>` of the backend
/// `X` it was built on (the one under `Autodiff` for the attention node).
type BuiltBias = ([usize; 3], Box<dyn Any>);

impl<B: Backend> AttentionMask<B> {
    /// `key_mask`: `[B, Lk]`, `true` where the key is a real token; `causal`: query `i` sees keys up
    /// to `i + (Lk - Lq)` (aligned bottom-right, as with a KV cache).
    pub fn new(key_mask: Option<Tensor<B, 2, Bool>>, causal: bool) -> Self {
        Self { key_mask, causal, biases: RefCell::new(Vec::new()) }
    }

    /// The additive bias `[B, 1, Lq, Lk]` on backend `X` (see [`mask_bias`]), built at the first
    /// call for these sizes and kept; `to_x` moves the key mask to `X`.
    fn bias<X: Backend>(
        &self,
        b: usize,
        lq: usize,
        lk: usize,
        device: &X::Device,
        to_x: impl FnOnce(&Tensor<B, 2, Bool>) -> Tensor<X, 2, Bool>,
    ) -> Option<Tensor<X, 4>> {
        let dims = [b, lq, lk];
        let built = self.biases.borrow().iter().filter(|(d, _)| *d == dims).find_map(|(_, t)| t.downcast_ref::<Option<Tensor<X, 4>>>().cloned());
        if let Some(bias) = built
            && bias.as_ref().is_none_or(|t| t.device() == *device)
        {
            return bias;
        }
        let mask = self.key_mask.as_ref().map(to_x);
        let bias = mask_bias::<X>(mask.as_ref(), self.causal, b, lq, lk, device);
        self.biases.borrow_mut().push((dims, Box::new(bias.clone())));
        bias
    }
}

/// `softmax(q k^T * scale) v` per head.
///
/// - `q`: `[B, H, Lq, Dh]`, `k`: `[B, Hkv, Lk, Dh]`, `v`: `[B, Hkv, Lk, Dv]`, with `H` a multiple of
///   `Hkv`: query head `i` reads key/value head `i / (H / Hkv)` (HF's `repeat_kv` order).
/// - `key_mask`: `[B, Lk]`, `true` where the key is a real token (padding is never attended).
/// - `causal`: query `i` sees keys up to `i + (Lk - Lq)` (aligned bottom-right, as with a KV cache).
/// - `scale`: defaults to `1 / sqrt(Dh)`.
///
/// A query row that can see no key (e.g. a left-padding position under a causal mask) returns
/// zeros instead of NaN. A model calling it once per layer with the same mask should build one
/// [`AttentionMask`] and call [`attention_masked`].
pub fn attention<B: Backend>(
    q: Tensor<B, 4>,
    k: Tensor<B, 4>,
    v: Tensor<B, 4>,
    key_mask: Option<&Tensor<B, 2, Bool>>,
    causal: bool,
    scale: Option<f64>,
) -> Tensor<B, 4> {
    attention_masked(q, k, v, &AttentionMask::new(key_mask.cloned(), causal), scale)
}

/// [`attention`] with the mask built once by the caller.
///
/// Under autodiff it is one node with its own backward (backends this build names); without
/// autodiff on the GPU backends with the modules' kernels on, the same forward (its one softmax
/// kernel, key/value heads read per group): burn 0.21's `attention` op without autotune is the
/// chain of tensor ops with `repeat_kv` copies and a mask expanded to every head. Elsewhere it is
/// burn's `attention` op.
pub fn attention_masked<B: Backend>(q: Tensor<B, 4>, k: Tensor<B, 4>, v: Tensor<B, 4>, mask: &AttentionMask<B>, scale: Option<f64>) -> Tensor<B, 4> {
    let [b, h, lq, dh] = q.dims();
    let [_, hkv, lk, _] = k.dims();
    assert!(hkv > 0 && h % hkv == 0, "attention: {h} query heads for {hkv} key/value heads");
    let device = q.device();
    let scale_or_default = scale.unwrap_or(1.0 / (dh as f64).sqrt());
    if B::ad_enabled(&device) {
        match try_autodiff_node::<B>(q, k, v, mask, scale_or_default) {
            Ok(o) => return o,
            Err((q2, k2, v2)) => return composed(q2, k2, v2, mask, scale_or_default),
        }
    }
    if crate::gpu::module_kernels_run_on::<B>() {
        let k = crate::gpu::contiguous(&k).unwrap_or(k);
        let v = crate::gpu::contiguous(&v).unwrap_or(v);
        return composed(q, k, v, mask, scale_or_default);
    }
    let rep = h / hkv;
    let (k, v) = (repeat_kv(k, rep), repeat_kv(v, rep));
    // burn masks where `true`; HF keeps where `true`.
    let key_mask = mask.key_mask.as_ref().map(|m| m.clone().bool_not().reshape([b, 1, 1, lk]).expand([b, h, lq, lk]));
    module::attention(q, k, v, key_mask, None, AttentionModuleOptions { scale, softcap: None, is_causal: mask.causal })
}

/// The additive mask `[B, 1, Lq, Lk]` in f32 (0 where a query sees a key, -inf where not), or
/// `None` when nothing is masked.
fn mask_bias<B: Backend>(key_mask: Option<&Tensor<B, 2, Bool>>, causal: bool, b: usize, lq: usize, lk: usize, device: &B::Device) -> Option<Tensor<B, 4>> {
    let mut hidden: Option<Tensor<B, 4, Bool>> = key_mask.map(|m| m.clone().bool_not().reshape([b, 1, 1, lk]).expand([b, 1, lq, lk]));
    if causal {
        let offset = lk as i64 - lq as i64;
        let future: Vec<bool> = (0..lq).flat_map(|i| (0..lk).map(move |j| j as i64 > i as i64 + offset)).collect();
        let future = Tensor::<B, 2, Bool>::from_data(TensorData::new(future, [lq, lk]), device).reshape([1, 1, lq, lk]).expand([b, 1, lq, lk]);
        hidden = Some(match hidden {
            Some(m) => m.bool_or(future),
            None => future,
        });
    }
    hidden.map(|m| Tensor::<B, 4>::zeros([b, 1, lq, lk], device).cast(DType::F32).mask_fill(m, f32::NEG_INFINITY))
}

/// The same arithmetic as tensor ops (any backend): what autodiff backends this build does not
/// name run.
fn composed<B: Backend>(q: Tensor<B, 4>, k: Tensor<B, 4>, v: Tensor<B, 4>, mask: &AttentionMask<B>, scale: f64) -> Tensor<B, 4> {
    let [b, _, lq, _] = q.dims();
    let lk = k.dims()[2];
    let bias = mask.bias::<B>(b, lq, lk, &q.device(), Tensor::clone);
    attention_grad::forward(q, k, v, bias.as_ref(), scale).0
}

type Qkv<B> = (Tensor<B, 4>, Tensor<B, 4>, Tensor<B, 4>);

/// [`attention_grad::attention_autodiff`] when `B` is `Autodiff<X, C>` for a backend `X` of this
/// build and a checkpointing strategy `C`; the inputs back otherwise.
fn try_autodiff_node<B: Backend>(q: Tensor<B, 4>, k: Tensor<B, 4>, v: Tensor<B, 4>, mask: &AttentionMask<B>, scale: f64) -> Result<Tensor<B, 4>, Qkv<B>> {
    use burn::backend::Autodiff;
    use burn::backend::autodiff::checkpoint::strategy::{BalancedCheckpointing, NoCheckpointing};
    macro_rules! try_backend {
        ($x:ty, $c:ty) => {
            if TypeId::of::<B>() == TypeId::of::<Autodiff<$x, $c>>() {
                type A = Autodiff<$x, $c>;
                let (q, k, v): (Tensor<A, 4>, Tensor<A, 4>, Tensor<A, 4>) =
                    (cast(q).ok().expect("same type"), cast(k).ok().expect("same type"), cast(v).ok().expect("same type"));
                let [b, _, lq, _] = q.dims();
                let lk = k.dims()[2];
                let device = q.device();
                let bias = mask.bias::<$x>(b, lq, lk, &device, |m| cast::<Tensor<B, 2, Bool>, Tensor<A, 2, Bool>>(m.clone()).ok().expect("same type").inner());
                let o = attention_grad::attention_autodiff::<$x, $c>(q, k, v, bias.as_ref(), scale);
                return Ok(cast(o).ok().expect("same type"));
            }
        };
    }
    macro_rules! try_strategies {
        ($x:ty) => {
            try_backend!($x, NoCheckpointing);
            try_backend!($x, BalancedCheckpointing);
        };
    }
    #[cfg(feature = "ndarray")]
    try_strategies!(burn::backend::NdArray<f32>);
    #[cfg(feature = "cuda")]
    try_strategies!(burn::backend::Cuda);
    #[cfg(feature = "wgpu")]
    try_strategies!(burn::backend::Wgpu);
    let _ = (mask, scale);
    Err((q, k, v))
}

/// Repeats each of the `Hkv` key/value heads `n_rep` times: `[B, Hkv, L, D]` ->
/// `[B, Hkv * n_rep, L, D]` (HF's `repeat_kv` for grouped-query attention).
pub fn repeat_kv<B: Backend>(x: Tensor<B, 4>, n_rep: usize) -> Tensor<B, 4> {
    if n_rep == 1 {
        return x;
    }
    let [b, hkv, l, d] = x.dims();
    x.unsqueeze_dim::<5>(2).expand([b, hkv, n_rep, l, d]).reshape([b, hkv * n_rep, l, d])
}
