//! What PPO needs of an environment, and the toy double integrator behind it.

use crate::error::Result;
use crate::toy::DoubleIntegrator;

pub use crate::step::EnvStep;

/// An episodic environment a PPO rollout steps. Everything in an episode must follow from
/// the reset seed, `timesteps` and the actions (resume replays episodes from them).
pub trait TrainEnv: Send {
    /// Observation type.
    type Obs: Clone + Send + Sync;
    /// Starts an episode from `seed`, `timesteps` into training (curriculum).
    fn reset(&mut self, seed: u64, timesteps: u64) -> Result<Self::Obs>;
    /// Applies `action`.
    fn step(&mut self, action: &[f32]) -> Result<EnvStep<Self::Obs>>;
    /// What of the environment's settings a run's result depends on beyond the run config (the
    /// plant's curriculum, say). A checkpoint records it and a resume over an environment that
    /// describes itself otherwise is refused, so a manifest never names settings the run did
    /// not have.
    fn identity(&self) -> String {
        String::new()
    }
    /// The identity of a run whose checkpoint predates the record (what such runs were
    /// trained with).
    fn legacy_identity(&self) -> String {
        self.identity()
    }
}

/// The toy double integrator as a [`TrainEnv`].
#[derive(Debug, Clone)]
pub struct ToyEnv {
    inner: DoubleIntegrator,
}

impl Default for ToyEnv {
    fn default() -> Self {
        ToyEnv {
            inner: DoubleIntegrator::new(0),
        }
    }
}

impl TrainEnv for ToyEnv {
    type Obs = Vec<f32>;

    fn reset(&mut self, seed: u64, _timesteps: u64) -> Result<Vec<f32>> {
        Ok(self.inner.reset(seed).to_vec())
    }

    fn step(&mut self, action: &[f32]) -> Result<EnvStep<Vec<f32>>> {
        let s = self.inner.step(action.first().copied().unwrap_or(0.0));
        Ok(EnvStep {
            obs: s.obs.to_vec(),
            reward: s.reward,
            terminated: false,
            truncated: s.truncated,
            success: s.truncated && s.obs[0].abs() < 0.1,
        })
    }
}
