//! SplitMix64 (Steele, Lea and Flood 2014): the one small, portable generator behind every
//! host-side draw (the data mixture's per-item choices, the flow heads' Beta times, the
//! trainer's batch hashes), the same stream on every platform, plus the samplers they need.

use burn::tensor::{Distribution, Tensor, backend::Backend};

/// One SplitMix64 output for state `x`: a well-mixed 64-bit hash (`SplitMix64::new(x).next_u64()`).
pub fn mix(x: u64) -> u64 {
    SplitMix64::new(x).next_u64()
}

/// SplitMix64: a tiny, portable, well-mixed generator.
///
/// ```
/// use starvla_core::rng::SplitMix64;
/// let mut a = SplitMix64::new(7);
/// let mut b = SplitMix64::new(7);
/// assert_eq!(a.next_u64(), b.next_u64());
/// assert!((0.0..1.0).contains(&a.next_f64()));
/// ```
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// Seeded from the backend's global RNG (`B::seed`), so a seeded run draws the same stream.
    pub fn from_backend<B: Backend>(device: &B::Device) -> Self {
        let draws =
            Tensor::<B, 1>::random([2], Distribution::Uniform(0.0, 16_777_216.0), device).into_data().convert::<f64>().to_vec::<f64>().unwrap_or_default();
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

    /// Uniform in `[0, 1)`.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in the open interval (0, 1) (safe to take the log of).
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Uniform in `0..n` (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// An index drawn by cumulative weights (last entry = total).
    pub fn choose_cumulative(&mut self, cumulative: &[f64]) -> usize {
        let total = *cumulative.last().unwrap();
        let x = self.next_f64() * total;
        cumulative.partition_point(|&c| c <= x).min(cumulative.len() - 1)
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
