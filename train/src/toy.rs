//! The trainers' test task: a 1-D double integrator driven to a goal.
//!
//! State (x, v), action a ∈ [−1, 1] as acceleration, dt 0.1 s, start x ~ U(−1, 1) at rest,
//! goal at 0. Reward per step −(x² + 0.1·v² + 0.01·a²), 50 steps an episode: small enough for a
//! test-sized budget, hard enough that an idle policy scores far below a learned one
//! (measured by `trn_001` over 64 seeds: no thrust −16.6, a PD law −2.6).

use sim_harness::rng::{SimRng, Stream};

/// Steps per episode.
pub const TOY_EPISODE_STEPS: u32 = 50;
/// Integration step, s.
pub const TOY_DT_S: f32 = 0.1;
/// Observation size: x, v.
pub const TOY_OBS_DIM: usize = 2;
/// Action size: acceleration.
pub const TOY_ACTION_DIM: usize = 1;

/// One step's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToyStep {
    /// Observation after the step.
    pub obs: [f32; TOY_OBS_DIM],
    /// Reward of the step.
    pub reward: f32,
    /// The episode hit its length (the only way a toy episode ends: truncation).
    pub truncated: bool,
}

/// The double integrator.
#[derive(Debug, Clone)]
pub struct DoubleIntegrator {
    x: f32,
    v: f32,
    step: u32,
}

impl DoubleIntegrator {
    /// A new task, already reset with `seed`.
    pub fn new(seed: u64) -> Self {
        let mut env = DoubleIntegrator {
            x: 0.0,
            v: 0.0,
            step: 0,
        };
        env.reset(seed);
        env
    }

    /// Starts an episode: x ~ U(−1, 1), v = 0.
    pub fn reset(&mut self, seed: u64) -> [f32; TOY_OBS_DIM] {
        let mut rng = SimRng::new(seed, Stream::Trainer);
        self.x = rng.uniform(-1.0, 1.0) as f32;
        self.v = 0.0;
        self.step = 0;
        self.obs()
    }

    /// The observation (x, v).
    pub fn obs(&self) -> [f32; TOY_OBS_DIM] {
        [self.x, self.v]
    }

    /// Applies `a` (clipped to [−1, 1]; a non-finite action counts as 0).
    pub fn step(&mut self, a: f32) -> ToyStep {
        let a = if a.is_finite() {
            a.clamp(-1.0, 1.0)
        } else {
            0.0
        };
        self.v += a * TOY_DT_S;
        self.x += self.v * TOY_DT_S;
        self.step += 1;
        let reward = -(self.x * self.x + 0.1 * self.v * self.v + 0.01 * a * a);
        ToyStep {
            obs: self.obs(),
            reward,
            truncated: self.step >= TOY_EPISODE_STEPS,
        }
    }
}

/// Mean episodic return of a deterministic controller over `episodes` seeded episodes.
pub fn evaluate(policy: impl Fn([f32; TOY_OBS_DIM]) -> f32, episodes: u64, seed0: u64) -> f32 {
    let mut total = 0.0f64;
    for e in 0..episodes {
        let mut env = DoubleIntegrator::new(seed0.wrapping_add(e));
        let mut obs = env.obs();
        loop {
            let s = env.step(policy(obs));
            total += f64::from(s.reward);
            obs = s.obs;
            if s.truncated {
                break;
            }
        }
    }
    (total / episodes.max(1) as f64) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trn_001_toy_task_separates_good_from_idle_control() {
        let idle = evaluate(|_| 0.0, 64, 7);
        // A PD law: what a trained policy should approach.
        let pd = evaluate(|o| (-2.0 * o[0] - 2.5 * o[1]).clamp(-1.0, 1.0), 64, 7);
        assert!(pd > idle + 5.0, "pd {pd} idle {idle}");
        assert_eq!(evaluate(|_| 0.3, 8, 1), evaluate(|_| 0.3, 8, 1));
        let mut env = DoubleIntegrator::new(3);
        assert!(env.step(f32::NAN).reward.is_finite());
    }
}
