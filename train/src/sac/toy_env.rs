//! The toy double integrator as a [`SacEnv`] (the PD law of `trn_001` is its teacher).

use super::trainer::{EnvStep, SacEnv};
use crate::error::Result;
use crate::toy::DoubleIntegrator;

/// The toy task.
#[derive(Debug, Clone)]
pub struct ToySacEnv {
    env: DoubleIntegrator,
    obs: [f32; 2],
}

impl Default for ToySacEnv {
    fn default() -> Self {
        let env = DoubleIntegrator::new(0);
        ToySacEnv {
            obs: env.obs(),
            env,
        }
    }
}

impl SacEnv for ToySacEnv {
    type Obs = Vec<f32>;

    fn reset(&mut self, seed: u64, _timesteps: u64) -> Result<Vec<f32>> {
        self.obs = self.env.reset(seed);
        Ok(self.obs.to_vec())
    }

    fn step(&mut self, action: &[f32]) -> Result<EnvStep<Vec<f32>>> {
        let s = self.env.step(action.first().copied().unwrap_or(0.0));
        self.obs = s.obs;
        Ok(EnvStep {
            obs: s.obs.to_vec(),
            reward: s.reward,
            terminated: false,
            truncated: s.truncated,
            success: false,
        })
    }

    fn teacher_action(&mut self) -> Result<Vec<f32>> {
        let [x, v] = self.obs;
        Ok(vec![(-2.0 * x - 2.5 * v).clamp(-1.0, 1.0)])
    }
}
