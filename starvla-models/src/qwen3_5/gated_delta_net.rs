//! Gated DeltaNet, Qwen3.5's linear-attention token mixer (HF `Qwen3_5GatedDeltaNet`, parameters
//! under `layers.N.linear_attn`): q/k/v from one projection through a short causal depthwise
//! convolution and SiLU, per-value-head decay `g = -exp(A_log) softplus(a + dt_bias)` and write
//! strength `beta = sigmoid(b)`, the gated delta rule ([`super::delta_rule`]) over L2-normalised
//! q and k, then an RMSNorm of each head gated by `silu(z)` and the output projection.
//!
//! Its cache is a fixed-size state per layer ([`LinearState`]): the convolution's last inputs and
//! the delta rule's matrix, whatever the sequence length.

// `A_log` is HF's parameter name; the field carries it so checkpoints load unrenamed (the lint
// also fires in the code `#[derive(Module)]` generates for it, hence module-wide).
#![allow(non_snake_case)]

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::LinearConfig;
use burn::tensor::activation::{sigmoid, silu, softplus};
use burn::tensor::{DType, Distribution, Tensor, backend::Backend};
use starvla_core::nn::{LoraLinear, RmsNorm, RmsNormConfig};

use super::delta_rule::{CHUNK, DeltaInputs, chunked, l2norm, recurrent};

/// Config of [`GatedDeltaNet`] (HF `linear_*` keys of `text_config`).
#[derive(Config, Debug)]
pub struct GatedDeltaNetConfig {
    pub hidden_size: usize,
    /// `linear_num_key_heads`.
    pub num_key_heads: usize,
    /// `linear_num_value_heads` (a multiple of the key heads; each key head serves a group).
    pub num_value_heads: usize,
    /// `linear_key_head_dim`.
    pub key_head_dim: usize,
    /// `linear_value_head_dim`.
    pub value_head_dim: usize,
    /// `linear_conv_kernel_dim`.
    pub conv_kernel: usize,
    pub rms_norm_eps: f64,
}

impl GatedDeltaNetConfig {
    fn key_dim(&self) -> usize {
        self.num_key_heads * self.key_head_dim
    }

    fn value_dim(&self) -> usize {
        self.num_value_heads * self.value_head_dim
    }

    pub fn init<B: Backend>(&self, device: &B::Device) -> GatedDeltaNet<B> {
        let lin = |i, o| -> LoraLinear<B> { LinearConfig::new(i, o).with_bias(false).init(device).into() };
        let conv_dim = 2 * self.key_dim() + self.value_dim();
        let bound = 1.0 / (self.conv_kernel as f64).sqrt();
        GatedDeltaNet {
            in_proj_qkv: lin(self.hidden_size, conv_dim),
            in_proj_z: lin(self.hidden_size, self.value_dim()),
            in_proj_b: lin(self.hidden_size, self.num_value_heads),
            in_proj_a: lin(self.hidden_size, self.num_value_heads),
            conv1d: CausalConv1d { weight: Param::from_tensor(Tensor::random([conv_dim, 1, self.conv_kernel], Distribution::Uniform(-bound, bound), device)) },
            dt_bias: Param::from_tensor(Tensor::ones([self.num_value_heads], device)),
            // HF: A ~ U(0, 16).
            A_log: Param::from_tensor(Tensor::<B, 1>::random([self.num_value_heads], Distribution::Uniform(1e-3, 16.0), device).log()),
            norm: RmsNormConfig::new(self.value_head_dim).with_eps(self.rms_norm_eps).init(device),
            out_proj: lin(self.value_dim(), self.hidden_size),
            num_key_heads: self.num_key_heads,
            num_value_heads: self.num_value_heads,
            key_head_dim: self.key_head_dim,
            value_head_dim: self.value_head_dim,
        }
    }
}

/// Depthwise causal convolution over time (HF `nn.Conv1d(groups=channels, padding=K-1)` keeping
/// the first `L` outputs), parameter `weight` `[channels, 1, K]` as HF stores it.
#[derive(Module, Debug)]
pub struct CausalConv1d<B: Backend> {
    pub weight: Param<Tensor<B, 3>>,
}

impl<B: Backend> CausalConv1d<B> {
    pub fn kernel(&self) -> usize {
        self.weight.dims()[2]
    }

    /// `window` `[B, K - 1 + L, C]` (the `K - 1` inputs before the first new one, then the new
    /// ones) -> `[B, L, C]`: output `t` is `sum_j w[:, j] window[t + j]`.
    pub fn forward(&self, window: Tensor<B, 3>, l: usize) -> Tensor<B, 3> {
        let [c, _, k] = self.weight.dims();
        let w = self.weight.val().cast(window.dtype());
        let tap = |j: usize| window.clone().narrow(1, j, l) * w.clone().narrow(2, j, 1).reshape([1, 1, c]);
        (1..k).fold(tap(0), |acc, j| acc + tap(j))
    }
}

/// What a [`GatedDeltaNet`] carries from one call to the next.
#[derive(Debug, Clone)]
pub struct LinearState<B: Backend> {
    /// The last `K - 1` inputs of the convolution, `[B, K - 1, channels]`.
    pub conv: Tensor<B, 3>,
    /// The delta rule's state `[B, value_heads, key_head_dim, value_head_dim]`, f32.
    pub recurrent: Tensor<B, 4>,
}

/// HF `Qwen3_5GatedDeltaNet`.
#[derive(Module, Debug)]
pub struct GatedDeltaNet<B: Backend> {
    pub in_proj_qkv: LoraLinear<B>,
    pub in_proj_z: LoraLinear<B>,
    pub in_proj_b: LoraLinear<B>,
    pub in_proj_a: LoraLinear<B>,
    pub conv1d: CausalConv1d<B>,
    /// `[value_heads]`
    pub dt_bias: Param<Tensor<B, 1>>,
    /// `[value_heads]`, the log of the decay rate `A`.
    pub A_log: Param<Tensor<B, 1>>,
    /// HF `Qwen3_5RMSNormGated` (a plain-weight RMSNorm over each value head).
    pub norm: RmsNorm<B>,
    pub out_proj: LoraLinear<B>,
    pub num_key_heads: usize,
    pub num_value_heads: usize,
    pub key_head_dim: usize,
    pub value_head_dim: usize,
}

impl<B: Backend> GatedDeltaNet<B> {
    /// `x` `[B, L, H]`; `padding` `[B, L, 1]` (1 at real tokens, 0 at left padding, which HF
    /// zeroes before the layer so it writes nothing) or `None` without padding; `prev`: the state
    /// after the tokens before these (`None` at the start). Returns `[B, L, H]` and, when `keep`,
    /// the state after these tokens.
    pub fn forward(&self, x: Tensor<B, 3>, padding: Option<&Tensor<B, 3>>, prev: Option<LinearState<B>>, keep: bool) -> (Tensor<B, 3>, Option<LinearState<B>>) {
        let [b, l, _] = x.dims();
        let dtype = x.dtype();
        let x = match padding {
            Some(p) => x * p.clone().cast(dtype),
            None => x,
        };
        let (hk, hv, dk, dv) = (self.num_key_heads, self.num_value_heads, self.key_head_dim, self.value_head_dim);
        let qkv = self.in_proj_qkv.forward(x.clone()); // [B, L, C]
        let z = self.in_proj_z.forward(x.clone());
        let beta = sigmoid(self.in_proj_b.forward(x.clone()));
        let a = self.in_proj_a.forward(x);
        let channels = qkv.dims()[2];
        let k = self.conv1d.kernel();
        let (history, state) = match prev {
            Some(s) => (s.conv, Some(s.recurrent)),
            None => (Tensor::<B, 3>::zeros([b, k - 1, channels], &qkv.device()).cast(dtype), None),
        };
        let window = Tensor::cat(vec![history, qkv], 1); // [B, K - 1 + L, C]
        let conv_state = keep.then(|| window.clone().narrow(1, l, k - 1));
        let mixed = silu(self.conv1d.forward(window, l));
        let (kd, vd) = (hk * dk, hv * dv);
        let group = |t: Tensor<B, 3>| -> Tensor<B, 4> {
            let t = t.reshape([b, l, hk, dk]);
            if hv == hk { t } else { t.reshape([b, l, hk, 1, dk]).expand([b, l, hk, hv / hk, dk]).reshape([b, l, hv, dk]) }
        };
        let query = group(mixed.clone().narrow(2, 0, kd));
        let key = group(mixed.clone().narrow(2, kd, kd));
        let value = mixed.narrow(2, 2 * kd, vd).reshape([b, l, hv, dv]);
        // In f32, as HF computes the decay (in half precision `A` could overflow).
        let a_neg = self.A_log.val().cast(DType::F32).exp().neg().reshape([1, 1, hv]);
        let g = a_neg * softplus(a.cast(DType::F32) + self.dt_bias.val().cast(DType::F32).reshape([1, 1, hv]), 1.0);
        let inputs = DeltaInputs {
            query: l2norm(query.cast(DType::F32)).swap_dims(1, 2),
            key: l2norm(key.cast(DType::F32)).swap_dims(1, 2),
            value: value.swap_dims(1, 2),
            g: g.swap_dims(1, 2),
            beta: beta.swap_dims(1, 2),
        };
        let (o, recurrent_state) = match state {
            Some(s) if l == 1 => recurrent(inputs, Some(s)),
            s => chunked(inputs, s, CHUNK),
        };
        let o = self.norm.forward(o.swap_dims(1, 2).cast(dtype)); // [B, L, Hv, dv]
        let o = (o.cast(DType::F32) * silu(z.reshape([b, l, hv, dv]).cast(DType::F32))).cast(dtype);
        let y = self.out_proj.forward(o.reshape([b, l, vd]));
        (y, conv_state.map(|conv| LinearState { conv, recurrent: recurrent_state }))
    }
}
