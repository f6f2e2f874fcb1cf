//! diffusers' `Attention` (with `AttnProcessor2_0`) as the DiT uses it: multi-head attention whose
//! keys and values come from the VLM states (cross-attention, with the VLM padding mask) or from
//! the action tokens themselves (self-attention).

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, Linear, LinearConfig};
use burn::tensor::{Bool, Tensor, backend::Backend};

use starvla_core::nn::{AttentionMask, attention_masked};

/// Config of [`DitAttention`].
#[derive(Config, Debug)]
pub struct DitAttentionConfig {
    /// Width of the queries (and of the output).
    pub query_dim: usize,
    pub heads: usize,
    pub dim_head: usize,
    /// Width of the encoder states (`to_k`/`to_v` input); `None` = `query_dim`.
    pub cross_attention_dim: Option<usize>,
    /// Bias of `to_q`, `to_k`, `to_v` (the DiT's `attention_bias`).
    #[config(default = false)]
    pub bias: bool,
    /// Bias of `to_out.0`.
    #[config(default = true)]
    pub out_bias: bool,
    #[config(default = 0.0)]
    pub dropout: f64,
}

impl DitAttentionConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> DitAttention<B> {
        let inner = self.heads * self.dim_head;
        let kv_in = self.cross_attention_dim.unwrap_or(self.query_dim);
        let lin = |i, o, bias| LinearConfig::new(i, o).with_bias(bias).init(device);
        DitAttention {
            to_q: lin(self.query_dim, inner, self.bias),
            to_k: lin(kv_in, inner, self.bias),
            to_v: lin(kv_in, inner, self.bias),
            to_out: vec![lin(inner, self.query_dim, self.out_bias)],
            dropout: DropoutConfig::new(self.dropout).init(),
            heads: self.heads,
        }
    }
}

/// `to_out(softmax(q k^T / sqrt(d)) v)`; `to_out` is a list (`to_out.0` is the projection, the
/// dropout that diffusers keeps at `to_out.1` has no parameters).
#[derive(Module, Debug)]
pub struct DitAttention<B: Backend> {
    pub to_q: Linear<B>,
    pub to_k: Linear<B>,
    pub to_v: Linear<B>,
    pub to_out: Vec<Linear<B>>,
    pub dropout: Dropout,
    pub heads: usize,
}

impl<B: Backend> DitAttention<B> {
    /// `x`: `[B, T, Dq]`; `encoder`: `[B, S, Dc]` (cross) or `None` (self);
    /// `encoder_mask`: `[B, S]`, `true` at real tokens -> `[B, T, Dq]`.
    pub fn forward(&self, x: Tensor<B, 3>, encoder: Option<&Tensor<B, 3>>, encoder_mask: Option<&Tensor<B, 2, Bool>>) -> Tensor<B, 3> {
        let kv = self.project_kv(encoder.unwrap_or(&x));
        self.forward_kv(x, &kv, &AttentionMask::new(encoder_mask.cloned(), false))
    }

    /// The keys and values of `kv_in` `[B, S, Dc]`, each `[B, H, S, dh]`: for cross-attention they
    /// depend only on the VLM states, so a sampler computes them once for all its flow steps.
    pub fn project_kv(&self, kv_in: &Tensor<B, 3>) -> (Tensor<B, 4>, Tensor<B, 4>) {
        let [b, s, _] = kv_in.dims();
        let split = |y: Tensor<B, 3>| {
            let inner = y.dims()[2];
            y.reshape([b, s, self.heads, inner / self.heads]).swap_dims(1, 2)
        };
        (split(self.to_k.forward(kv_in.clone())), split(self.to_v.forward(kv_in.clone())))
    }

    /// Attention of `x` `[B, T, Dq]` over given keys and values ([`Self::project_kv`]) under
    /// `mask` (the encoder's padding mask, shared by the blocks of one DiT forward).
    pub fn forward_kv(&self, x: Tensor<B, 3>, kv: &(Tensor<B, 4>, Tensor<B, 4>), mask: &AttentionMask<B>) -> Tensor<B, 3> {
        let [b, t, _] = x.dims();
        let q = self.to_q.forward(x);
        let inner = q.dims()[2];
        let q = q.reshape([b, t, self.heads, inner / self.heads]).swap_dims(1, 2);
        let ctx = attention_masked(q, kv.0.clone(), kv.1.clone(), mask, None).swap_dims(1, 2).reshape([b, t, inner]);
        self.dropout.forward(self.to_out[0].forward(ctx))
    }
}
