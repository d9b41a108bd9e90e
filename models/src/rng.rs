//! The project's one pseudo-random generator: SplitMix64, its whole state in one `u64`.
//!
//! Weight initialization, the trainers' exploration and minibatch order, the detector
//! calibration, the results page's bootstrap and the seeding of the plant's streams all draw
//! from it (gnc's own test plant keeps a copy: gnc may not depend on this crate). Written here
//! rather than taken from a crate so that no dependency upgrade can change a stream, and with
//! it a trained file or a table. Not cryptographic.

/// SplitMix64 (Steele, Lea, Flood 2014).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A stream whose state is `seed`.
    pub const fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    /// The whole state (a checkpoint stores it; [`SplitMix64::new`] rebuilds the stream).
    pub const fn state(&self) -> u64 {
        self.0
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1), 24 bits.
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Standard normal (Box–Muller, one of the pair).
    pub fn next_normal(&mut self) -> f32 {
        let u1 = 1.0 - self.next_f32(); // in (0, 1], so ln is finite
        let u2 = self.next_f32();
        (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
    }

    /// Uniform index in `0..n` by Lemire's multiply-shift (no division; bias below 2⁻⁴⁰ for
    /// any `n` this project draws); 0, drawing nothing, for `n` = 0.
    pub fn index(&mut self, n: usize) -> usize {
        if n == 0 {
            return 0;
        }
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }

    /// Uniform index in `0..n` by the remainder (`n` = 0 reads as 1). Kept beside
    /// [`SplitMix64::index`] because the PPO trainer's shipped runs drew their minibatch order
    /// this way: changing it would change what their commands reproduce.
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }

    /// Fisher–Yates shuffle with [`SplitMix64::below`].
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = self.below(i + 1);
            v.swap(i, j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// MOD-019: the reference stream of SplitMix64 from state 0 (the published first outputs), and the
    /// state round trip a checkpoint relies on.
    #[test]
    fn mod_019_splitmix64_matches_its_reference_and_resumes_from_its_state() {
        let mut r = SplitMix64::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        let mut a = SplitMix64::new(42);
        a.next_u64();
        let mut b = SplitMix64::new(a.state());
        assert_eq!(a.next_u64(), b.next_u64());
        assert_eq!(SplitMix64::new(7).index(0), 0);
        assert!((0..1000).all(|_| a.index(10) < 10 && a.below(10) < 10));
    }
}
