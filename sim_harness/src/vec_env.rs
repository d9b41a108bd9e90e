//! N environments stepped in parallel with rayon. Each copy owns all of its state and its random
//! streams, so the results are those of stepping the copies one by one (SIM-021 checks it).

use rayon::prelude::*;

use fsw::icd::ActuatorCommand;

use crate::config::EnvConfig;
use crate::env::{Env, Observation, ResetInfo, Step};
use crate::error::SimError;

/// A batch of environments sharing one configuration.
pub struct VecEnv {
    envs: Vec<Env>,
}

impl VecEnv {
    /// `n` copies of an environment with `cfg`.
    pub fn new(cfg: &EnvConfig, n: usize) -> Result<VecEnv, SimError> {
        let envs = (0..n)
            .map(|_| Env::new(cfg.clone()))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(VecEnv { envs })
    }

    /// Number of copies.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// True when there are no copies.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The copies.
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }

    /// The copies, mutably (e.g. to reset one that finished).
    pub fn envs_mut(&mut self) -> &mut [Env] {
        &mut self.envs
    }

    /// Resets copy `i` with `seeds[i]`.
    pub fn reset(&mut self, seeds: &[u64]) -> Result<Vec<(Observation, ResetInfo)>, SimError> {
        if seeds.len() != self.envs.len() {
            return Err(SimError::BatchSize {
                expected: self.envs.len(),
                got: seeds.len(),
            });
        }
        Ok(self
            .envs
            .par_iter_mut()
            .zip(seeds.par_iter())
            .map(|(e, &s)| e.reset(s))
            .collect())
    }

    /// Steps copy `i` with `actions[i]` and `fault_switch[i]`; each copy's own outcome (an error
    /// for a bad action or a finished episode) is returned in its slot.
    pub fn step(
        &mut self,
        actions: &[ActuatorCommand],
        fault_switch: &[bool],
    ) -> Result<Vec<Result<Step, SimError>>, SimError> {
        let n = self.envs.len();
        for got in [actions.len(), fault_switch.len()] {
            if got != n {
                return Err(SimError::BatchSize { expected: n, got });
            }
        }
        Ok(self
            .envs
            .par_iter_mut()
            .zip(actions.par_iter().zip(fault_switch.par_iter()))
            .map(|(e, (a, &f))| e.step(a, f))
            .collect())
    }
}
