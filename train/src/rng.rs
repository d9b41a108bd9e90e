//! The trainers' random stream: [`models::rng::SplitMix64`], keyed per trainer, its whole state
//! in one `u64` so a checkpoint stores it exactly and a resumed run draws the same numbers.

use models::rng::SplitMix64;
use sim_harness::rng::{SimRng, Stream};

/// Exploration noise, minibatch order, teacher perturbations.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrainRng(SplitMix64);

impl TrainRng {
    /// The stream of PPO run `seed` (and of the teacher and DAgger flights), keyed through the
    /// harness's `Trainer` stream.
    pub fn new(seed: u64) -> Self {
        TrainRng(SplitMix64::new(
            SimRng::new(seed, Stream::Trainer).next_u64(),
        ))
    }

    /// The stream of SAC run `seed`: mixed with a constant and advanced once, so nearby seeds
    /// give unrelated streams. (The two keyings are kept as the shipped runs drew them.)
    pub fn keyed(seed: u64) -> Self {
        let mut r = TrainRng(SplitMix64::new(seed ^ 0x5AC0_5AC0_5AC0_5AC0));
        r.next_u64();
        r
    }

    /// Rebuilds a stream from [`TrainRng::state`].
    pub fn from_state(state: u64) -> Self {
        TrainRng(SplitMix64::new(state))
    }

    /// The whole state.
    pub fn state(&self) -> u64 {
        self.0.state()
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in [0, 1) with 24 bits.
    pub fn next_f32(&mut self) -> f32 {
        self.0.next_f32()
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f32 {
        self.0.next_normal()
    }

    /// `n` standard normals.
    pub fn normals(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.normal()).collect()
    }

    /// Uniform index in `0..n` by the remainder (PPO's minibatch order).
    pub fn below(&mut self, n: usize) -> usize {
        self.0.below(n)
    }

    /// Uniform index in `0..n` by multiply-shift (SAC's minibatch draws); 0 for `n` = 0.
    pub fn index(&mut self, n: usize) -> usize {
        self.0.index(n)
    }

    /// Fisher–Yates shuffle.
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        self.0.shuffle(v)
    }
}

/// The seed of SAC episode `k` of the run with `run_seed`: hashed, so training episodes never
/// coincide with the small consecutive seeds evaluation campaigns use.
pub fn hashed_episode_seed(run_seed: u64, k: u64) -> u64 {
    TrainRng::keyed(run_seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ k).next_u64()
}
