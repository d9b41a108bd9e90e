//! What PPO needs of a network: an encoder to z, the Gaussian actor and the (optionally
//! recurrent) critic of `aeronav-models`. The toy task's tiny MLP and `models::Agent` both fit.

use candle_core::{Tensor, D};
use models::actor_critic::{Actor, Critic, LstmState};
use models::config::ActorCriticConfig;
use models::params::ParamStore;

use crate::error::Result;

/// A policy-value network PPO trains (`Sync`: the shards of a minibatch evaluate it side by
/// side).
pub trait PolicyNet: Sync {
    /// One stored observation.
    type Obs: Clone + Send + Sync;

    /// Every trainable parameter.
    fn params(&self) -> &ParamStore;
    /// z `[N, d]` of a batch of observations.
    fn encode(&self, obs: &[&Self::Obs]) -> Result<Tensor>;
    /// The Gaussian actor.
    fn actor(&self) -> &Actor;
    /// The critic.
    fn critic(&self) -> &Critic;

    /// Merges a rollout's observations into the network's running input statistics, if it
    /// keeps any (`models::obs_norm`); PPO calls it once the rollout's update is done.
    fn update_input_stats(&self, _obs: &[&Self::Obs]) -> Result<()> {
        Ok(())
    }

    /// Log-probabilities of `actions` `[N, A]` at z `[N, d]`.
    fn log_prob(&self, z: &Tensor, actions: &Tensor) -> Result<Tensor> {
        Ok(self.actor().log_prob(z, actions)?)
    }

    /// Entropy of the policy.
    fn entropy(&self) -> Result<Tensor> {
        Ok(self.actor().entropy()?)
    }

    /// What the critic reads at rows of z `[N, d]` whose observations are `obs` (in z's row
    /// order): z itself, unless the network gives its critic more (the asymmetric critic's
    /// privileged state, `crate::privileged`).
    fn critic_input(&self, z: &Tensor, _obs: &[&Self::Obs]) -> Result<Tensor> {
        Ok(z.clone())
    }

    /// Values over z `[T·B, d]` time-major with its observations `obs`, the critic's state
    /// starting at `init` `[B, H]` and reset wherever `episode_start` `[T, B]` is 1. Returns
    /// (values `[T·B]`, state after).
    fn value_sequence(
        &self,
        z: &Tensor,
        obs: &[&Self::Obs],
        t_len: usize,
        n_seq: usize,
        episode_start: &Tensor,
        init: &LstmState,
    ) -> Result<(Tensor, LstmState)> {
        let x = self.critic_input(z, obs)?;
        let d = x.dim(D::Minus1)?;
        let (v, next) =
            self.critic()
                .forward_sequence(&x.reshape((t_len, n_seq, d))?, episode_start, init)?;
        Ok((v.flatten_all()?, next))
    }
}

/// The toy task's network: z is the raw observation, then the models' actor and critic.
#[derive(Debug)]
pub struct ToyNet {
    store: ParamStore,
    actor: Actor,
    critic: Critic,
    obs_dim: usize,
}

impl ToyNet {
    /// A network for `obs_dim` inputs and `action_dim` outputs; `use_lstm` puts the LSTM cell
    /// in the critic.
    pub fn new(obs_dim: usize, action_dim: usize, use_lstm: bool, seed: u64) -> Result<Self> {
        let cfg = ActorCriticConfig {
            z_dim: obs_dim,
            actor_hidden: 32,
            action_dim,
            critic_hidden: 32,
            lstm_hidden: 16,
            use_lstm,
            log_std_init: -0.5,
            critic_privileged: 0,
        };
        let mut store = ParamStore::new(seed);
        let actor = Actor::new(&mut store, &cfg)?;
        let critic = Critic::new(&mut store, &cfg)?;
        Ok(ToyNet {
            store,
            actor,
            critic,
            obs_dim,
        })
    }

    /// The deterministic (mean) action at `obs`.
    pub fn mean_action(&self, obs: &[f32]) -> Result<Vec<f32>> {
        let z = Tensor::from_slice(obs, (1, self.obs_dim), self.store.device())?;
        Ok(self.actor.mean(&z)?.flatten_all()?.to_vec1()?)
    }
}

impl PolicyNet for ToyNet {
    type Obs = Vec<f32>;

    fn params(&self) -> &ParamStore {
        &self.store
    }

    fn encode(&self, obs: &[&Vec<f32>]) -> Result<Tensor> {
        let flat: Vec<f32> = obs.iter().flat_map(|o| o.iter().copied()).collect();
        Ok(Tensor::from_vec(
            flat,
            (obs.len(), self.obs_dim),
            self.store.device(),
        )?)
    }

    fn actor(&self) -> &Actor {
        &self.actor
    }

    fn critic(&self) -> &Critic {
        &self.critic
    }
}
