//! The training log's row: one rollout and update, as CSV (old ten-column logs still parse),
//! and the update's running sums it is made from.

use serde::{Deserialize, Serialize};

use super::shards::ShardFigures;
use crate::ppo::diagnostics::GroupNorms;

/// One row of the training log (one rollout + update).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogRow {
    /// Environment steps so far.
    pub timesteps: u64,
    /// Episodes finished so far.
    pub episodes: u64,
    /// Mean return of the last 20 episodes (NaN before the first).
    pub mean_reward_20: f32,
    /// Success rate of the last 20 episodes, flown by the stochastic policy (NaN before the
    /// first).
    pub success_rate_20: f32,
    /// Mean clipped-surrogate loss of the update.
    pub policy_loss: f32,
    /// Mean value loss (in the scaled reward's units under `normalize_returns`).
    pub value_loss: f32,
    /// Policy entropy after the update.
    pub entropy: f32,
    /// Mean approximate KL.
    pub approx_kl: f32,
    /// Mean clip fraction.
    pub clip_fraction: f32,
    /// Environment steps per wall-clock second of this rollout + update.
    pub steps_per_s: f32,
    /// Mean KL(π_θ ‖ π₀) toward the PPO start over the update (0 without `kl_to_start`).
    pub kl_to_start: f32,
    /// The critic's explained variance over the rollout, before the update.
    pub explained_variance: f32,
    /// Mean σ of the Gaussian after the update (in units of full thrust/torque).
    pub action_std: f32,
    /// Mean global gradient norm before clipping, over the update's minibatches.
    pub grad_norm: f32,
    /// Mean gradient norm of the encoder's parameters before clipping.
    pub grad_encoder: f32,
    /// The same for the actor.
    pub grad_actor: f32,
    /// The same for the critic.
    pub grad_critic: f32,
    /// The encoder's gradient norm from the value loss alone, on the first minibatch (NaN on
    /// iterations without the split, `grad_split_every`).
    pub encoder_grad_value: f32,
    /// The encoder's gradient norm from the rest of the loss (policy, entropy, KL anchor).
    pub encoder_grad_policy: f32,
    /// The divisor of the rewards under `normalize_returns` (1 without).
    pub reward_scale: f32,
    /// Wall seconds of the rollout.
    pub rollout_s: f32,
    /// Wall seconds of the update.
    pub update_s: f32,
}

/// The CSV header of [`LogRow`].
pub const LOG_HEADER: &str = "timesteps,episodes,mean_reward_20,success_rate_20,policy_loss,value_loss,entropy,approx_kl,clip_fraction,steps_per_s,kl_to_start,explained_variance,action_std,grad_norm,grad_encoder,grad_actor,grad_critic,encoder_grad_value,encoder_grad_policy,reward_scale,rollout_s,update_s";

/// Columns of a log written before the diagnostics (the first ten of [`LOG_HEADER`]).
const LEGACY_COLUMNS: usize = 10;

impl LogRow {
    /// The floating-point columns after `episodes`, in [`LOG_HEADER`]'s order.
    pub fn floats(&self) -> [f32; 20] {
        [
            self.mean_reward_20,
            self.success_rate_20,
            self.policy_loss,
            self.value_loss,
            self.entropy,
            self.approx_kl,
            self.clip_fraction,
            self.steps_per_s,
            self.kl_to_start,
            self.explained_variance,
            self.action_std,
            self.grad_norm,
            self.grad_encoder,
            self.grad_actor,
            self.grad_critic,
            self.encoder_grad_value,
            self.encoder_grad_policy,
            self.reward_scale,
            self.rollout_s,
            self.update_s,
        ]
    }

    /// The row as CSV.
    pub fn csv(&self) -> String {
        let mut out = format!("{},{}", self.timesteps, self.episodes);
        for x in self.floats() {
            out.push_str(&format!(",{x}"));
        }
        out
    }

    /// Parses a row [`LogRow::csv`] wrote (exact: floats print in their shortest round-trip
    /// form, NaN as `NaN`). A row of a log older than the diagnostics has ten columns; its
    /// missing figures read NaN.
    pub fn parse(line: &str) -> Option<LogRow> {
        let f: Vec<&str> = line.trim().split(',').collect();
        let full = LOG_HEADER.split(',').count();
        if f.len() != full && f.len() != LEGACY_COLUMNS {
            return None;
        }
        let mut x = [f32::NAN; 20];
        for (slot, s) in x.iter_mut().zip(&f[2..]) {
            *slot = s.parse::<f32>().ok()?;
        }
        Some(LogRow {
            timesteps: f[0].parse().ok()?,
            episodes: f[1].parse().ok()?,
            mean_reward_20: x[0],
            success_rate_20: x[1],
            policy_loss: x[2],
            value_loss: x[3],
            entropy: x[4],
            approx_kl: x[5],
            clip_fraction: x[6],
            steps_per_s: x[7],
            kl_to_start: x[8],
            explained_variance: x[9],
            action_std: x[10],
            grad_norm: x[11],
            grad_encoder: x[12],
            grad_actor: x[13],
            grad_critic: x[14],
            encoder_grad_value: x[15],
            encoder_grad_policy: x[16],
            reward_scale: x[17],
            rollout_s: x[18],
            update_s: x[19],
        })
    }

    /// Everything except the wall-clock figures (the determinism checks).
    pub fn same_numbers(&self, o: &LogRow) -> bool {
        // steps_per_s, rollout_s and update_s (indices 7, 18, 19) are wall-clock figures.
        let wall = [7, 18, 19];
        self.timesteps == o.timesteps
            && self.episodes == o.episodes
            && self
                .floats()
                .iter()
                .zip(o.floats())
                .enumerate()
                .all(|(i, (a, b))| wall.contains(&i) || a.to_bits() == b.to_bits())
    }
}

/// The update's running sums for the log row.
#[derive(Debug, Default)]
pub(super) struct UpdateSums {
    pub(super) policy: f64,
    pub(super) value: f64,
    pub(super) approx_kl: f64,
    pub(super) clip_fraction: f64,
    pub(super) kl0: f64,
    pub(super) grad_norm: f64,
    pub(super) groups: GroupNorms,
    pub(super) count: u32,
}

impl UpdateSums {
    pub(super) fn add(
        &mut self,
        f: &ShardFigures,
        approx_kl: f32,
        clip: f32,
        norm: f64,
        g: GroupNorms,
    ) {
        self.policy += f.policy_loss;
        self.value += f.value_loss;
        self.kl0 += f.kl_to_start;
        self.approx_kl += f64::from(approx_kl);
        self.clip_fraction += f64::from(clip);
        self.grad_norm += norm;
        self.groups.encoder += g.encoder;
        self.groups.actor += g.actor;
        self.groups.critic += g.critic;
        self.count += 1;
    }
}
