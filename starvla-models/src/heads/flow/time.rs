//! Flow-matching time: `u ~ Beta(alpha, beta)` clamped to `s`, `t = (s - u) / s`, drawn on the host
//! from a generator seeded by one draw of the backend's RNG, so `B::seed` makes training
//! reproducible.

use burn::tensor::{Distribution, Tensor, backend::Backend};

/// SplitMix64: small, fast, good enough to drive the samplers below.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// Seeded from the backend's global RNG (`B::seed`).
    pub fn from_backend<B: Backend>(device: &B::Device) -> Self {
        let draws = Tensor::<B, 1>::random([2], Distribution::Uniform(0.0, 16_777_216.0), device)
            .into_data()
            .convert::<f64>()
            .to_vec::<f64>()
            .unwrap_or_default();
        let hi = draws.first().copied().unwrap_or(0.0) as u64;
        let lo = draws.get(1).copied().unwrap_or(0.0) as u64;
        Self((hi << 24) ^ lo ^ 0x9E37_79B9_7F4A_7C15)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in the open interval (0, 1).
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    /// Gamma(shape, 1) by Marsaglia and Tsang (with the `shape < 1` boost).
    pub fn gamma(&mut self, shape: f64) -> f64 {
        if shape < 1.0 {
            let u = self.uniform();
            return self.gamma(shape + 1.0) * u.powf(1.0 / shape);
        }
        let d = shape - 1.0 / 3.0;
        let c = 1.0 / (9.0 * d).sqrt();
        loop {
            let x = self.normal();
            let v = (1.0 + c * x).powi(3);
            if v <= 0.0 {
                continue;
            }
            let u = self.uniform();
            if u.ln() < 0.5 * x * x + d - d * v + d * v.ln() {
                return d * v;
            }
        }
    }

    /// Beta(alpha, beta); exact inverse CDFs for the common `beta = 1` / `alpha = 1` cases.
    pub fn beta(&mut self, alpha: f64, beta: f64) -> f64 {
        if beta == 1.0 {
            self.uniform().powf(1.0 / alpha)
        } else if alpha == 1.0 {
            1.0 - self.uniform().powf(1.0 / beta)
        } else {
            let x = self.gamma(alpha);
            x / (x + self.gamma(beta))
        }
    }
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
}
