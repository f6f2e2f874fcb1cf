//! The gated delta rule of Gated DeltaNet (HF `torch_chunk_gated_delta_rule` /
//! `torch_recurrent_gated_delta_rule`, the FLA kernels' reference), in f32 whatever the input
//! dtype, as HF computes it.
//!
//! Per head, with a state `S` `[dk, dv]`, decay `g_t <= 0` and write strength `beta_t`:
//! `S_t = exp(g_t) S_{t-1} + k_t (beta_t (v_t - exp(g_t) S_{t-1}^T k_t))^T`, `o_t = S_t^T q_t / sqrt(dk)`.
//!
//! - [`recurrent`] is that recurrence step by step (decoding, one token at a time).
//! - [`chunked`] is its parallel form for training and prefill: within chunks of
//!   [`CHUNK`] tokens the recurrence is a unit lower-triangular system (HF solves it row by row,
//!   63 dependent steps); here its inverse comes from [`unit_lower_inverse`] in log2(chunk)
//!   batched block steps, the same values without the sequential loop. Across chunks the state
//!   carries as in HF.

use burn::tensor::{DType, Int, Tensor, TensorData, backend::Backend};

/// HF's chunk size.
pub const CHUNK: usize = 64;

/// The inputs of one layer's delta rule, heads already expanded to the value heads.
#[derive(Debug, Clone)]
pub struct DeltaInputs<B: Backend> {
    /// `[B, H, L, dk]`, L2-normalised.
    pub query: Tensor<B, 4>,
    /// `[B, H, L, dk]`, L2-normalised.
    pub key: Tensor<B, 4>,
    /// `[B, H, L, dv]`.
    pub value: Tensor<B, 4>,
    /// Log decay `[B, H, L]` (`<= 0`).
    pub g: Tensor<B, 3>,
    /// Write strength `[B, H, L]` in `(0, 1)`.
    pub beta: Tensor<B, 3>,
}

impl<B: Backend> DeltaInputs<B> {
    fn into_f32(self) -> Self {
        let f = |t: Tensor<B, 4>| t.cast(DType::F32);
        let g = |t: Tensor<B, 3>| t.cast(DType::F32);
        Self { query: f(self.query), key: f(self.key), value: f(self.value), g: g(self.g), beta: g(self.beta) }
    }
}

/// `x * rsqrt(sum(x^2) + eps)` over the last dimension (FLA's `l2norm`, eps 1e-6).
pub fn l2norm<B: Backend, const D: usize>(x: Tensor<B, D>) -> Tensor<B, D> {
    let sum = x.clone().powi_scalar(2).sum_dim(D - 1);
    x * (sum + 1e-6).sqrt().recip()
}

/// The recurrence token by token from `state` `[B, H, dk, dv]` (zeros when `None`). Returns the
/// outputs `[B, H, L, dv]` and the final state, both f32.
pub fn recurrent<B: Backend>(inputs: DeltaInputs<B>, state: Option<Tensor<B, 4>>) -> (Tensor<B, 4>, Tensor<B, 4>) {
    let DeltaInputs { query, key, value, g, beta } = inputs.into_f32();
    let [b, h, l, dk] = key.dims();
    let dv = value.dims()[3];
    let device = key.device();
    let query = query * (1.0 / (dk as f64).sqrt());
    let mut s = state.map(|s| s.cast(DType::F32)).unwrap_or_else(|| Tensor::zeros([b, h, dk, dv], &device));
    let mut out = Vec::with_capacity(l);
    for t in 0..l {
        let q = query.clone().narrow(2, t, 1); // [B, H, 1, dk]
        let k = key.clone().narrow(2, t, 1);
        let v = value.clone().narrow(2, t, 1); // [B, H, 1, dv]
        let decay = g.clone().narrow(2, t, 1).exp().reshape([b, h, 1, 1]);
        let bt = beta.clone().narrow(2, t, 1).reshape([b, h, 1, 1]);
        s = s * decay;
        let remembered = k.clone().matmul(s.clone()); // [B, H, 1, dv]
        let delta = (v - remembered) * bt;
        s = s + k.swap_dims(2, 3).matmul(delta);
        out.push(q.matmul(s.clone()));
    }
    (Tensor::cat(out, 2), s)
}

/// The chunked (parallel) form from `state` (zeros when `None`), chunks of `chunk` tokens (a
/// power of two; HF: [`CHUNK`]). Same outputs and final state as [`recurrent`].
pub fn chunked<B: Backend>(inputs: DeltaInputs<B>, state: Option<Tensor<B, 4>>, chunk: usize) -> (Tensor<B, 4>, Tensor<B, 4>) {
    assert!(chunk.is_power_of_two(), "delta rule chunk {chunk} must be a power of two");
    let DeltaInputs { query, key, value, g, beta } = inputs.into_f32();
    let [b, h, l, dk] = key.dims();
    let dv = value.dims()[3];
    let device = key.device();
    let n = l.div_ceil(chunk);
    let padded = n * chunk;
    // Zero padding at the end: no write (beta 0), no decay (g 0), nothing read back.
    let pad4 = |t: Tensor<B, 4>| -> Tensor<B, 4> {
        let [b, h, l, d] = t.dims();
        if l == padded { t } else { Tensor::cat(vec![t, Tensor::zeros([b, h, padded - l, d], &device)], 2) }
    };
    let pad3 = |t: Tensor<B, 3>| -> Tensor<B, 3> { if l == padded { t } else { Tensor::cat(vec![t, Tensor::zeros([b, h, padded - l], &device)], 2) } };
    let query = pad4(query) * (1.0 / (dk as f64).sqrt());
    let (key, value, g, beta) = (pad4(key), pad4(value), pad3(g), pad3(beta));
    let beta4 = beta.reshape([b, h, padded, 1]);
    let v_beta = value * beta4.clone();
    let k_beta = key.clone() * beta4;
    // `[B, H, N, C, d]`
    let chunks = |t: Tensor<B, 4>| -> Tensor<B, 5> {
        let d = t.dims()[3];
        t.reshape([b, h, n, chunk, d])
    };
    let (query, key, k_beta, v_beta) = (chunks(query), chunks(key), chunks(k_beta), chunks(v_beta));
    // Cumulative log decay within each chunk, `[B, H, N, C]`.
    let g = g.reshape([b, h, n, chunk]).cumsum(3);
    // decay[i, j] = exp(g_i - g_j) for j <= i, else 0 (masked before the exp: it would overflow).
    let lower = lower_mask::<B>(chunk, 0, &device); // 1 at j <= i
    let diff = g.clone().reshape([b, h, n, chunk, 1]) - g.clone().reshape([b, h, n, 1, chunk]);
    let decay = (diff * lower.clone()).exp() * lower;
    // L[i, j] = beta_i k_i . k_j decay[i, j] for j < i: the system (I + L) W = ... of the chunk.
    let strict = lower_mask::<B>(chunk, -1, &device);
    let system = k_beta.clone().matmul(key.clone().swap_dims(3, 4)) * decay.clone() * strict;
    let t_inv = unit_lower_inverse(system.reshape([b * h * n, chunk, chunk])).reshape([b, h, n, chunk, chunk]);
    let v_chunk = t_inv.clone().matmul(v_beta); // [B, H, N, C, dv]
    let g_exp = g.clone().exp().reshape([b, h, n, chunk, 1]);
    let k_cumdecay = t_inv.matmul(k_beta * g_exp.clone()); // [B, H, N, C, dk]
    let intra = query.clone().matmul(key.clone().swap_dims(3, 4)) * decay; // [B, H, N, C, C]
    let mut s = state.map(|s| s.cast(DType::F32)).unwrap_or_else(|| Tensor::zeros([b, h, dk, dv], &device));
    let pick = |t: &Tensor<B, 5>, i: usize| -> Tensor<B, 4> {
        let [b, h, _, c, d] = t.dims();
        t.clone().narrow(2, i, 1).reshape([b, h, c, d])
    };
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let (q_i, k_i) = (pick(&query, i), pick(&key, i));
        let v_new = pick(&v_chunk, i) - pick(&k_cumdecay, i).matmul(s.clone());
        let gexp_i = pick(&g_exp, i); // [B, H, C, 1]
        let across = (q_i * gexp_i).matmul(s.clone());
        out.push(across + pick(&intra, i).matmul(v_new.clone()));
        let g_i = g.clone().narrow(2, i, 1).reshape([b, h, chunk]);
        let g_last = g_i.clone().narrow(2, chunk - 1, 1); // [B, H, 1]
        let carry = (g_last.clone() - g_i).exp().reshape([b, h, chunk, 1]);
        s = s * g_last.exp().reshape([b, h, 1, 1]) + (k_i * carry).swap_dims(2, 3).matmul(v_new);
    }
    let out = Tensor::cat(out, 2); // [B, H, N*C, dv]
    (if padded == l { out } else { out.narrow(2, 0, l) }, s)
}

/// `[C, C]` float mask: 1 where `j <= i + offset` (offset 0: lower triangle with the diagonal;
/// -1: strictly lower), broadcastable over leading dimensions.
fn lower_mask<B: Backend>(c: usize, offset: i64, device: &B::Device) -> Tensor<B, 5> {
    let data: Vec<f32> = (0..c * c).map(|x| if ((x % c) as i64) <= (x / c) as i64 + offset { 1.0 } else { 0.0 }).collect();
    Tensor::from_data(TensorData::new(data, [1, 1, 1, c, c]), device)
}

/// `(I + L)^-1` for strictly lower-triangular `L` `[M, C, C]` (`C` a power of two), by block
/// doubling: with the inverses of the diagonal blocks of size `s` known,
/// `[[A, 0], [X, D]]^-1 = [[A^-1, 0], [-D^-1 X A^-1, D^-1]]` gives those of size `2s`. Stable as
/// forward substitution (no powers of `L` are formed), `log2(C)` batched steps.
pub fn unit_lower_inverse<B: Backend>(l: Tensor<B, 3>) -> Tensor<B, 3> {
    let [m, c, _] = l.dims();
    assert!(c.is_power_of_two(), "block size {c} must be a power of two");
    let device = l.device();
    let flat = l.reshape([m, c * c]);
    // Inverses of the diagonal blocks, `[M, blocks, s, s]`; size 1: the unit diagonal.
    let mut inv: Tensor<B, 4> = Tensor::ones([m, c, 1, 1], &device);
    let mut s = 1;
    while s < c {
        let pairs = c / (2 * s);
        let halves = inv.reshape([m, pairs, 2, s, s]);
        let a_inv = halves.clone().narrow(2, 0, 1).reshape([m, pairs, s, s]);
        let d_inv = halves.narrow(2, 1, 1).reshape([m, pairs, s, s]);
        // The block below each pair's first diagonal block: rows (2p+1)s.., columns 2ps...
        let idx: Vec<i64> =
            (0..pairs).flat_map(|p| (0..s).flat_map(move |r| (0..s).map(move |col| (((2 * p + 1) * s + r) * c + 2 * p * s + col) as i64))).collect();
        let idx = Tensor::<B, 1, Int>::from_data(TensorData::new(idx, [pairs * s * s]), &device);
        let below = flat.clone().select(1, idx).reshape([m, pairs, s, s]);
        let low = d_inv.clone().matmul(below).matmul(a_inv.clone()).neg();
        let top = Tensor::cat(vec![a_inv, Tensor::zeros([m, pairs, s, s], &device)], 3);
        let bottom = Tensor::cat(vec![low, d_inv], 3);
        inv = Tensor::cat(vec![top, bottom], 2); // [M, pairs, 2s, 2s]
        s *= 2;
    }
    inv.reshape([m, c, c])
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;
    use burn::tensor::Distribution;

    type B = NdArray<f32>;

    fn inputs(b: usize, h: usize, l: usize, dk: usize, dv: usize) -> DeltaInputs<B> {
        let d = Default::default();
        let r = |s: [usize; 4]| Tensor::<B, 4>::random(s, Distribution::Normal(0.0, 1.0), &d);
        let g = Tensor::<B, 3>::random([b, h, l], Distribution::Uniform(-0.3, 0.0), &d);
        let beta = Tensor::<B, 3>::random([b, h, l], Distribution::Uniform(0.05, 0.95), &d);
        DeltaInputs { query: l2norm(r([b, h, l, dk])), key: l2norm(r([b, h, l, dk])), value: r([b, h, l, dv]), g, beta }
    }

    fn max_diff(a: Tensor<B, 4>, b: Tensor<B, 4>) -> f32 {
        (a - b).abs().max().into_scalar()
    }

    /// The chunked form equals the step-by-step recurrence: lengths below, at and across chunk
    /// boundaries, with and without an initial state.
    #[test]
    fn chunked_equals_recurrent() {
        for (l, chunk) in [(5, 8), (8, 8), (19, 8), (33, 4), (70, 64)] {
            let x = inputs(2, 3, l, 6, 5);
            let s0 = Tensor::<B, 4>::random([2, 3, 6, 5], Distribution::Normal(0.0, 0.5), &Default::default());
            for init in [None, Some(s0)] {
                let (o_r, s_r) = recurrent(x.clone(), init.clone());
                let (o_c, s_c) = chunked(x.clone(), init, chunk);
                assert!(max_diff(o_r, o_c) < 1e-4, "outputs differ at L={l}, chunk={chunk}");
                assert!(max_diff(s_r, s_c) < 1e-4, "states differ at L={l}, chunk={chunk}");
            }
        }
    }

    /// Identical keys with full writes and no decay (uniform image patches): the inverse stays
    /// exact where powers of `L` would overflow.
    #[test]
    fn inverse_of_repeated_keys() {
        let c = 64;
        let data: Vec<f32> = (0..c * c).map(|x| if x % c < x / c { 1.0 } else { 0.0 }).collect();
        let l = Tensor::<B, 3>::from_data(TensorData::new(data, [1, c, c]), &Default::default());
        let eye = Tensor::<B, 2>::eye(c, &Default::default()).reshape([1, c, c]);
        let inv = unit_lower_inverse(l.clone());
        let err: f32 = ((eye.clone() + l).matmul(inv) - eye).abs().max().into_scalar();
        assert!(err < 1e-5, "(I + L) inv - I = {err}");
    }
}
