//! What the SAC core needs from a set of networks, so one update rule trains both the toy MLP
//! and SAC-CNN: an encoder (and its target), the squashed actor, twin critics and their targets.

use models::candle_core::{Tensor, Var};
use models::params::ParamStore;
use models::sac::{QNetwork, SquashedGaussianActor};

use crate::error::Result;

/// Networks the SAC core can train (`Sync`: the update runs the online and the target encoder
/// side by side).
pub trait SacNets: Sync {
    /// One stored observation.
    type Obs: Clone;
    /// A batch of observations as the encoder reads it.
    type Batch: Sync;

    /// Every parameter (targets included), by name.
    fn store(&self) -> &ParamStore;
    /// Action width.
    fn action_dim(&self) -> usize;
    /// Stacks observations into the encoder's input.
    fn batch(&self, obs: &[&Self::Obs]) -> Result<Self::Batch>;
    /// z from the online encoder (trained by the critic loss only).
    fn encode(&self, b: &Self::Batch) -> Result<Tensor>;
    /// z from the target encoder (bootstrap targets).
    fn encode_target(&self, b: &Self::Batch) -> Result<Tensor>;
    /// The squashed Gaussian actor over z.
    fn actor(&self) -> &SquashedGaussianActor;
    /// (Q₁, Q₂) `[B]` of the online critics.
    fn q(&self, z: &Tensor, a: &Tensor) -> Result<(Tensor, Tensor)>;
    /// (Q̄₁, Q̄₂) `[B]` of the target critics.
    fn q_target(&self, z: &Tensor, a: &Tensor) -> Result<(Tensor, Tensor)>;
    /// Polyak-averages every target toward its online network by `tau`.
    fn update_targets(&self, tau: f64) -> Result<()>;
    /// Prefixes of the parameters the critic loss trains (encoder and critics).
    fn critic_prefixes(&self) -> &'static [&'static str];
    /// Prefixes of the actor's parameters.
    fn actor_prefixes(&self) -> &'static [&'static str];
    /// Prefixes of the encoder's parameters (behaviour cloning trains them with the actor).
    fn encoder_prefixes(&self) -> &'static [&'static str];
}

/// The named variables of `store` under any of `prefixes`, in name order.
pub fn vars_under(store: &ParamStore, prefixes: &[&str]) -> Vec<(String, Var)> {
    store
        .vars()
        .iter()
        .filter(|(k, _)| prefixes.iter().any(|p| k.starts_with(p)))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect()
}

/// The toy task's networks: no encoder (z is the observation itself), MLP actor and critics.
#[derive(Debug)]
pub struct ToyNets {
    store: ParamStore,
    action_dim: usize,
    obs_dim: usize,
    actor: SquashedGaussianActor,
    q1: QNetwork,
    q2: QNetwork,
    q1_target: QNetwork,
    q2_target: QNetwork,
}

impl ToyNets {
    /// Networks of hidden width `hidden` over `obs_dim` inputs and `action_dim` outputs.
    pub fn new(obs_dim: usize, action_dim: usize, hidden: usize, seed: u64) -> Result<Self> {
        let mut store = ParamStore::new(seed);
        let actor = SquashedGaussianActor::with_dims(
            &mut store,
            "sac.actor",
            [obs_dim, hidden, action_dim],
            [-5.0, 2.0],
        )?;
        let q1 = QNetwork::new(&mut store, "sac.q1", obs_dim, action_dim, hidden)?;
        let q2 = QNetwork::new(&mut store, "sac.q2", obs_dim, action_dim, hidden)?;
        let q1_target = QNetwork::new(&mut store, "sac.q1_target", obs_dim, action_dim, hidden)?;
        let q2_target = QNetwork::new(&mut store, "sac.q2_target", obs_dim, action_dim, hidden)?;
        store.soft_update("sac.q1_target.", "sac.q1.", 1.0)?;
        store.soft_update("sac.q2_target.", "sac.q2.", 1.0)?;
        Ok(ToyNets {
            store,
            action_dim,
            obs_dim,
            actor,
            q1,
            q2,
            q1_target,
            q2_target,
        })
    }

    /// The deterministic action tanh(μ(o)) of one observation.
    pub fn mean_action(&self, obs: &[f32]) -> Result<Vec<f32>> {
        let z = Tensor::from_slice(obs, (1, obs.len()), self.store.device())?;
        Ok(self
            .actor
            .mean_action(&z)?
            .flatten_all()?
            .to_vec1::<f32>()?)
    }
}

impl SacNets for ToyNets {
    type Obs = Vec<f32>;
    type Batch = Tensor;

    fn store(&self) -> &ParamStore {
        &self.store
    }

    fn action_dim(&self) -> usize {
        self.action_dim
    }

    fn batch(&self, obs: &[&Vec<f32>]) -> Result<Tensor> {
        let flat: Vec<f32> = obs.iter().flat_map(|o| o.iter().copied()).collect();
        Ok(Tensor::from_vec(
            flat,
            (obs.len(), self.obs_dim),
            self.store.device(),
        )?)
    }

    fn encode(&self, b: &Tensor) -> Result<Tensor> {
        Ok(b.clone())
    }

    fn encode_target(&self, b: &Tensor) -> Result<Tensor> {
        Ok(b.clone())
    }

    fn actor(&self) -> &SquashedGaussianActor {
        &self.actor
    }

    fn q(&self, z: &Tensor, a: &Tensor) -> Result<(Tensor, Tensor)> {
        Ok((self.q1.forward(z, a)?, self.q2.forward(z, a)?))
    }

    fn q_target(&self, z: &Tensor, a: &Tensor) -> Result<(Tensor, Tensor)> {
        Ok((self.q1_target.forward(z, a)?, self.q2_target.forward(z, a)?))
    }

    fn update_targets(&self, tau: f64) -> Result<()> {
        self.store.soft_update("sac.q1_target.", "sac.q1.", tau)?;
        Ok(self.store.soft_update("sac.q2_target.", "sac.q2.", tau)?)
    }

    fn critic_prefixes(&self) -> &'static [&'static str] {
        &["sac.q1.", "sac.q2."]
    }

    fn actor_prefixes(&self) -> &'static [&'static str] {
        &["sac.actor."]
    }

    fn encoder_prefixes(&self) -> &'static [&'static str] {
        &[]
    }
}
