//! Real-time chunking (RTC; Black et al. 2025, "Real-Time Execution of Action Chunking Flow
//! Policies", as StarVLA's `predict_action_realtime` implements it): while the robot executes the
//! first `inference_delay` actions of the previous chunk, the next chunk is sampled conditioned on
//! them, so consecutive chunks splice without a jump.
//!
//! Two modes, as in StarVLA:
//! - [`RtcMode::Guided`] (ΠGDM, the default there): every Euler step adds
//!   `w(t) * J^T (W ⊙ (prev - x̂1))` to the velocity, `x̂1 = x_t + (1 - t) v(x_t)`, with a prefix
//!   weight schedule `W`; needs no retraining but a vector-Jacobian product, so it runs on an
//!   autodiff backend ([`FlowMatchingHead::sample_realtime_guided`]).
//! - [`RtcMode::SimulatedDelay`]: the executed prefix is written into `x_t` before and after every
//!   step and its tokens get the "clean" timestep; any backend, exact on the prefix.

use burn::tensor::backend::{AutodiffBackend, Backend};
use burn::tensor::{Bool, Tensor, TensorData};
pub use starvla_core::config::{PrefixSchedule, RtcMode, RtcOptions};
use starvla_core::head::ActionBatch;
use starvla_core::{BackboneOutput, Error, Result};

use super::{Condition, FlowMatchingHead};

/// StarVLA's `_prefix_weights(start, end, total, schedule)`.
pub fn prefix_weights(start: usize, end: usize, total: usize, schedule: PrefixSchedule) -> Vec<f32> {
    let start = start.min(end) as f64;
    (0..total)
        .map(|p| {
            let pos = p as f64;
            let w = match schedule {
                PrefixSchedule::Ones => 1.0,
                PrefixSchedule::Zeros => (pos < start) as u8 as f64,
                PrefixSchedule::Linear | PrefixSchedule::Exp => {
                    let w = ((start - 1.0 - pos) / (end as f64 - start + 1.0) + 1.0).clamp(0.0, 1.0);
                    if schedule == PrefixSchedule::Exp { w * w.exp_m1() / (std::f64::consts::E - 1.0) } else { w }
                }
            };
            if p >= end { 0.0 } else { w as f32 }
        })
        .collect()
}

impl<B: Backend> FlowMatchingHead<B> {
    /// The previous chunk `[B, T', D]` padded (zeros) or checked to `[B, T, D]`.
    fn previous_chunk(&self, prev: &Tensor<B, 3>, cond: &Condition<B>) -> Result<Tensor<B, 3>> {
        let [b, tp, d] = prev.dims();
        let s = &self.settings;
        if b != cond.batch() || d != s.action_dim || tp > s.action_horizon {
            return Err(Error::Input(format!(
                "previous action chunk is [{b}, {tp}, {d}], expected [{}, <= {}, {}]",
                cond.batch(),
                s.action_horizon,
                s.action_dim
            )));
        }
        let prev =
            if tp < s.action_horizon { Tensor::cat(vec![prev.clone(), Tensor::zeros([b, s.action_horizon - tp, d], &prev.device())], 1) } else { prev.clone() };
        Ok(prev * cond.action_mask.clone())
    }

    fn check_delay(&self, opts: &RtcOptions) -> Result<()> {
        if opts.inference_delay > self.settings.action_horizon {
            return Err(Error::Input(format!("rtc.inference_delay {} exceeds the action horizon {}", opts.inference_delay, self.settings.action_horizon)));
        }
        Ok(())
    }

    /// Real-time chunking with [`RtcMode::SimulatedDelay`] on any backend: `prev` `[B, T', D]` is
    /// the previous chunk (normalised, `T' <= T`), its first `inference_delay` actions are kept
    /// exactly. A zero delay samples as usual. [`RtcMode::Guided`] needs gradients and is
    /// [`Self::sample_realtime_guided`].
    pub fn sample_realtime(&self, backbone: &BackboneOutput<B>, batch: &ActionBatch<B>, prev: &Tensor<B, 3>, opts: &RtcOptions) -> Result<Tensor<B, 3>> {
        self.check_delay(opts)?;
        let cond = self.condition(backbone, batch)?;
        let x0 = self.initial_noise(cond.batch(), &self.device());
        if opts.inference_delay == 0 {
            return self.euler_from(x0, &cond);
        }
        match opts.mode {
            RtcMode::SimulatedDelay => self.simulated_delay(x0, &self.previous_chunk(prev, &cond)?, opts, &cond),
            RtcMode::Guided => Err(Error::Unsupported(
                "rtc mode `guided` (ΠGDM) needs a vector-Jacobian product: run the model on an autodiff \
                 backend and call `sample_realtime_guided`, or use mode `simulated_delay`"
                    .into(),
            )),
        }
    }

    fn simulated_delay(&self, x0: Tensor<B, 3>, prev: &Tensor<B, 3>, opts: &RtcOptions, cond: &Condition<B>) -> Result<Tensor<B, 3>> {
        let [b, horizon, d] = x0.dims();
        let device = x0.device();
        let s = &self.settings;
        let n = s.num_inference_timesteps;
        let dt = 1.0 / n as f64;
        let delay = opts.inference_delay;
        let prefix: Vec<bool> = (0..horizon).map(|p| p < delay).collect();
        let prefix = Tensor::<B, 1, Bool>::from_data(TensorData::new(prefix, [horizon]), &device).reshape([1, horizon, 1]).expand([b, horizon, d]);
        let clean = (s.num_timestep_buckets - 1) as f32;
        let mut x = x0 * cond.action_mask.clone();
        let kv = self.encoder_kv(cond)?;
        for k in 0..n {
            let bucket = (k as f64 / n as f64 * s.num_timestep_buckets as f64).floor() as f32;
            x = x.mask_where(prefix.clone(), prev.clone());
            let per_token: Vec<f32> = (0..b * horizon).map(|i| if i % horizon < delay { clean } else { bucket }).collect();
            let token_t = Tensor::<B, 2>::from_data(TensorData::new(per_token, [b, horizon]), &device);
            let dit_t = Tensor::<B, 1>::full([b], bucket, &device);
            let v = self.velocity_kv(x.clone(), token_t, dit_t, cond, &kv)?;
            x = (x + v.mul_scalar(dt) * cond.action_mask.clone()).mask_where(prefix.clone(), prev.clone());
        }
        Ok(x)
    }
}

impl<B: AutodiffBackend> FlowMatchingHead<B> {
    /// Real-time chunking with ΠGDM guidance ([`RtcMode::Guided`]; other modes are forwarded to
    /// [`Self::sample_realtime`]). The guidance `J^T e` comes from burn's autodiff.
    pub fn sample_realtime_guided(&self, backbone: &BackboneOutput<B>, batch: &ActionBatch<B>, prev: &Tensor<B, 3>, opts: &RtcOptions) -> Result<Tensor<B, 3>> {
        if opts.mode != RtcMode::Guided || opts.inference_delay == 0 {
            return self.sample_realtime(backbone, batch, prev, opts);
        }
        self.check_delay(opts)?;
        let cond = self.condition(backbone, batch)?;
        // Gradients flow to the noisy actions only, never back into the VLM.
        let cond = Condition {
            layers: cond.layers.into_iter().map(|l| l.detach()).collect(),
            mask: cond.mask,
            state: cond.state.map(|s| s.detach()),
            action_mask: cond.action_mask.detach(),
        };
        let prev = self.previous_chunk(&prev.clone().detach(), &cond)?;
        let s = &self.settings;
        let horizon = s.action_horizon;
        let suffix = opts.suffix_length.unwrap_or(opts.inference_delay);
        let end = horizon.saturating_sub(suffix);
        let weights = prefix_weights(opts.inference_delay, end, horizon, opts.prefix_attention_schedule);
        let device = self.device();
        let weights = Tensor::<B, 1>::from_data(TensorData::new(weights, [horizon]), &device).reshape([1, horizon, 1]);
        let b = cond.batch();
        let n = s.num_inference_timesteps;
        let dt = 1.0 / n as f64;
        let mut x = self.initial_noise(b, &device) * cond.action_mask.clone();
        // Computed once and cut from the graph: each step's backward reaches the noisy actions only.
        let kv = self.encoder_kv(&cond)?.detach();
        for k in 0..n {
            let t = k as f64 / n as f64;
            let bucket = (t * s.num_timestep_buckets as f64).floor() as f32;
            let x_t = x.clone().detach().require_grad();
            let dit_t = Tensor::<B, 1>::full([b], bucket, &device);
            let token_t = Tensor::<B, 2>::full([b, horizon], bucket, &device);
            let v = self.velocity_kv(x_t.clone(), token_t, dit_t, &cond, &kv)?;
            let x1 = x_t.clone() + v.clone().mul_scalar(1.0 - t);
            let error = ((prev.clone() - x1.clone().detach()) * weights.clone()).detach();
            let grads = (x1 * error).sum().backward();
            let correction =
                x_t.grad(&grads).map(Tensor::<B, 3>::from_inner).ok_or_else(|| Error::Input("ΠGDM: no gradient reached the noisy actions".into()))?;
            let inv_r2 = (t * t + (1.0 - t).powi(2)) / ((1.0 - t).powi(2) + 1e-8);
            let c = (1.0 - t) / (t + 1e-8);
            let gw = (c * inv_r2).min(opts.max_guidance_weight);
            let v = v.detach() + correction.mul_scalar(gw);
            x = x.detach() + v.mul_scalar(dt) * cond.action_mask.clone();
        }
        Ok(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefix_weights_follow_starvla() {
        // start 2, end 6 of 8: ones before start, decaying to 0 at end, zero after.
        let w = prefix_weights(2, 6, 8, PrefixSchedule::Linear);
        let expect = [1.0, 1.0, 0.8, 0.6, 0.4, 0.2, 0.0, 0.0];
        for (a, b) in w.iter().zip(expect) {
            assert!((a - b).abs() < 1e-6, "{w:?}");
        }
        let e = prefix_weights(2, 6, 8, PrefixSchedule::Exp);
        assert!((e[0] - 1.0).abs() < 1e-6 && e[3] < 0.6 && e[6] == 0.0, "{e:?}");
        assert_eq!(prefix_weights(2, 6, 8, PrefixSchedule::Zeros), vec![1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(prefix_weights(2, 6, 8, PrefixSchedule::Ones)[5..], [1.0, 0.0, 0.0]);
    }
}
