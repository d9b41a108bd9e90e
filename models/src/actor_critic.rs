//! PPO actor (state-independent-σ Gaussian over the 6-D thrust command) and critic
//! (MLP 256 → 128 → 1 with a 128-unit LSTM cell between its layers, hidden state carried
//! across decisions).
//!
//! (ours) Where the LSTM sits: z_perct → fc (256 → 128) → tanh → LSTM cell (128) → head (128 → 1).
//! With `use_lstm = false` the cell is skipped and the critic is exactly the MLP 256 → 128 → 1.
//! With `critic_privileged = K > 0` the critic's input is z ‖ s, s the K privileged features a
//! trainer appends (the critic never flies, so the flight stack never needs them).

use candle_core::{Tensor, D};

use crate::config::ActorCriticConfig;
use crate::error::Result;
use crate::layers::Dense;
use crate::params::{Init, ParamStore};

const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// The actor. Parameters under `actor.`.
#[derive(Debug, Clone)]
pub struct Actor {
    fc: Dense,
    mean: Dense,
    log_std: Tensor,
}

impl Actor {
    /// Builds the actor.
    pub fn new(store: &mut ParamStore, cfg: &ActorCriticConfig) -> Result<Self> {
        Ok(Actor {
            fc: Dense::new(store, "actor.fc", cfg.z_dim, cfg.actor_hidden)?,
            // Near-zero initial means: the untrained policy starts by exploring around "no thrust".
            mean: Dense::with_gain(store, "actor.mean", cfg.actor_hidden, cfg.action_dim, 0.01)?,
            log_std: store.param(
                "actor.log_std",
                &[cfg.action_dim],
                Init::Const(cfg.log_std_init),
            )?,
        })
    }

    /// Mean action μ(z) `[B, A]`.
    pub fn mean(&self, z: &Tensor) -> Result<Tensor> {
        self.mean.forward(&self.fc.forward(z)?.tanh()?)
    }

    /// The learned log σ `[A]`.
    pub fn log_std(&self) -> &Tensor {
        &self.log_std
    }

    /// log π(a | z) `[B]`, summed over action dimensions.
    pub fn log_prob(&self, z: &Tensor, a: &Tensor) -> Result<Tensor> {
        let mu = self.mean(z)?;
        let inv_std = self.log_std.neg()?.exp()?;
        let zsc = a.sub(&mu)?.broadcast_mul(&inv_std)?;
        let per_dim = ((zsc.sqr()? * -0.5)?.broadcast_sub(&self.log_std)? - 0.5 * LN_2PI)?;
        Ok(per_dim.sum(D::Minus1)?)
    }

    /// Entropy of the Gaussian, a scalar: Σ (log σ + ½ ln 2πe).
    pub fn entropy(&self) -> Result<Tensor> {
        Ok((self.log_std.clone() + 0.5 * (LN_2PI + 1.0))?.sum_all()?)
    }

    /// A sample μ + σ ⊙ ε for externally drawn standard normal `eps` `[B, A]` (deterministic
    /// given the caller's RNG).
    pub fn sample(&self, z: &Tensor, eps: &Tensor) -> Result<Tensor> {
        let mu = self.mean(z)?;
        Ok(mu.add(&eps.broadcast_mul(&self.log_std.exp()?)?)?)
    }
}

/// The recurrent state of the critic's LSTM cell.
#[derive(Debug, Clone)]
pub struct LstmState {
    /// Hidden state h `[B, H]`.
    pub h: Tensor,
    /// Cell state c `[B, H]`.
    pub c: Tensor,
}

impl LstmState {
    /// The episode-start state: zeros.
    pub fn zeros(batch: usize, hidden: usize, device: &candle_core::Device) -> Result<Self> {
        let z = Tensor::zeros((batch, hidden), candle_core::DType::F32, device)?;
        Ok(LstmState { h: z.clone(), c: z })
    }
}

/// An LSTM cell (PyTorch gate order i, f, g, o), from differentiable primitives.
#[derive(Debug, Clone)]
pub struct LstmCell {
    ih: Dense,
    hh: Dense,
    hidden: usize,
}

impl LstmCell {
    /// Registers `{name}.ih` and `{name}.hh`.
    pub fn new(store: &mut ParamStore, name: &str, input: usize, hidden: usize) -> Result<Self> {
        Ok(LstmCell {
            ih: Dense::new(store, &format!("{name}.ih"), input, 4 * hidden)?,
            hh: Dense::new(store, &format!("{name}.hh"), hidden, 4 * hidden)?,
            hidden,
        })
    }

    /// One step: (x `[B, in]`, state) → new state.
    pub fn step(&self, x: &Tensor, s: &LstmState) -> Result<LstmState> {
        let gates = (self.ih.forward(x)? + self.hh.forward(&s.h)?)?;
        let h = self.hidden;
        let i = candle_nn::ops::sigmoid(&gates.narrow(1, 0, h)?)?;
        let f = candle_nn::ops::sigmoid(&gates.narrow(1, h, h)?)?;
        let g = gates.narrow(1, 2 * h, h)?.tanh()?;
        let o = candle_nn::ops::sigmoid(&gates.narrow(1, 3 * h, h)?)?;
        let c = ((f * &s.c)? + (i * g)?)?;
        let h = (o * c.tanh()?)?;
        Ok(LstmState { h, c })
    }
}

/// The critic. Parameters under `critic.`.
#[derive(Debug, Clone)]
pub struct Critic {
    fc: Dense,
    lstm: Option<LstmCell>,
    head: Dense,
    hidden: usize,
}

impl Critic {
    /// Builds the critic (with the LSTM cell unless `cfg.use_lstm` is false).
    pub fn new(store: &mut ParamStore, cfg: &ActorCriticConfig) -> Result<Self> {
        let input = cfg.z_dim + cfg.critic_privileged;
        let fc = Dense::new(store, "critic.fc", input, cfg.critic_hidden)?;
        let (lstm, head_in) = if cfg.use_lstm {
            let cell = LstmCell::new(store, "critic.lstm", cfg.critic_hidden, cfg.lstm_hidden)?;
            (Some(cell), cfg.lstm_hidden)
        } else {
            (None, cfg.critic_hidden)
        };
        Ok(Critic {
            fc,
            lstm,
            head: Dense::new(store, "critic.head", head_in, 1)?,
            hidden: cfg.lstm_hidden,
        })
    }

    /// Whether the critic is recurrent.
    pub fn has_lstm(&self) -> bool {
        self.lstm.is_some()
    }

    /// The episode-start state for `batch` environments.
    pub fn initial_state(&self, batch: usize) -> Result<LstmState> {
        LstmState::zeros(batch, self.hidden, &candle_core::Device::Cpu)
    }

    /// One decision: (z `[B, d]`, state) → (V `[B]`, next state). Without the LSTM the state
    /// passes through unchanged.
    pub fn step(&self, z: &Tensor, s: &LstmState) -> Result<(Tensor, LstmState)> {
        let x = self.fc.forward(z)?.tanh()?;
        let (feat, next) = match &self.lstm {
            Some(cell) => {
                let n = cell.step(&x, s)?;
                (n.h.clone(), n)
            }
            None => (x, s.clone()),
        };
        Ok((self.head.forward(&feat)?.squeeze(D::Minus1)?, next))
    }

    /// Values over a rollout `z` `[T, B, d]` from `init`, zeroing the state before every step
    /// where `episode_start` `[T, B]` is 1 (training replays the rollout through the cell).
    pub fn forward_sequence(
        &self,
        z: &Tensor,
        episode_start: &Tensor,
        init: &LstmState,
    ) -> Result<(Tensor, LstmState)> {
        let t_len = z.dim(0)?;
        let mut s = init.clone();
        let mut values = Vec::with_capacity(t_len);
        for t in 0..t_len {
            let keep = (1.0 - episode_start.get(t)?.unsqueeze(1)?)?;
            let masked = LstmState {
                h: s.h.broadcast_mul(&keep)?,
                c: s.c.broadcast_mul(&keep)?,
            };
            let (v, n) = self.step(&z.get(t)?, &masked)?;
            values.push(v);
            s = n;
        }
        Ok((Tensor::stack(&values, 0)?, s))
    }
}
