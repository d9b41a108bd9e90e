//! PPO's settings.

use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError};

/// Rollout and update settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PpoConfig {
    /// Environments stepped in parallel.
    pub n_envs: usize,
    /// Steps per environment per rollout.
    pub n_steps: usize,
    /// Length of the critic's training sequences (a divisor of `n_steps`; 1 for a
    /// feed-forward critic).
    pub seq_len: usize,
    /// Passes over each rollout.
    pub n_epochs: usize,
    /// Samples per minibatch (a multiple of `seq_len`).
    pub minibatch_size: usize,
    /// Adam learning rate at the start.
    pub learning_rate: f64,
    /// Anneal the learning rate linearly to 0 at `total_timesteps`.
    pub anneal_lr: bool,
    /// γ.
    pub gamma: f32,
    /// GAE λ.
    pub gae_lambda: f32,
    /// Clip range ε of the probability ratio.
    pub clip: f64,
    /// Entropy coefficient.
    pub ent_coef: f64,
    /// Value-loss coefficient.
    pub vf_coef: f64,
    /// Global gradient-norm limit.
    pub max_grad_norm: f64,
    /// Environment steps of the whole run (sets the annealing).
    pub total_timesteps: u64,
    /// Run seed: episode seeds, exploration noise, minibatch order.
    pub seed: u64,
    /// Groups of sequences each minibatch's loss and gradient are computed in, side by side
    /// on rayon's threads, their gradients then summed in a fixed order. The objective is the
    /// same for any count; the rounding is not, so it is a setting (never the thread count)
    /// and results stay the same on any machine. 1 (one pass) for files written before it.
    #[serde(default = "one_shard")]
    pub grad_shards: usize,
    /// Rollouts at the start whose update trains the critic alone (value loss, encoder
    /// output detached), so that the advantages are the critic's before the policy moves. Their
    /// environment steps count toward `total_timesteps`. 0 (none) for files written before it.
    #[serde(default)]
    pub critic_warmup_iters: u64,
    /// β of a KL penalty toward the policy the PPO phase started from (the imitation result):
    /// the loss gains β·E[KL(π_θ ‖ π₀)] over the minibatch's states, the KL-regularized
    /// fine-tuning of a reference policy (Jaques et al. 2019; the KL term of RLHF's PPO). None
    /// (plain PPO) for files written before it.
    #[serde(default)]
    pub kl_to_start: Option<f64>,
    /// Weights wⱼ of the anchor's per-component terms, one per action component: the loss
    /// gains β·E[Σⱼ wⱼ·KLⱼ]. None: every component weighs 1 (absent from files written
    /// without it, which read and resume as they did).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kl_weights: Option<Vec<f64>>,
    /// What trains the encoder both heads read. `both` (the paper's shared encoder) for files
    /// written before it.
    #[serde(default)]
    pub encoder_training: EncoderTraining,
    /// Divide each reward by the running standard deviation of the discounted return
    /// ([`super::diagnostics::ReturnScale`], SB3 `VecNormalize(norm_reward=True)`). Off for
    /// files written before it.
    #[serde(default)]
    pub normalize_returns: bool,
    /// Every this many iterations the first minibatch's value loss is differentiated alone as
    /// well, so the log can split the encoder's gradient into its value and policy parts. The
    /// extra pass changes nothing the run computes. 0: never.
    #[serde(default)]
    pub grad_split_every: u64,
}

/// Overrides of [`crate::methods::plant_ppo_config`]'s sizes (`None`: the shipped runs' value).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PpoSizes {
    /// Environments stepped in parallel.
    pub n_envs: Option<usize>,
    /// Steps per environment per rollout.
    pub n_steps: Option<usize>,
    /// Passes over each rollout.
    pub n_epochs: Option<usize>,
    /// Samples per minibatch.
    pub minibatch_size: Option<usize>,
    /// Adam's learning rate at the start.
    pub learning_rate: Option<f64>,
    /// The discount γ (the paper's 0.99).
    pub gamma: Option<f32>,
}

impl PpoSizes {
    /// `cfg` with the overrides applied (`PpoConfig::validate` then judges the result).
    pub fn apply(&self, cfg: PpoConfig) -> PpoConfig {
        PpoConfig {
            n_envs: self.n_envs.unwrap_or(cfg.n_envs),
            n_steps: self.n_steps.unwrap_or(cfg.n_steps),
            n_epochs: self.n_epochs.unwrap_or(cfg.n_epochs),
            minibatch_size: self.minibatch_size.unwrap_or(cfg.minibatch_size),
            learning_rate: self.learning_rate.unwrap_or(cfg.learning_rate),
            gamma: self.gamma.unwrap_or(cfg.gamma),
            ..cfg
        }
    }
}

/// Which losses reach the encoder's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EncoderTraining {
    /// The policy and the value losses (one shared encoder, the paper's).
    #[default]
    Both,
    /// The policy loss only: the critic reads z detached, so its regression of returns
    /// cannot rewrite the features the actor relies on.
    PolicyOnly,
    /// Neither: the encoder and its input statistics stay as the PPO phase found them, and
    /// the update reuses the z its rollout computed.
    Frozen,
}

impl EncoderTraining {
    /// The name on the command line and in manifests.
    pub const fn name(self) -> &'static str {
        match self {
            EncoderTraining::Both => "both",
            EncoderTraining::PolicyOnly => "policy-only",
            EncoderTraining::Frozen => "frozen",
        }
    }

    /// Parses [`EncoderTraining::name`].
    pub fn parse(s: &str) -> Option<Self> {
        [Self::Both, Self::PolicyOnly, Self::Frozen]
            .into_iter()
            .find(|e| e.name() == s)
    }
}

fn one_shard() -> usize {
    1
}

impl PpoConfig {
    /// The paper's PPO constants (clip 0.2, λ 0.95, γ 0.99, entropy 0.01) with the usual
    /// practical settings (ours: value coefficient 0.5, gradient norm 0.5, lr 3·10⁻⁴ annealed).
    pub fn paper(total_timesteps: u64, seed: u64) -> Self {
        PpoConfig {
            n_envs: 8,
            n_steps: 256,
            seq_len: 16,
            n_epochs: 4,
            minibatch_size: 512,
            learning_rate: 3e-4,
            anneal_lr: true,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            ent_coef: 0.01,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            total_timesteps,
            seed,
            grad_shards: 1,
            critic_warmup_iters: 0,
            kl_to_start: None,
            kl_weights: None,
            encoder_training: EncoderTraining::Both,
            normalize_returns: false,
            grad_split_every: 0,
        }
    }

    /// Samples per rollout.
    pub fn rollout_len(&self) -> usize {
        self.n_envs * self.n_steps
    }

    /// Rejects settings the update cannot split.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(TrainError::Config(m.to_string()));
        if self.n_envs == 0 || self.n_steps == 0 || self.n_epochs == 0 {
            return bad("n_envs, n_steps and n_epochs must be positive");
        }
        if self.seq_len == 0 || self.n_steps % self.seq_len != 0 {
            return bad("seq_len must divide n_steps");
        }
        if self.minibatch_size == 0
            || self.minibatch_size % self.seq_len != 0
            || self.minibatch_size > self.rollout_len()
        {
            return bad("minibatch_size must be a multiple of seq_len within the rollout");
        }
        if self.grad_shards == 0 || self.grad_shards > self.minibatch_size / self.seq_len {
            return bad("grad_shards must lie between 1 and the sequences of a minibatch");
        }
        let finite_pos = |x: f64| x.is_finite() && x > 0.0;
        if !finite_pos(self.learning_rate)
            || !finite_pos(self.clip)
            || !finite_pos(self.max_grad_norm)
        {
            return bad("learning_rate, clip and max_grad_norm must be positive");
        }
        if !(0.0..=1.0).contains(&self.gamma) || !(0.0..=1.0).contains(&self.gae_lambda) {
            return bad("gamma and gae_lambda must lie in [0, 1]");
        }
        let non_neg = |x: f64| x.is_finite() && x >= 0.0;
        if !non_neg(self.ent_coef) || !non_neg(self.vf_coef) {
            return bad("ent_coef and vf_coef must be non-negative");
        }
        if self.kl_to_start.is_some_and(|b| !non_neg(b)) {
            return bad("kl_to_start must be finite and non-negative");
        }
        if let Some(w) = &self.kl_weights {
            if self.kl_to_start.is_none() {
                return bad("kl_weights weigh the KL anchor: they need kl_to_start");
            }
            if w.is_empty() || w.iter().any(|&x| !non_neg(x)) {
                return bad("kl_weights must be finite and non-negative, one per action component");
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// TRN-082: the command line's overrides (`--ppo-envs … --ppo-gamma`) replace exactly
    /// their own field; γ outside [0, 1] is refused.
    #[test]
    fn trn_082_size_overrides_replace_their_field_alone() {
        let base = PpoConfig::paper(1024, 3);
        let g = PpoSizes {
            gamma: Some(0.999),
            ..PpoSizes::default()
        }
        .apply(base.clone());
        assert_eq!(g.gamma, 0.999);
        assert_eq!(
            PpoConfig {
                gamma: 0.99,
                ..g.clone()
            },
            base
        );
        let lr = PpoSizes {
            learning_rate: Some(1e-5),
            n_epochs: Some(2),
            ..PpoSizes::default()
        }
        .apply(base.clone());
        assert_eq!((lr.learning_rate, lr.n_epochs, lr.gamma), (1e-5, 2, 0.99));
        assert!(PpoSizes::default().apply(base.clone()) == base);
        let bad = PpoSizes {
            gamma: Some(1.5),
            ..PpoSizes::default()
        }
        .apply(base);
        assert!(bad.validate().is_err());
    }
}
