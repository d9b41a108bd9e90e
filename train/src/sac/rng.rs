//! The trainer's random stream (exploration noise, minibatch indices), with its state exposed so
//! a checkpoint can carry it and a resumed run draws exactly what the uninterrupted run would.

/// SplitMix64 over a single 64-bit state.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrainRng {
    state: u64,
}

impl TrainRng {
    /// A stream keyed by `seed` (mixed, so nearby seeds give unrelated streams).
    pub fn new(seed: u64) -> Self {
        let mut r = TrainRng {
            state: seed ^ 0x5AC0_5AC0_5AC0_5AC0,
        };
        r.next_u64();
        r
    }

    /// The stream from a saved state.
    pub fn from_state(state: u64) -> Self {
        TrainRng { state }
    }

    /// The state to save.
    pub fn state(&self) -> u64 {
        self.state
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform index in `0..n` (`n` > 0; 0 for `n` = 0).
    pub fn index(&mut self, n: usize) -> usize {
        if n == 0 {
            return 0;
        }
        // Multiply-shift: unbiased enough for minibatch draws, no division.
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f32 {
        let u1 = 1.0 - self.next_f32(); // in (0, 1], so ln is finite
        let u2 = self.next_f32();
        (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
    }

    /// `n` standard normals.
    pub fn normals(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.normal()).collect()
    }
}

/// The seed of episode `k` of the run with `run_seed`: hashed, so training episodes never
/// coincide with the small consecutive seeds evaluation campaigns use.
pub fn episode_seed(run_seed: u64, k: u64) -> u64 {
    let mut r = TrainRng::new(run_seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ k);
    r.next_u64()
}
