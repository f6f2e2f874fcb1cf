//! Flow-matching time: `u ~ Beta(alpha, beta)` clamped to `s`, `t = (s - u) / s`. Training draws
//! it from the backend's seeded RNG (`B::seed` makes it reproducible) on the device where the Beta
//! has a closed-form inverse CDF (StarVLA's and openpi's `Beta(1.5, 1)` among them), so the step
//! waits for nothing on the host; other shapes draw on the host from a generator seeded by the
//! backend's RNG (one read-back per step).

use burn::tensor::{Distribution, Tensor, TensorData, backend::Backend};
pub use starvla_core::rng::SplitMix64;

/// `n` flow times `[n]` on `device` (the formula of [`sample_flow_times`]). `Beta(a, 1)` is
/// `U^(1/a)` and `Beta(1, b)` is `1 - U^(1/b)`, computed on the device; any other `Beta` draws
/// on the host (Marsaglia-Tsang), seeded by one read of the backend's RNG.
pub fn device_flow_times<B: Backend>(n: usize, alpha: f64, beta: f64, s: f64, device: &B::Device) -> Tensor<B, 1> {
    let u = if beta == 1.0 || alpha == 1.0 {
        let uniform = Tensor::<B, 1>::random([n], Distribution::Uniform(0.0, 1.0), device);
        if beta == 1.0 { uniform.powf_scalar(1.0 / alpha) } else { uniform.powf_scalar(1.0 / beta).neg().add_scalar(1.0) }
    } else {
        let mut rng = SplitMix64::from_backend::<B>(device);
        let t = sample_flow_times(&mut rng, n, alpha, beta, s);
        return Tensor::from_data(TensorData::new(t, [n]), device);
    };
    u.clamp_max(s).neg().add_scalar(s).div_scalar(s)
}

/// `n` flow times `t = (s - min(u, s)) / s`, `u ~ Beta(alpha, beta)`: `t = 1` is the clean action,
/// `t = 0` pure noise. Both GR00T and PI heads clamp (StarVLA's layer-wise head does not, which
/// lets `t` dip below 0).
pub fn sample_flow_times(rng: &mut SplitMix64, n: usize, alpha: f64, beta: f64, s: f64) -> Vec<f32> {
    (0..n)
        .map(|_| {
            let u = rng.beta(alpha, beta).min(s);
            ((s - u) / s) as f32
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn beta_samples_have_the_right_mean_and_range() {
        let mut rng = SplitMix64::new(7);
        for (a, b) in [(1.5, 1.0), (1.0, 2.0), (2.0, 3.0), (0.5, 0.5)] {
            let n = 40_000;
            let xs: Vec<f64> = (0..n).map(|_| rng.beta(a, b)).collect();
            let mean = xs.iter().sum::<f64>() / n as f64;
            let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
            let (em, ev) = (a / (a + b), a * b / ((a + b).powi(2) * (a + b + 1.0)));
            assert!((mean - em).abs() < 0.01, "Beta({a},{b}) mean {mean} vs {em}");
            assert!((var - ev).abs() < 0.01, "Beta({a},{b}) var {var} vs {ev}");
            assert!(xs.iter().all(|&x| (0.0..=1.0).contains(&x)));
        }
    }

    #[test]
    fn flow_times_follow_starvla_formula() {
        let mut rng = SplitMix64::new(1);
        let ts = sample_flow_times(&mut rng, 40_000, 1.5, 1.0, 0.999);
        assert!(ts.iter().all(|&t| (0.0..=1.0).contains(&t)));
        let mean = ts.iter().map(|&t| t as f64).sum::<f64>() / ts.len() as f64;
        // E[u] = 0.6, so E[t] = (0.999 - 0.6) / 0.999 (up to the tiny clamped mass).
        assert!((mean - 0.3994).abs() < 0.01, "mean t {mean}");
    }

    /// The device draw follows the same distribution as the host one, for the closed-form shapes
    /// and for the host fallback.
    #[test]
    fn device_flow_times_match_the_host_distribution() {
        type B = burn::backend::NdArray<f32>;
        let device = Default::default();
        for (a, b) in [(1.5, 1.0), (1.0, 2.0), (2.0, 3.0)] {
            let n = 40_000;
            let t: Vec<f32> = device_flow_times::<B>(n, a, b, 0.999, &device).into_data().to_vec().unwrap();
            assert_eq!(t.len(), n);
            assert!(t.iter().all(|&v| (0.0..=1.0).contains(&v)), "Beta({a},{b}) times out of [0, 1]");
            let mut rng = SplitMix64::new(3);
            let host = sample_flow_times(&mut rng, n, a, b, 0.999);
            let mean = |xs: &[f32]| xs.iter().map(|&x| x as f64).sum::<f64>() / xs.len() as f64;
            let (dm, hm) = (mean(&t), mean(&host));
            assert!((dm - hm).abs() < 0.01, "Beta({a},{b}): device mean {dm} vs host {hm}");
        }
    }
}
