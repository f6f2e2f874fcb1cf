//! numpy's generators, bit for bit:
//! - [`NumpyRng`]: the default `np.random.Generator(PCG64(SeedSequence(seed)))`, as gymnasium's
//!   `seeding.np_random(seed)` builds it. MetaWorld draws its reset positions from it
//!   (`np_random.uniform(low, high)`), so a seed here places objects and goals exactly where the
//!   Python package places them for the same seed.
//! - [`RandomState`]: the legacy `np.random.RandomState(seed)` (MT19937), which gym-aloha's
//!   `sample_box_pose(seed)` / `sample_insertion_pose(seed)` build afresh at every reset.

/// numpy's `SeedSequence` (pool of 4 32-bit words) hashing an integer seed.
fn seed_sequence_state(seed: u64, n_words: usize) -> Vec<u32> {
    const INIT_A: u32 = 0x43b0d7e5;
    const MULT_A: u32 = 0x931e8875;
    const INIT_B: u32 = 0x8b51f9dd;
    const MULT_B: u32 = 0x58f38ded;
    const MIX_MULT_L: u32 = 0xca01f9dd;
    const MIX_MULT_R: u32 = 0x4973f715;
    const XSHIFT: u32 = 16;
    const POOL: usize = 4;

    // The seed as little-endian 32-bit words (numpy's `_coerce_to_uint32_array`; 0 is one word).
    let mut entropy = vec![seed as u32];
    if seed >> 32 != 0 {
        entropy.push((seed >> 32) as u32);
    }
    let mut hash_const = INIT_A;
    let mut hashmix = |value: u32| -> u32 {
        let mut value = value ^ hash_const;
        hash_const = hash_const.wrapping_mul(MULT_A);
        value = value.wrapping_mul(hash_const);
        value ^ (value >> XSHIFT)
    };
    let mix = |x: u32, y: u32| -> u32 {
        let r = MIX_MULT_L.wrapping_mul(x).wrapping_sub(MIX_MULT_R.wrapping_mul(y));
        r ^ (r >> XSHIFT)
    };
    let mut pool = [0u32; POOL];
    for (i, slot) in pool.iter_mut().enumerate() {
        *slot = hashmix(entropy.get(i).copied().unwrap_or(0));
    }
    for src in 0..POOL {
        for dst in 0..POOL {
            if src != dst {
                let h = hashmix(pool[src]);
                pool[dst] = mix(pool[dst], h);
            }
        }
    }
    for &word in entropy.iter().skip(POOL) {
        for slot in pool.iter_mut().take(POOL) {
            let h = hashmix(word);
            *slot = mix(*slot, h);
        }
    }
    let mut hash_const = INIT_B;
    (0..n_words)
        .map(|i| {
            let mut v = pool[i % POOL] ^ hash_const;
            hash_const = hash_const.wrapping_mul(MULT_B);
            v = v.wrapping_mul(hash_const);
            v ^ (v >> XSHIFT)
        })
        .collect()
}

/// numpy's `PCG64` bit generator (XSL-RR 128/64) behind `Generator`.
#[derive(Debug, Clone)]
pub struct NumpyRng {
    state: u128,
    inc: u128,
}

const PCG_MULT: u128 = (0x2360ed051fc65da4u128 << 64) | 0x4385df649fccf645u128;

impl NumpyRng {
    /// `np.random.default_rng(seed)` / gymnasium `seeding.np_random(seed)`.
    pub fn new(seed: u64) -> Self {
        let w = seed_sequence_state(seed, 8);
        let word = |i: usize| (w[2 * i] as u64) | ((w[2 * i + 1] as u64) << 32);
        let initstate = ((word(0) as u128) << 64) | word(1) as u128;
        let initseq = ((word(2) as u128) << 64) | word(3) as u128;
        let mut rng = Self { state: 0, inc: (initseq << 1) | 1 };
        rng.step();
        rng.state = rng.state.wrapping_add(initstate);
        rng.step();
        rng
    }

    fn step(&mut self) {
        self.state = self.state.wrapping_mul(PCG_MULT).wrapping_add(self.inc);
    }

    /// `bit_generator.random_raw()`.
    pub fn next_u64(&mut self) -> u64 {
        self.step();
        let hi = (self.state >> 64) as u64;
        let lo = self.state as u64;
        (hi ^ lo).rotate_right((self.state >> 122) as u32)
    }

    /// `Generator.random()`: a double in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / 9007199254740992.0)
    }

    /// `Generator.uniform(low, high)` elementwise, in order.
    pub fn uniform(&mut self, low: &[f64], high: &[f64]) -> Vec<f64> {
        low.iter()
            .zip(high)
            .map(|(&l, &h)| {
                let scale = h - l;
                l + scale * self.next_f64()
            })
            .collect()
    }
}

/// MT19937 state length.
const MT_N: usize = 624;
const MT_M: usize = 397;

/// numpy's legacy `np.random.RandomState(seed)`: MT19937 seeded by `init_genrand` (numpy's
/// `mt19937_seed` for an integer seed), doubles from two 32-bit outputs (`random_sample`).
#[derive(Debug, Clone)]
pub struct RandomState {
    key: [u32; MT_N],
    pos: usize,
}

impl RandomState {
    /// `np.random.RandomState(seed)`; numpy accepts integer seeds `0..=2**32 - 1` only.
    pub fn new(seed: u32) -> Self {
        let mut key = [0u32; MT_N];
        let mut s = seed;
        for (pos, k) in key.iter_mut().enumerate() {
            *k = s;
            s = 1812433253u32.wrapping_mul(s ^ (s >> 30)).wrapping_add(pos as u32 + 1);
        }
        Self { key, pos: MT_N }
    }

    /// numpy's `mt19937_gen`: the next 624 words.
    fn generate(&mut self) {
        const UPPER: u32 = 0x8000_0000;
        const LOWER: u32 = 0x7fff_ffff;
        const MATRIX_A: u32 = 0x9908_b0df;
        let k = &mut self.key;
        let twist = |a: u32, b: u32, m: u32| {
            let y = (a & UPPER) | (b & LOWER);
            m ^ (y >> 1) ^ ((y & 1).wrapping_neg() & MATRIX_A)
        };
        for i in 0..MT_N - MT_M {
            k[i] = twist(k[i], k[i + 1], k[i + MT_M]);
        }
        for i in MT_N - MT_M..MT_N - 1 {
            k[i] = twist(k[i], k[i + 1], k[i + MT_M - MT_N]);
        }
        k[MT_N - 1] = twist(k[MT_N - 1], k[0], k[MT_M - 1]);
        self.pos = 0;
    }

    /// One tempered 32-bit output (`mt19937_next32`).
    pub fn next_u32(&mut self) -> u32 {
        if self.pos == MT_N {
            self.generate();
        }
        let mut y = self.key[self.pos];
        self.pos += 1;
        y ^= y >> 11;
        y ^= (y << 7) & 0x9d2c_5680;
        y ^= (y << 15) & 0xefc6_0000;
        y ^ (y >> 18)
    }

    /// `random_sample()`: a double in [0, 1) from 27 + 26 bits.
    pub fn next_f64(&mut self) -> f64 {
        let a = (self.next_u32() >> 5) as f64;
        let b = (self.next_u32() >> 6) as f64;
        (a * 67108864.0 + b) / 9007199254740992.0
    }

    /// `uniform(low, high)` elementwise, in order: `low + (high - low) * random_sample()`.
    pub fn uniform(&mut self, low: &[f64], high: &[f64]) -> Vec<f64> {
        low.iter().zip(high).map(|(&l, &h)| l + (h - l) * self.next_f64()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values printed by numpy 2.x: `np.random.default_rng(s).random(3)` and
    /// `.bit_generator.random_raw()` (see fixtures/sim/numpy_rng.py).
    #[test]
    fn matches_numpy() {
        let fixture: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/sim/numpy_rng.json")).unwrap()).unwrap();
        for case in fixture.as_array().unwrap() {
            let seed = case["seed"].as_u64().unwrap();
            let mut rng = NumpyRng::new(seed);
            let raw: Vec<u64> = case["raw"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().parse().unwrap()).collect();
            for r in raw {
                assert_eq!(rng.next_u64(), r, "seed {seed}");
            }
            let mut rng = NumpyRng::new(seed);
            let low = [-0.1, 0.6, 0.02, -0.1, 0.8, 0.05];
            let high = [0.1, 0.7, 0.02, 0.1, 0.9, 0.3];
            let got = rng.uniform(&low, &high);
            let want: Vec<f64> = case["uniform"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            assert_eq!(got, want, "seed {seed}");
        }
    }
}
