//! The plant's generator: xoshiro256++ per named stream, seeded through the project's
//! SplitMix64 (`models::rng`).
//!
//! Written here rather than pulled from a crate so that the bit stream, and with it every
//! episode, can never change under a dependency upgrade (determinism, SIM-020).

use models::rng::SplitMix64;

/// Deterministic pseudo-random generator; one independent stream per consumer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SimRng {
    s: [u64; 4],
}

/// Named streams, so that adding a draw to one consumer never shifts another's sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    /// Episode parameters: start, goal, domain randomization.
    Episode = 1,
    /// Debris field generation.
    Debris = 2,
    /// Stochastic perturbation acceleration.
    Perturbation = 3,
    /// LiDAR range noise and ghost returns.
    Lidar = 4,
    /// Camera glints, speckle, noise.
    Camera = 5,
    /// IMU noise and bias walk.
    Imu = 6,
    /// Dosimeter background and spikes.
    Radiation = 7,
    /// Beacon measurement noise.
    Beacon = 8,
    /// The evaluation fault schedule.
    FaultSchedule = 9,
    /// Per-step training blackouts.
    StepBlackout = 10,
    /// Glint events.
    Lighting = 11,
    /// Initial attitude error.
    Attitude = 12,
    /// The trainers' own draws (exploration noise, minibatch order, toy-task starts).
    Trainer = 13,
}

impl SimRng {
    /// A generator for `stream` of the episode with `seed`.
    pub fn new(seed: u64, stream: Stream) -> Self {
        let mut sm = SplitMix64::new(seed ^ (stream as u64).wrapping_mul(0xD1B5_4A32_D192_ED03));
        let s = [sm.next_u64(), sm.next_u64(), sm.next_u64(), sm.next_u64()];
        SimRng { s }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Uniform integer in [lo, hi] (inclusive). `lo > hi` yields `lo`.
    pub fn int_inclusive(&mut self, lo: u64, hi: u64) -> u64 {
        if hi <= lo {
            return lo;
        }
        let span = hi - lo + 1;
        // Modulo bias is < span / 2^64: negligible for the spans used here (< 10^6).
        lo + self.next_u64() % span
    }

    /// Bernoulli trial with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    /// Standard normal by Box–Muller (one value per call; the pair's second half is dropped
    /// to keep the stream position a simple function of the call count).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.unit(); // (0, 1]: ln is finite
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
    }

    /// Gaussian with mean 0 and standard deviation `sigma`.
    pub fn gauss(&mut self, sigma: f64) -> f64 {
        sigma * self.normal()
    }

    /// A unit vector uniform on the sphere.
    pub fn unit_vector(&mut self) -> [f64; 3] {
        let z = self.uniform(-1.0, 1.0);
        let phi = self.uniform(0.0, core::f64::consts::TAU);
        let r = (1.0 - z * z).max(0.0).sqrt();
        [r * phi.cos(), r * phi.sin(), z]
    }

    /// A point uniform in the ball of radius `radius`.
    pub fn in_ball(&mut self, radius: f64) -> [f64; 3] {
        let d = self.unit_vector();
        let r = radius * self.unit().cbrt();
        [d[0] * r, d[1] * r, d[2] * r]
    }

    /// Poisson count with mean `lambda` (Knuth below 30, normal approximation above).
    pub fn poisson(&mut self, lambda: f64) -> u64 {
        if lambda <= 0.0 || !lambda.is_finite() {
            return 0;
        }
        if lambda > 30.0 {
            let x = lambda + lambda.sqrt() * self.normal();
            return x.round().max(0.0) as u64;
        }
        let l = (-lambda).exp();
        let mut k = 0u64;
        let mut p = 1.0;
        loop {
            p *= self.unit();
            if p <= l {
                return k;
            }
            k += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let mut a = SimRng::new(7, Stream::Lidar);
        let mut b = SimRng::new(7, Stream::Lidar);
        let mut c = SimRng::new(7, Stream::Camera);
        let xa: Vec<u64> = (0..8).map(|_| a.next_u64()).collect();
        let xb: Vec<u64> = (0..8).map(|_| b.next_u64()).collect();
        let xc: Vec<u64> = (0..8).map(|_| c.next_u64()).collect();
        assert_eq!(xa, xb);
        assert_ne!(xa, xc);
    }

    #[test]
    fn normal_has_unit_variance() {
        let mut r = SimRng::new(1, Stream::Imu);
        let n = 20_000;
        let xs: Vec<f64> = (0..n).map(|_| r.normal()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "var {var}");
    }

    #[test]
    fn poisson_mean_matches() {
        let mut r = SimRng::new(3, Stream::Radiation);
        for &lambda in &[0.5, 4.0, 50.0] {
            let n = 5_000;
            let s: u64 = (0..n).map(|_| r.poisson(lambda)).sum();
            let mean = s as f64 / n as f64;
            assert!(
                (mean - lambda).abs() < 0.1 * lambda.max(1.0),
                "{lambda}: {mean}"
            );
        }
    }
}
