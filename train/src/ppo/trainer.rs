//! The PPO loop: a rollout from the environments in parallel, GAE, then epochs of clipped
//! updates over minibatches of critic sequences (sb3-contrib RecurrentPPO pattern: each
//! sequence starts from the hidden state stored at its first step and is reset at episode
//! starts inside it; sequences are full length, so no padding is needed).

use std::collections::VecDeque;
use std::time::Instant;

use candle_core::backprop::GradStore;
use candle_core::{Device, Tensor, Var, D};
use models::actor_critic::LstmState;
use models::shards::sharded_gradients;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::config::{EncoderTraining, PpoConfig};
use super::diagnostics::{explained_variance, GroupNorms, ReturnScale};
use super::env::{EnvStep, TrainEnv};
use super::gae::{gae, normalize};
use super::loss::{clipped_surrogate, gaussian_kl, ratio_diagnostics, weighted_gaussian_kl};
use super::net::PolicyNet;
use crate::error::{Result, TrainError};
use crate::optim::{Adam, AdamConfig};
use crate::rng::TrainRng;

mod log;
mod rollout;
mod shards;
#[cfg(test)]
mod tests;

use log::UpdateSums;
pub use log::{LogRow, LOG_HEADER};
pub use shards::encode_in_shards;
use shards::{shard_loss, sum_figures, ShardFigures, Terms};

/// Episodes the moving averages of the log cover.
pub const LOG_WINDOW: usize = 20;

/// Extra figures of one update, for tests and diagnostics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UpdateStats {
    /// max |r − 1| over the first minibatch of the update (0 when nothing has changed yet).
    pub first_minibatch_max_ratio_dev: f32,
    /// Largest global gradient norm seen before clipping.
    pub max_grad_norm_seen: f64,
    /// Wall seconds of the rollout (policy, critic and environment steps).
    pub rollout_s: f64,
    /// Of the rollout, the environments' steps and resets.
    pub plant_s: f64,
    /// Of the rollout, the KL anchor's mean actions.
    pub anchor_s: f64,
    /// Wall seconds of the update (the epochs of minibatch gradient steps).
    pub update_s: f64,
    /// Mean KL(π_θ ‖ π₀) toward the PPO start over the update's minibatches (0 without
    /// `kl_to_start`).
    pub kl_to_start: f64,
}

/// What an episode in progress needs to be replayed on resume.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeTrace {
    /// Reset seed.
    pub seed: u64,
    /// Training timesteps at the reset (curriculum).
    pub reset_timesteps: u64,
    /// Episodes this environment started before this one.
    pub index: u64,
    /// Actions applied since the reset, flattened.
    pub actions: Vec<f32>,
    /// Return so far.
    pub ret: f64,
}

/// The seed of episode `index` of environment `env` in run `seed`: far above the small seeds
/// evaluation campaigns use, so training never sees an evaluation episode.
pub fn episode_seed(seed: u64, env: usize, index: u64) -> u64 {
    let mut r = TrainRng::from_state(seed ^ ((env as u64) << 40) ^ index.wrapping_mul(0x2545_F491));
    r.next_u64() | (1 << 62)
}

/// Everything of a run besides the network, the optimizer moments and the environments.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainerState {
    /// The settings.
    pub cfg: PpoConfig,
    /// Adam's step count.
    pub adam_step: u64,
    /// The trainer's RNG.
    pub rng_state: u64,
    /// Environment steps so far.
    pub timesteps: u64,
    /// Rollouts so far.
    pub iterations: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// (return, success) of the latest finished episodes.
    pub recent: VecDeque<(f32, bool)>,
    /// Each environment's next step starts an episode.
    pub start: Vec<bool>,
    /// Critic state h, `[n_envs · H]`.
    pub state_h: Vec<f32>,
    /// Critic state c.
    pub state_c: Vec<f32>,
    /// The episodes in progress.
    pub traces: Vec<EpisodeTrace>,
    /// The log so far, as CSV rows (JSON has no NaN).
    pub rows: Vec<String>,
    /// The environments' [`TrainEnv::identity`]; `None` in a checkpoint written before it was
    /// recorded, which reads as [`TrainEnv::legacy_identity`].
    #[serde(default)]
    pub env_identity: Option<String>,
    /// The running reward scale under `normalize_returns` (`None` without, and in a
    /// checkpoint written before it).
    #[serde(default)]
    pub return_scale: Option<ReturnScale>,
}

/// A PPO run.
pub struct Ppo<N: PolicyNet, E: TrainEnv<Obs = N::Obs>> {
    cfg: PpoConfig,
    net: N,
    adam: Adam,
    rng: TrainRng,
    envs: Vec<E>,
    obs: Vec<N::Obs>,
    start: Vec<bool>,
    state: LstmState,
    traces: Vec<EpisodeTrace>,
    timesteps: u64,
    iterations: u64,
    episodes: u64,
    recent: VecDeque<(f32, bool)>,
    rows: Vec<LogRow>,
    last_stats: UpdateStats,
    /// The policy the PPO phase started from, frozen (`kl_to_start`'s π₀).
    anchor: Option<N>,
    /// The reward scale of `normalize_returns`.
    return_scale: Option<ReturnScale>,
}

struct Rollout<O> {
    obs: Vec<O>,
    actions: Vec<f32>,
    log_prob: Vec<f32>,
    values: Vec<f32>,
    rewards: Vec<f32>,
    done: Vec<bool>,
    start: Vec<f32>,
    h_in: Vec<f32>,
    c_in: Vec<f32>,
    /// π₀'s mean action at each step `[·, A]` (empty without `kl_to_start`).
    anchor_mean: Vec<f32>,
    /// z of each step `[·, d]`, kept for the update when the encoder is frozen (empty
    /// otherwise).
    z: Vec<f32>,
}

/// The bits of every encoder parameter of `net`, in name order.
fn encoder_bits<N: PolicyNet>(net: &N) -> Result<Vec<u32>> {
    let mut out = Vec::new();
    for (name, v) in net.params().vars() {
        if super::diagnostics::Group::of(name) == Some(super::diagnostics::Group::Encoder) {
            let x: Vec<f32> = v.as_tensor().flatten_all()?.to_vec1()?;
            out.extend(x.iter().map(|f| f.to_bits()));
        }
    }
    Ok(out)
}

fn rows_of(t: &Tensor) -> Result<Vec<f32>> {
    Ok(t.flatten_all()?.to_vec1()?)
}

/// One minibatch of an update: `n_seq` critic sequences of `seq_len` steps; `idx` holds
/// their rollout indices time-major (step t of sequence j at `t · n_seq + j`), `adv` the
/// minibatch's normalized advantages in the same order.
struct Minibatch<'a, O> {
    ro: &'a Rollout<O>,
    idx: &'a [usize],
    adv: &'a [f32],
    ret: &'a [f32],
    seq_len: usize,
    n_seq: usize,
    a_dim: usize,
    h_dim: usize,
    z_dim: usize,
}

impl<N: PolicyNet, E: TrainEnv<Obs = N::Obs>> Ppo<N, E> {
    /// A fresh run: every environment reset with its first episode seed.
    pub fn new(cfg: PpoConfig, net: N, mut envs: Vec<E>) -> Result<Self> {
        cfg.validate()?;
        let a_dim = net.actor().log_std().dim(0)?;
        if let Some(w) = cfg.kl_weights.as_ref().filter(|w| w.len() != a_dim) {
            return Err(TrainError::Config(format!(
                "kl_weights has {} values for {a_dim} action components",
                w.len()
            )));
        }
        if envs.len() != cfg.n_envs {
            return Err(TrainError::Config(format!(
                "{} environments given, config says {}",
                envs.len(),
                cfg.n_envs
            )));
        }
        let adam = Adam::new(net.params(), AdamConfig::default())?;
        let state = net.critic().initial_state(cfg.n_envs)?;
        let mut traces = Vec::with_capacity(cfg.n_envs);
        let mut obs = Vec::with_capacity(cfg.n_envs);
        for (e, env) in envs.iter_mut().enumerate() {
            let seed = episode_seed(cfg.seed, e, 0);
            obs.push(env.reset(seed, 0)?);
            traces.push(EpisodeTrace {
                seed,
                reset_timesteps: 0,
                index: 0,
                actions: Vec::new(),
                ret: 0.0,
            });
        }
        let cfg_scale = cfg.normalize_returns.then(|| ReturnScale::new(cfg.n_envs));
        Ok(Ppo {
            rng: TrainRng::new(cfg.seed),
            start: vec![true; cfg.n_envs],
            cfg,
            net,
            adam,
            envs,
            obs,
            state,
            traces,
            timesteps: 0,
            iterations: 0,
            episodes: 0,
            recent: VecDeque::new(),
            rows: Vec::new(),
            last_stats: UpdateStats::default(),
            anchor: None,
            return_scale: cfg_scale,
        })
    }

    /// Sets π₀ of `kl_to_start`, the frozen policy the PPO phase started from (a restored run
    /// gets it again from the same file: it is not in the checkpoint). Its action width must
    /// be the trained network's.
    pub fn with_anchor(mut self, anchor: N) -> Result<Self> {
        let (a, b) = (
            anchor.actor().log_std().dim(0)?,
            self.net.actor().log_std().dim(0)?,
        );
        if a != b {
            return Err(TrainError::Config(format!(
                "the KL anchor acts in {a} dimensions, the network in {b}"
            )));
        }
        // A frozen encoder's z is the anchor's too (the PPO start is where it froze), so the
        // rollout reads π₀'s mean from the same z instead of encoding every step twice.
        if self.cfg.encoder_training == EncoderTraining::Frozen
            && encoder_bits(&anchor)? != encoder_bits(&self.net)?
        {
            return Err(TrainError::Config(
                "a frozen encoder must be the KL anchor's: the anchor's encoder differs".into(),
            ));
        }
        self.anchor = Some(anchor);
        Ok(self)
    }

    /// The network.
    pub fn net(&self) -> &N {
        &self.net
    }

    /// The settings.
    pub fn config(&self) -> &PpoConfig {
        &self.cfg
    }

    /// Environment steps so far.
    pub fn timesteps(&self) -> u64 {
        self.timesteps
    }

    /// The log so far.
    pub fn rows(&self) -> &[LogRow] {
        &self.rows
    }

    /// Whether the run has used its timesteps.
    pub fn finished(&self) -> bool {
        self.timesteps >= self.cfg.total_timesteps
    }

    /// Figures of the latest update.
    pub fn last_stats(&self) -> UpdateStats {
        self.last_stats
    }

    /// The learning rate of the next update.
    pub fn learning_rate(&self) -> f64 {
        if !self.cfg.anneal_lr || self.cfg.total_timesteps == 0 {
            return self.cfg.learning_rate;
        }
        let frac = 1.0 - self.timesteps as f64 / self.cfg.total_timesteps as f64;
        self.cfg.learning_rate * frac.max(0.0)
    }

    fn batch_values(&self, obs: &[&N::Obs], state: &LstmState, start: &[f32]) -> Result<Vec<f32>> {
        let z = self.net.encode(obs)?;
        let n = obs.len();
        let st = Tensor::from_slice(start, (1, n), z.device())?;
        let (v, _) = self.net.value_sequence(&z, obs, 1, n, &st, state)?;
        rows_of(&v)
    }

    /// The gradient of the `terms` of the loss over the critic sequences `mb` ((environment,
    /// chunk) pairs) of rollout `ro`, computed in `shards` groups of sequences side by side,
    /// and its figures.
    #[allow(clippy::too_many_arguments)]
    fn minibatch_gradient(
        &self,
        ro: &Rollout<N::Obs>,
        adv: &[f32],
        ret: &[f32],
        mb: &[(usize, usize)],
        shards: usize,
        terms: Terms,
    ) -> Result<(GradStore, ShardFigures)> {
        let (n, l, m) = (self.cfg.n_envs, self.cfg.seq_len, mb.len());
        let idx: Vec<usize> = (0..l)
            .flat_map(|t| mb.iter().map(move |&(e, k)| (k * l + t) * n + e))
            .collect();
        // Advantages are normalized over the whole minibatch, before any split.
        let adv_mb = normalize(&idx.iter().map(|&i| adv[i]).collect::<Vec<f32>>());
        let batch = Minibatch {
            ro,
            idx: &idx,
            adv: &adv_mb,
            ret,
            seq_len: l,
            n_seq: m,
            a_dim: self.net.actor().log_std().dim(0)?,
            h_dim: self.state.h.dim(D::Minus1)?,
            z_dim: ro.z.len() / ro.obs.len().max(1),
        };
        let dev = self.net.params().device();
        let vars: Vec<&Var> = self.adam.vars().iter().map(|(_, v)| v).collect();
        let (net, cfg) = (&self.net, &self.cfg);
        let log_std0 = self.anchor.as_ref().map(|a| a.actor().log_std().detach());
        let (grads, parts) = sharded_gradients(m, shards, &vars, |seqs| {
            shard_loss(net, cfg, log_std0.as_ref(), &batch, seqs, terms, dev)
        })?;
        Ok((grads, sum_figures(parts)))
    }

    /// One rollout and one update; returns the log row.
    pub fn iterate(&mut self) -> Result<LogRow> {
        let t0 = Instant::now();
        let lr = self.learning_rate();
        let (ro, last, times) = self.collect()?;
        let rollout_s = t0.elapsed().as_secs_f64();
        let (adv, ret) = gae(
            &ro.rewards,
            &ro.values,
            &ro.done,
            &last,
            self.cfg.gamma,
            self.cfg.gae_lambda,
        );
        let ev = explained_variance(&ro.values, &ret);
        let (n, l) = (self.cfg.n_envs, self.cfg.seq_len);
        let chunks = self.cfg.n_steps / l;
        let mut seqs: Vec<(usize, usize)> = (0..n)
            .flat_map(|e| (0..chunks).map(move |k| (e, k)))
            .collect();
        let per_mb = self.cfg.minibatch_size / l;
        let shards = self.cfg.grad_shards;
        let terms = if self.iterations < self.cfg.critic_warmup_iters {
            Terms::CriticWarmup
        } else {
            Terms::Full
        };
        let split = self.cfg.grad_split_every > 0
            && self.iterations % self.cfg.grad_split_every == 0
            && terms == Terms::Full;
        let mut sums = UpdateSums::default();
        let (mut split_value, mut split_policy) = (f64::NAN, f64::NAN);
        let mut stats = UpdateStats::default();
        let mut first = true;
        for _ in 0..self.cfg.n_epochs {
            self.rng.shuffle(&mut seqs);
            for mb in seqs.chunks(per_mb) {
                if mb.len() < per_mb {
                    continue;
                }
                let (grads, part) = self.minibatch_gradient(&ro, &adv, &ret, mb, shards, terms)?;
                let (clip_fraction, approx_kl) =
                    ratio_diagnostics(&part.ratio, &part.log_ratio, self.cfg.clip);
                let groups = GroupNorms::of(self.adam.vars(), &grads)?;
                if first {
                    stats.first_minibatch_max_ratio_dev = part
                        .ratio
                        .iter()
                        .map(|x| (x - 1.0).abs())
                        .fold(0.0, f32::max);
                    if split {
                        // The value loss's share of the encoder's gradient, and the rest's: the
                        // gradient is linear in the loss, so the rest is the difference.
                        let (value, _) = self.minibatch_gradient(
                            &ro,
                            &adv,
                            &ret,
                            mb,
                            shards,
                            Terms::ValueAlone,
                        )?;
                        let vars = self.adam.vars();
                        split_value = GroupNorms::of(vars, &value)?.encoder;
                        split_policy =
                            GroupNorms::of_difference(vars, &grads, Some(&value))?.encoder;
                    }
                    first = false;
                }
                let norm = self.adam.step(&grads, lr, self.cfg.max_grad_norm)?;
                stats.max_grad_norm_seen = stats.max_grad_norm_seen.max(norm);
                sums.add(&part, approx_kl, clip_fraction, norm, groups);
            }
        }
        // After the update, so the ratio of its first minibatch stays exactly 1: every
        // minibatch is evaluated with the statistics the rollout was flown with. A frozen
        // encoder keeps its statistics too: they are part of the features it froze.
        if self.cfg.encoder_training != EncoderTraining::Frozen {
            self.net
                .update_input_stats(&ro.obs.iter().collect::<Vec<_>>())?;
        }
        self.iterations += 1;
        stats.rollout_s = rollout_s;
        stats.plant_s = times.plant_s;
        stats.anchor_s = times.anchor_s;
        stats.update_s = t0.elapsed().as_secs_f64() - rollout_s;
        let c = f64::from(sums.count.max(1));
        stats.kl_to_start = sums.kl0 / c;
        self.last_stats = stats;
        let (mr, sr) = if self.recent.is_empty() {
            (f32::NAN, f32::NAN)
        } else {
            let k = self.recent.len() as f32;
            (
                self.recent.iter().map(|r| r.0).sum::<f32>() / k,
                self.recent.iter().filter(|r| r.1).count() as f32 / k,
            )
        };
        let std = rows_of(&self.net.actor().log_std().exp()?)?;
        let mean = |x: f64| (x / c) as f32;
        let row = LogRow {
            timesteps: self.timesteps,
            episodes: self.episodes,
            mean_reward_20: mr,
            success_rate_20: sr,
            policy_loss: mean(sums.policy),
            value_loss: mean(sums.value),
            entropy: self.net.entropy()?.to_scalar::<f32>()?,
            approx_kl: mean(sums.approx_kl),
            clip_fraction: mean(sums.clip_fraction),
            steps_per_s: (self.cfg.rollout_len() as f64 / t0.elapsed().as_secs_f64().max(1e-9))
                as f32,
            kl_to_start: mean(sums.kl0),
            explained_variance: ev,
            action_std: std.iter().sum::<f32>() / std.len().max(1) as f32,
            grad_norm: mean(sums.grad_norm),
            grad_encoder: mean(sums.groups.encoder),
            grad_actor: mean(sums.groups.actor),
            grad_critic: mean(sums.groups.critic),
            encoder_grad_value: split_value as f32,
            encoder_grad_policy: split_policy as f32,
            reward_scale: self
                .return_scale
                .as_ref()
                .map_or(1.0, |r| r.divisor() as f32),
            rollout_s: stats.rollout_s as f32,
            update_s: stats.update_s as f32,
        };
        self.rows.push(row.clone());
        Ok(row)
    }

    /// The run's state besides network, moments and environments.
    pub fn state(&self) -> Result<TrainerState> {
        Ok(TrainerState {
            cfg: self.cfg.clone(),
            adam_step: self.adam.step_count(),
            rng_state: self.rng.state(),
            timesteps: self.timesteps,
            iterations: self.iterations,
            episodes: self.episodes,
            recent: self.recent.clone(),
            start: self.start.clone(),
            state_h: rows_of(&self.state.h)?,
            state_c: rows_of(&self.state.c)?,
            traces: self.traces.clone(),
            rows: self.rows.iter().map(LogRow::csv).collect(),
            env_identity: Some(self.envs.first().map(E::identity).unwrap_or_default()),
            return_scale: self.return_scale.clone(),
        })
    }

    /// The optimizer (its moments are part of a checkpoint).
    pub fn optimizer(&self) -> &Adam {
        &self.adam
    }

    /// Rebuilds a run from `state`, with `net` and the optimizer's moments already loaded by the
    /// caller; every episode in progress is replayed from its seed and actions.
    pub fn restore(state: TrainerState, net: N, envs: Vec<E>, adam: Adam) -> Result<Self> {
        let mut ppo = Ppo::new(state.cfg.clone(), net, envs)?;
        let (n, h) = (ppo.cfg.n_envs, ppo.state.h.dim(D::Minus1)?);
        if state.traces.len() != n || state.start.len() != n || state.state_h.len() != n * h {
            return Err(TrainError::Checkpoint(
                "state does not match the environments or the critic".into(),
            ));
        }
        let recorded = match &state.env_identity {
            Some(id) => id.clone(),
            None => ppo.envs.first().map(E::legacy_identity).unwrap_or_default(),
        };
        if let Some(other) = ppo.envs.iter().map(E::identity).find(|id| *id != recorded) {
            return Err(TrainError::Checkpoint(format!(
                "the checkpoint's environment was `{recorded}`, this run's is `{other}`"
            )));
        }
        let a_dim = ppo.net.actor().log_std().dim(0)?;
        let replayed: Vec<Result<N::Obs>> = ppo
            .envs
            .par_iter_mut()
            .zip(state.traces.par_iter())
            .map(|(env, tr)| {
                let mut obs = env.reset(tr.seed, tr.reset_timesteps)?;
                for a in tr.actions.chunks(a_dim) {
                    let s = env.step(a)?;
                    if s.terminated || s.truncated {
                        return Err(TrainError::Checkpoint(
                            "replayed episode ended early".into(),
                        ));
                    }
                    obs = s.obs;
                }
                Ok(obs)
            })
            .collect();
        for (e, o) in replayed.into_iter().enumerate() {
            ppo.obs[e] = o?;
        }
        let mut adam = adam;
        adam.set_step_count(state.adam_step);
        ppo.adam = adam;
        ppo.rng = TrainRng::from_state(state.rng_state);
        ppo.timesteps = state.timesteps;
        ppo.iterations = state.iterations;
        ppo.episodes = state.episodes;
        ppo.recent = state.recent;
        ppo.start = state.start;
        if ppo.cfg.normalize_returns {
            ppo.return_scale = Some(state.return_scale.ok_or_else(|| {
                TrainError::Checkpoint(
                    "normalize_returns is set but no reward scale was saved".into(),
                )
            })?);
        }
        let dev = ppo.net.params().device().clone();
        ppo.state = LstmState {
            h: Tensor::from_vec(state.state_h, (n, h), &dev)?,
            c: Tensor::from_vec(state.state_c, (n, h), &dev)?,
        };
        ppo.traces = state.traces;
        ppo.rows = state
            .rows
            .iter()
            .map(|l| LogRow::parse(l).ok_or(TrainError::Checkpoint(format!("bad log row `{l}`"))))
            .collect::<Result<Vec<_>>>()?;
        Ok(ppo)
    }
}
