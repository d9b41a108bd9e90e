//! What the PPO log measures besides the losses: the critic's explained variance, the gradient
//! norm of each parameter group before clipping, and the running scale that
//! `normalize_returns` divides rewards by.

use candle_core::backprop::GradStore;
use candle_core::Var;
use serde::{Deserialize, Serialize};

use crate::error::Result;

/// 1 − Var(ret − v) / Var(ret) over a rollout: 1 when the critic predicts the returns, 0 when
/// it predicts no better than their mean, negative when worse (sb3's `explained_variance`).
/// NaN when the returns do not vary.
pub fn explained_variance(values: &[f32], returns: &[f32]) -> f32 {
    let var = |x: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = x.collect();
        let n = v.len().max(1) as f64;
        let mean = v.iter().sum::<f64>() / n;
        v.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / n
    };
    let var_ret = var(&mut returns.iter().map(|&r| f64::from(r)));
    if var_ret <= 0.0 || !var_ret.is_finite() {
        return f32::NAN;
    }
    let var_res = var(&mut returns
        .iter()
        .zip(values)
        .map(|(&r, &v)| f64::from(r) - f64::from(v)));
    (1.0 - var_res / var_ret) as f32
}

/// The parameter groups whose gradient norms the log reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Group {
    /// Everything before z: tokenizers, ViT or CNN, input statistics.
    Encoder,
    /// The Gaussian actor (`actor.*`).
    Actor,
    /// The critic (`critic.*`).
    Critic,
}

impl Group {
    /// The group of the parameter `name`; `None` for the VAE, which no PPO loss reaches.
    pub fn of(name: &str) -> Option<Group> {
        if name.starts_with("actor.") {
            Some(Group::Actor)
        } else if name.starts_with("critic.") {
            Some(Group::Critic)
        } else if name.starts_with("vae.") {
            None
        } else {
            Some(Group::Encoder)
        }
    }
}

/// L2 norms of one gradient per group.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GroupNorms {
    /// Encoder.
    pub encoder: f64,
    /// Actor.
    pub actor: f64,
    /// Critic.
    pub critic: f64,
}

impl GroupNorms {
    /// The norms of `grads` over `vars`, grouped by name; a variable without a gradient adds
    /// nothing.
    pub fn of(vars: &[(String, Var)], grads: &GradStore) -> Result<Self> {
        Self::of_difference(vars, grads, None)
    }

    /// The norms of `grads − minus` (the part of a gradient that another one leaves), or of
    /// `grads` when `minus` is `None`.
    pub fn of_difference(
        vars: &[(String, Var)],
        grads: &GradStore,
        minus: Option<&GradStore>,
    ) -> Result<Self> {
        let mut sq = [0.0f64; 3];
        for (name, v) in vars {
            let (Some(group), Some(g)) = (Group::of(name), grads.get(v.as_tensor())) else {
                continue;
            };
            let g = match minus.and_then(|m| m.get(v.as_tensor())) {
                Some(h) => (g - h)?,
                None => g.clone(),
            };
            sq[group as usize] += f64::from(g.sqr()?.sum_all()?.to_scalar::<f32>()?);
        }
        Ok(GroupNorms {
            encoder: sq[Group::Encoder as usize].sqrt(),
            actor: sq[Group::Actor as usize].sqrt(),
            critic: sq[Group::Critic as usize].sqrt(),
        })
    }
}

/// The running scale of SB3 `VecNormalize`'s reward normalization: each environment's
/// discounted return R ← γ·R + r (reset at an episode's end) feeds running moments, and a
/// reward is divided by √(Var R + ε). The value target then stays O(1) whatever the reward's
/// units, so the value loss cannot drown the policy gradient under a global norm limit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReturnScale {
    /// Samples merged so far (starts at ε, as SB3's `RunningMeanStd`).
    pub count: f64,
    /// Running mean of R.
    pub mean: f64,
    /// Running variance of R.
    pub var: f64,
    /// Each environment's discounted return so far.
    pub ret: Vec<f64>,
}

/// ε of the scale's denominator and of its initial count.
const SCALE_EPS: f64 = 1e-8;
/// Scaled rewards are clipped at ±this (SB3's `clip_reward`).
const SCALED_REWARD_CLIP: f64 = 10.0;

impl ReturnScale {
    /// A scale for `n_envs` environments, no return seen yet (variance 1).
    pub fn new(n_envs: usize) -> Self {
        ReturnScale {
            count: 1e-4,
            mean: 0.0,
            var: 1.0,
            ret: vec![0.0; n_envs],
        }
    }

    /// Merges one step's raw rewards (one per environment) and returns them scaled; `done`
    /// resets an environment's return after its reward is counted.
    pub fn scale(&mut self, rewards: &[f32], done: &[bool], gamma: f32) -> Vec<f32> {
        let g = f64::from(gamma);
        for (r, &x) in self.ret.iter_mut().zip(rewards) {
            *r = g * *r + f64::from(x);
        }
        self.merge(&self.ret.clone());
        let inv = 1.0 / (self.var + SCALE_EPS).sqrt();
        let out = rewards
            .iter()
            .map(|&x| (f64::from(x) * inv).clamp(-SCALED_REWARD_CLIP, SCALED_REWARD_CLIP) as f32)
            .collect();
        for (r, &d) in self.ret.iter_mut().zip(done) {
            if d {
                *r = 0.0;
            }
        }
        out
    }

    /// Chan et al.'s parallel merge of a batch's moments into the running ones.
    fn merge(&mut self, batch: &[f64]) {
        let n = batch.len() as f64;
        if n == 0.0 {
            return;
        }
        let mean = batch.iter().sum::<f64>() / n;
        let var = batch.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        let total = self.count + n;
        let delta = mean - self.mean;
        let m2 = self.var * self.count + var * n + delta * delta * self.count * n / total;
        self.mean += delta * n / total;
        self.var = m2 / total;
        self.count = total;
    }

    /// The current divisor √(Var R + ε).
    pub fn divisor(&self) -> f64 {
        (self.var + SCALE_EPS).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trn_070_explained_variance_matches_hand_computed() {
        // ret = [1, 2, 3, 4]: Var = 1.25. Residuals [0, 0, 0, 1]: mean 0.25, Var 0.1875.
        let ev = explained_variance(&[1.0, 2.0, 3.0, 3.0], &[1.0, 2.0, 3.0, 4.0]);
        assert!((ev - (1.0 - 0.1875 / 1.25) as f32).abs() < 1e-6, "{ev}");
        assert_eq!(explained_variance(&[1.0, 2.0], &[1.0, 2.0]), 1.0);
        // Predicting the mean explains nothing.
        assert!(explained_variance(&[2.5; 4], &[1.0, 2.0, 3.0, 4.0]).abs() < 1e-6);
        assert!(explained_variance(&[0.0; 3], &[5.0; 3]).is_nan());
    }

    #[test]
    fn trn_071_return_scale_matches_hand_computed() {
        // One environment, γ = 0.5, rewards 2 then 4 (done after the second), then 1.
        let mut s = ReturnScale::new(1);
        // R = 2: the merge of one sample 2 into (count 1e-4, mean 0, var 1).
        let c = 1e-4;
        let (m1, v1) = {
            let total = c + 1.0;
            let delta = 2.0;
            let m2 = 1.0 * c + 0.0 + delta * delta * c / total;
            (delta / total, m2 / total)
        };
        let r1 = s.scale(&[2.0], &[false], 0.5);
        assert!((s.mean - m1).abs() < 1e-12 && (s.var - v1).abs() < 1e-12);
        // √v1 ≈ 0.02: 2 / √v1 is far above the clip.
        assert_eq!(r1[0], SCALED_REWARD_CLIP as f32);
        // R = 0.5·2 + 4 = 5, then reset by done.
        let r2 = s.scale(&[4.0], &[true], 0.5);
        assert_eq!(s.ret, vec![0.0]);
        let total = c + 2.0;
        let delta = 5.0 - m1;
        let v2 = (v1 * (c + 1.0) + delta * delta * (c + 1.0) / total) / total;
        assert!((s.mean - 7.0 / total).abs() < 1e-9, "{}", s.mean);
        assert!((s.var - v2).abs() < 1e-9, "{} {v2}", s.var);
        assert!((f64::from(r2[0]) - 4.0 / (v2 + SCALE_EPS).sqrt()).abs() < 1e-5);
        // After the reset R = 1, not 0.5·5 + 1.
        let _ = s.scale(&[1.0], &[false], 0.5);
        assert_eq!(s.ret, vec![1.0]);
        // A reward far above the scale is clipped at ±10.
        let mut t = ReturnScale::new(1);
        t.var = 1e-6;
        assert_eq!(t.scale(&[-1e3], &[false], 0.0)[0], -10.0);
    }

    #[test]
    fn trn_072_groups_follow_parameter_names() {
        assert_eq!(Group::of("actor.mean.w"), Some(Group::Actor));
        assert_eq!(Group::of("critic.lstm.w_ih"), Some(Group::Critic));
        assert_eq!(Group::of("vit.blocks.0.attn.qkv.w"), Some(Group::Encoder));
        assert_eq!(Group::of("obs_norm.mean"), Some(Group::Encoder));
        assert_eq!(Group::of("vae.enc.fc.w"), None);
    }
}
