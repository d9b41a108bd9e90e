//! The SAC run: teacher collection → behaviour cloning → critic warm-up → online SAC, with the
//! episode bookkeeping, the CSV rows and the checkpoints.
//!
//! A checkpoint holds the networks, α, every optimizer's moments, the RNG and the counters, the
//! environment's identity ([`SacEnv::identity`], checked on resume), and the *episode log* (seed, curriculum time and actions of every episode flown) instead of the
//! replay buffer: the plant is deterministic, so a resume re-flies the log to rebuild the buffer
//! and the open episode exactly, from ~24 bytes a step instead of ~25 KB.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use models::candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};

use super::core::{
    ActorBc, ActorTerm, Awr, BcLoss, SacHyper, SacLearner, UpdateParts, UpdateStats,
};
use super::dagger::{aggregate_batch, fly_round, SacDagger, SacDaggerRound};
use super::nets::SacNets;
use super::replay::{Features, Replay, Transition};
use crate::error::{io_err, Result, TrainError};
use crate::rng::{hashed_episode_seed as episode_seed, TrainRng};

mod checkpoint;
mod imitation;
mod log;
mod updates;

pub use log::{LogRow, Phase, CSV_HEADER};
pub use updates::draw_minibatch;

pub use crate::step::EnvStep;

/// An environment SAC can fly, with a teacher for the warm start.
pub trait SacEnv {
    /// The stored observation.
    type Obs: Clone;
    /// Starts an episode from `seed` with the curriculum at `timesteps`.
    fn reset(&mut self, seed: u64, timesteps: u64) -> Result<Self::Obs>;
    /// One step with `action` in [−1, 1]^A.
    fn step(&mut self, action: &[f32]) -> Result<EnvStep<Self::Obs>>;
    /// The teacher's action for the current state.
    fn teacher_action(&mut self) -> Result<Vec<f32>>;
    /// Lets the teacher see the current observation without labelling it ([`Self::teacher_action`]
    /// observes as it labels). A DAgger round labels only every few decisions and calls this on
    /// the others: a teacher that keeps state from its observations (the plant's MPC keeps the
    /// last LiDAR sweep's obstacles) must not miss them.
    fn teacher_observe(&mut self) -> Result<()> {
        Ok(())
    }
    /// What of the environment is not in [`SacRunConfig`] but shapes the run (the plant's
    /// teacher MPC approach, say). A checkpoint records it and a resume over an environment
    /// that describes itself otherwise is refused, so a manifest never names a teacher the
    /// run did not have.
    fn identity(&self) -> String {
        String::new()
    }
    /// The identity of a run whose checkpoint predates the record (what such runs were
    /// trained with).
    fn legacy_identity(&self) -> String {
        self.identity()
    }
}

/// A run's schedule and sizes (the budget).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SacRunConfig {
    /// Seeds the networks, the RNG and the episode seeds.
    pub seed: u64,
    /// Environment steps flown by the teacher into the buffer.
    pub teacher_samples: u64,
    /// Behaviour-cloning gradient steps on the teacher transitions.
    pub bc_updates: u64,
    /// Behaviour-cloning minibatch.
    pub bc_batch: usize,
    /// Behaviour-cloning loss (the likelihood by default, as the shipped `sac-cnn` was cloned).
    #[serde(default)]
    pub bc_loss: BcLoss,
    /// DAgger rounds after the behaviour cloning (none by default: plain cloning).
    #[serde(default)]
    pub dagger: SacDagger,
    /// κ of the TD3+BC term ([`ActorBc`]) in the online actor loss, over the teacher's
    /// transitions still in the replay (none: plain SAC, what runs before this field were).
    #[serde(default)]
    pub actor_bc_kappa: Option<f64>,
    /// The TD3+BC term's data also holds DAgger's labels (the actor's own states), kept in
    /// memory past the imitation. They are not in a checkpoint (~46 KB an observation), so
    /// such a run cannot resume once its imitation is over.
    #[serde(default)]
    pub actor_bc_labels: bool,
    /// Critic-only updates after cloning (policy evaluation before the actor moves).
    pub critic_warmup_updates: u64,
    /// Online SAC environment steps.
    pub timesteps: u64,
    /// Gradient rounds every this many environment steps.
    pub update_every: u64,
    /// Gradient steps per round.
    pub updates_per_round: u64,
    /// SAC minibatch.
    pub batch_size: usize,
    /// Replay capacity, transitions.
    pub replay_capacity: usize,
    /// Online steps before the first update (random-policy warm-up without a teacher).
    pub learning_starts: u64,
    /// A CSV row every this many online steps.
    pub log_every: u64,
    /// SAC hyperparameters.
    pub hyper: SacHyper,
    /// Keep the frozen encoder's z of every transition once the imitation is over, so an
    /// update reads z instead of encoding its minibatch twice (needs `hyper.frozen_encoder`).
    /// Each z is one encode of one observation, made when the step is flown.
    #[serde(default)]
    pub cache_features: bool,
    /// The share of every SAC minibatch drawn from the teacher's transitions, the rest from
    /// the online ones (RLPD's symmetric sampling is 0.5). 0: uniform over the whole buffer,
    /// what runs before this field did.
    #[serde(default)]
    pub teacher_fraction: f64,
    /// λ of an advantage-weighted regression ([`Awr`]) in place of SAC's actor objective, its
    /// per-component weights those of the teacher's labels (none: SAC's objective).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actor_awr: Option<f64>,
    /// The networks the run starts from, in place of its own imitation (`aeronav train-sac
    /// --sac-from`): a run with it clones nothing, and its teacher's transitions only fill
    /// the buffer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_from: Option<std::path::PathBuf>,
}

impl SacRunConfig {
    fn validate(&self) -> Result<()> {
        if self.update_every == 0
            || self.log_every == 0
            || self.batch_size == 0
            || self.bc_batch == 0
        {
            return Err(TrainError::Config(
                "update_every, log_every and the batch sizes must be positive".into(),
            ));
        }
        if self.bc_updates > 0 && self.teacher_samples == 0 {
            return Err(TrainError::Config(
                "behaviour cloning needs teacher samples".into(),
            ));
        }
        if self.dagger.rounds > 0 && self.bc_updates == 0 {
            return Err(TrainError::Config(
                "DAgger flies the behaviour-cloned actor: it needs behaviour cloning first".into(),
            ));
        }
        if let Some(k) = self.actor_bc_kappa {
            if !(k.is_finite() && k >= 0.0) {
                return Err(TrainError::Config(format!(
                    "the TD3+BC κ must be finite and ≥ 0, not {k}"
                )));
            }
            if self.teacher_samples == 0 {
                return Err(TrainError::Config(
                    "the TD3+BC term fits the teacher's transitions: it needs teacher samples"
                        .into(),
                ));
            }
        }
        if self.actor_bc_labels && (self.actor_bc_kappa.is_none() || self.dagger.rounds == 0) {
            return Err(TrainError::Config(
                "the DAgger labels join the TD3+BC term's data: they need the term and DAgger"
                    .into(),
            ));
        }
        if let Some(l) = self.actor_awr {
            if !(l.is_finite() && l > 0.0) {
                return Err(TrainError::Config(format!(
                    "the advantage weighting's λ must be finite and > 0, not {l}"
                )));
            }
            if self.actor_bc_kappa.is_some() || self.teacher_samples == 0 {
                return Err(TrainError::Config(
                    "the advantage-weighted actor takes its weights from the teacher's labels \
                     and replaces the TD3+BC objective: it needs teacher samples and no \
                     --actor-bc"
                        .into(),
                ));
            }
        }
        if self.cache_features && !self.hyper.frozen_encoder {
            return Err(TrainError::Config(
                "cached features are the frozen encoder's: they need a frozen encoder".into(),
            ));
        }
        if self.cache_features && self.actor_bc_labels {
            return Err(TrainError::Config(
                "DAgger's labels are not in the feature cache: cached features and the labels \
                 in the TD3+BC term do not go together"
                    .into(),
            ));
        }
        let f = self.teacher_fraction;
        if !(f.is_finite() && (0.0..1.0).contains(&f)) {
            return Err(TrainError::Config(format!(
                "the teacher's share of a minibatch is in [0, 1), not {f}"
            )));
        }
        if f > 0.0 && self.teacher_samples == 0 {
            return Err(TrainError::Config(
                "a teacher share of the minibatch needs teacher samples".into(),
            ));
        }
        if self.start_from.is_some() && (self.bc_updates > 0 || self.dagger.rounds > 0) {
            return Err(TrainError::Config(
                "a run that starts from given networks does no behaviour cloning or DAgger".into(),
            ));
        }
        self.dagger.validate()
    }
}

/// What the progress callback sees.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Current phase.
    pub phase: Phase,
    /// Done in this phase.
    pub done: u64,
    /// This phase's total.
    pub total: u64,
    /// The latest row, if one was just written.
    pub row: Option<LogRow>,
}

#[derive(Debug, Clone, PartialEq)]
struct EpisodeLog {
    seed: u64,
    reset_timesteps: u64,
    teacher: bool,
    actions: Vec<f32>,
}

#[derive(Debug, Default, Clone, Copy)]
struct Acc {
    pi: f64,
    q: f64,
    ent: f64,
    n: u64,
}

/// A SAC run over environment `E` and networks `N`.
pub struct SacTrainer<E: SacEnv, N: SacNets<Obs = E::Obs>> {
    cfg: SacRunConfig,
    env: E,
    /// Networks, optimizers, α.
    pub learner: SacLearner<N>,
    replay: Replay<E::Obs>,
    rng: TrainRng,
    phase: Phase,
    teacher_steps: u64,
    bc_done: u64,
    warmup_done: u64,
    timesteps: u64,
    episodes: u64,
    episodes_started: u64,
    log: Vec<EpisodeLog>,
    open: Option<(E::Obs, f64)>,
    /// z of the open episode's observation, once computed (feature cache only).
    open_z: Option<Arc<[f32]>>,
    returns: Vec<(f32, bool)>,
    acc: Acc,
    rows: Vec<LogRow>,
    timesteps_to_800: Option<u64>,
    last_bc_loss: Option<f32>,
    /// DAgger's labelled policy states (emptied when the imitation phase ends, unless the
    /// TD3+BC term reads them: `actor_bc_labels`).
    labelled: Vec<(E::Obs, Vec<f32>)>,
    /// The standardized loss's per-component weights over the current cloning set.
    bc_weights: Option<Tensor>,
    /// The TD3+BC term's weights and the size of the data they were taken over.
    actor_bc_weights: Option<(usize, Tensor)>,
    dagger_log: Vec<SacDaggerRound>,
    clock: (Instant, u64),
}

const WINDOW: usize = 20;
const CONVERGED_REWARD: f32 = 800.0;

impl<E: SacEnv, N: SacNets<Obs = E::Obs>> SacTrainer<E, N> {
    /// A fresh run.
    pub fn new(cfg: SacRunConfig, env: E, nets: N) -> Result<Self> {
        cfg.validate()?;
        let learner = SacLearner::new(nets, cfg.hyper.clone())?;
        Ok(SacTrainer {
            rng: TrainRng::keyed(cfg.seed),
            replay: Replay::new(cfg.replay_capacity),
            phase: Phase::Teacher,
            teacher_steps: 0,
            bc_done: 0,
            warmup_done: 0,
            timesteps: 0,
            episodes: 0,
            episodes_started: 0,
            log: Vec::new(),
            open: None,
            open_z: None,
            returns: Vec::new(),
            acc: Acc::default(),
            rows: Vec::new(),
            timesteps_to_800: None,
            last_bc_loss: None,
            labelled: Vec::new(),
            bc_weights: None,
            actor_bc_weights: None,
            dagger_log: Vec::new(),
            clock: (Instant::now(), 0),
            cfg,
            env,
            learner,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SacRunConfig {
        &self.cfg
    }

    /// Rows written so far.
    pub fn rows(&self) -> &[LogRow] {
        &self.rows
    }

    /// The phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Online steps taken.
    pub fn timesteps(&self) -> u64 {
        self.timesteps
    }

    /// Online steps until the moving mean of the last 20 online returns first reached 800.
    pub fn timesteps_to_800(&self) -> Option<u64> {
        self.timesteps_to_800
    }

    /// The last behaviour-cloning loss (the negative log-likelihood or the standardized
    /// squared error, as `bc_loss` says).
    pub fn last_bc_loss(&self) -> Option<f32> {
        self.last_bc_loss
    }

    /// What every DAgger round flew and learned.
    pub fn dagger_log(&self) -> &[SacDaggerRound] {
        &self.dagger_log
    }

    /// Behaviour-cloning samples of the last cloning: the teacher's transitions and every
    /// DAgger label.
    pub fn bc_samples(&self) -> u64 {
        self.cfg.teacher_samples + self.dagger_log.iter().map(|r| r.labels).sum::<u64>()
    }

    /// Transitions in the buffer.
    pub fn replay_len(&self) -> usize {
        self.replay.len()
    }

    /// Transitions in the buffer that carry the frozen encoder's cached z.
    pub fn replay_with_features(&self) -> usize {
        self.replay.with_features()
    }

    fn start_episode(&mut self, teacher: bool) -> Result<()> {
        let seed = episode_seed(self.cfg.seed, self.episodes_started);
        self.episodes_started += 1;
        let obs = self.env.reset(seed, self.timesteps)?;
        self.log.push(EpisodeLog {
            seed,
            reset_timesteps: self.timesteps,
            teacher,
            actions: Vec::new(),
        });
        self.open = Some((obs, 0.0));
        self.open_z = None;
        Ok(())
    }

    /// Steps the open episode with `action`; bookkeeping for online episodes.
    fn env_step(&mut self, action: Vec<f32>, teacher: bool) -> Result<()> {
        let Some((obs, ret)) = self.open.take() else {
            return Err(TrainError::Config("no open episode".into()));
        };
        let s = self.env.step(&action)?;
        if let Some(ep) = self.log.last_mut() {
            ep.actions.extend_from_slice(&action);
        }
        let ret = ret + f64::from(s.reward);
        let features = if self.caching() {
            let z = match self.open_z.take() {
                Some(z) => z,
                None => self.encode_one(&obs)?,
            };
            Some(Features {
                z,
                z_next: self.encode_one(&s.obs)?,
            })
        } else {
            None
        };
        self.open_z = features.as_ref().map(|f| f.z_next.clone());
        self.replay.push(Transition {
            obs,
            action,
            reward: s.reward,
            terminated: s.terminated,
            next_obs: s.obs.clone(),
            teacher,
            features,
        });
        if s.terminated || s.truncated {
            self.open_z = None;
            if !teacher {
                self.finish_online_episode(ret as f32, s.success);
            }
        } else {
            self.open = Some((s.obs, ret));
        }
        Ok(())
    }

    fn finish_online_episode(&mut self, ret: f32, success: bool) {
        self.episodes += 1;
        self.returns.push((ret, success));
        if self.timesteps_to_800.is_none() {
            if let Some(m) = self.window().0 {
                if m >= CONVERGED_REWARD {
                    self.timesteps_to_800 = Some(self.timesteps);
                }
            }
        }
    }

    fn window(&self) -> (Option<f32>, Option<f32>) {
        let n = self.returns.len().min(WINDOW);
        if n == 0 {
            return (None, None);
        }
        let w = &self.returns[self.returns.len() - n..];
        let mean = w.iter().map(|(r, _)| f64::from(*r)).sum::<f64>() / n as f64;
        let succ = w.iter().filter(|(_, s)| *s).count() as f64 / n as f64;
        (Some(mean as f32), Some(succ as f32))
    }

    fn push_row(&mut self) -> LogRow {
        let (mean, succ) = self.window();
        let a = self.acc;
        let avg = |s: f64| (a.n > 0).then(|| (s / a.n as f64) as f32);
        let now = Instant::now();
        let dt = now.duration_since(self.clock.0).as_secs_f64();
        let steps = self.timesteps - self.clock.1;
        let row = LogRow {
            timesteps: self.timesteps,
            episodes: self.episodes,
            mean_reward_20: mean,
            success_rate_20: succ,
            policy_loss: avg(a.pi),
            value_loss: avg(a.q),
            entropy: avg(a.ent),
            steps_per_s: if dt > 0.0 {
                (steps as f64 / dt) as f32
            } else {
                0.0
            },
        };
        self.clock = (now, self.timesteps);
        self.acc = Acc::default();
        self.rows.push(row);
        row
    }

    /// Runs until online step `stop` (or the end of the budget), reporting progress. Work is
    /// done in units (one env step, one gradient step) so stopping anywhere is well defined.
    pub fn run_until(&mut self, stop: u64, progress: &mut dyn FnMut(Progress)) -> Result<()> {
        let stop = stop.min(self.cfg.timesteps);
        self.clock = (Instant::now(), self.timesteps);
        loop {
            match self.phase {
                Phase::Teacher => {
                    if self.teacher_steps >= self.cfg.teacher_samples {
                        self.open = None;
                        self.open_z = None;
                        self.phase = Phase::Clone;
                        continue;
                    }
                    if self.open.is_none() {
                        self.start_episode(true)?;
                    }
                    let a = self.env.teacher_action()?;
                    self.env_step(a, true)?;
                    self.teacher_steps += 1;
                    if self.teacher_steps % 100 == 0
                        || self.teacher_steps == self.cfg.teacher_samples
                    {
                        progress(Progress {
                            phase: Phase::Teacher,
                            done: self.teacher_steps,
                            total: self.cfg.teacher_samples,
                            row: None,
                        });
                    }
                }
                Phase::Clone => {
                    if self.bc_done >= self.cfg.bc_updates {
                        if self.cfg.dagger.rounds > 0 {
                            self.phase = Phase::Dagger;
                        } else {
                            self.finish_imitation()?;
                        }
                        continue;
                    }
                    self.bc_step()?;
                    self.bc_done += 1;
                    progress(Progress {
                        phase: Phase::Clone,
                        done: self.bc_done,
                        total: self.cfg.bc_updates,
                        row: None,
                    });
                }
                Phase::Dagger => {
                    if self.dagger_log.len() as u64 >= self.cfg.dagger.rounds {
                        self.finish_imitation()?;
                        continue;
                    }
                    self.dagger_round()?;
                    progress(Progress {
                        phase: Phase::Dagger,
                        done: self.dagger_log.len() as u64,
                        total: self.cfg.dagger.rounds,
                        row: None,
                    });
                }
                Phase::Warmup => {
                    if self.warmup_done >= self.cfg.critic_warmup_updates || self.replay.is_empty()
                    {
                        self.acc = Acc::default();
                        self.phase = Phase::Online;
                        continue;
                    }
                    self.sac_update(UpdateParts::CriticOnly)?;
                    self.warmup_done += 1;
                    progress(Progress {
                        phase: Phase::Warmup,
                        done: self.warmup_done,
                        total: self.cfg.critic_warmup_updates,
                        row: None,
                    });
                }
                Phase::Online => {
                    if self.timesteps >= self.cfg.timesteps {
                        self.phase = Phase::Done;
                        continue;
                    }
                    if self.timesteps >= stop {
                        return Ok(());
                    }
                    if self.open.is_none() {
                        self.start_episode(false)?;
                    }
                    let a = self.online_action()?;
                    self.env_step(a, false)?;
                    self.timesteps += 1;
                    let t = self.timesteps;
                    if t % self.cfg.update_every == 0
                        && t >= self.cfg.learning_starts
                        && self.replay.len() >= self.cfg.batch_size.min(self.cfg.replay_capacity)
                    {
                        for _ in 0..self.cfg.updates_per_round {
                            self.sac_update(UpdateParts::All)?;
                        }
                    }
                    let row = (t % self.cfg.log_every == 0 || t == self.cfg.timesteps)
                        .then(|| self.push_row());
                    if row.is_some() || t % 100 == 0 {
                        progress(Progress {
                            phase: Phase::Online,
                            done: t,
                            total: self.cfg.timesteps,
                            row,
                        });
                    }
                }
                Phase::Done => return Ok(()),
            }
        }
    }

    /// Runs the whole budget.
    pub fn run(&mut self, progress: &mut dyn FnMut(Progress)) -> Result<()> {
        self.run_until(u64::MAX, progress)
    }
}

/// Reads back the f32 values of a tensor of any float dtype (tests and reports).
pub fn to_f32_vec(t: &Tensor) -> Result<Vec<f32>> {
    Ok(t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?)
}
