//! The SAC run: teacher collection → behaviour cloning → critic warm-up → online SAC, with the
//! episode bookkeeping, the CSV rows and the checkpoints.
//!
//! A checkpoint holds the networks, α, every optimizer's moments, the RNG and the counters, the
//! environment's identity ([`SacEnv::identity`], checked on resume), and the *episode log* (seed, curriculum time and actions of every episode flown) instead of the
//! replay buffer: the plant is deterministic, so a resume re-flies the log to rebuild the buffer
//! and the open episode exactly, from ~24 bytes a step instead of ~25 KB.

use std::path::Path;
use std::time::Instant;

use models::candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};

use super::core::{ActorBc, BcLoss, SacHyper, SacLearner, UpdateParts, UpdateStats};
use super::dagger::{aggregate_batch, fly_round, SacDagger, SacDaggerRound};
use super::error::{io_err, Result, SacError};
use super::nets::SacNets;
use super::replay::{Replay, Transition};
use super::rng::{episode_seed, TrainRng};

/// What a step of an environment returns.
#[derive(Debug, Clone)]
pub struct EnvStep<O> {
    /// o′.
    pub obs: O,
    /// r.
    pub reward: f32,
    /// Success, collision or leaving the workspace.
    pub terminated: bool,
    /// Time limit.
    pub truncated: bool,
    /// Reached the goal.
    pub success: bool,
}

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
}

impl SacRunConfig {
    fn validate(&self) -> Result<()> {
        if self.update_every == 0
            || self.log_every == 0
            || self.batch_size == 0
            || self.bc_batch == 0
        {
            return Err(SacError::Config(
                "update_every, log_every and the batch sizes must be positive".into(),
            ));
        }
        if self.bc_updates > 0 && self.teacher_samples == 0 {
            return Err(SacError::Config(
                "behaviour cloning needs teacher samples".into(),
            ));
        }
        if self.dagger.rounds > 0 && self.bc_updates == 0 {
            return Err(SacError::Config(
                "DAgger flies the behaviour-cloned actor: it needs behaviour cloning first".into(),
            ));
        }
        if let Some(k) = self.actor_bc_kappa {
            if !(k.is_finite() && k >= 0.0) {
                return Err(SacError::Config(format!(
                    "the TD3+BC κ must be finite and ≥ 0, not {k}"
                )));
            }
            if self.teacher_samples == 0 {
                return Err(SacError::Config(
                    "the TD3+BC term fits the teacher's transitions: it needs teacher samples"
                        .into(),
                ));
            }
        }
        if self.actor_bc_labels && (self.actor_bc_kappa.is_none() || self.dagger.rounds == 0) {
            return Err(SacError::Config(
                "the DAgger labels join the TD3+BC term's data: they need the term and DAgger"
                    .into(),
            ));
        }
        self.dagger.validate()
    }
}

/// One CSV row (the `approx_kl` and `clip_fraction` columns of the PPO logs stay empty).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRow {
    /// Online environment steps.
    pub timesteps: u64,
    /// Online episodes finished.
    pub episodes: u64,
    /// Mean return of the last 20 online episodes (fewer while fewer exist).
    pub mean_reward_20: Option<f32>,
    /// Success fraction of the same episodes.
    pub success_rate_20: Option<f32>,
    /// Mean actor loss since the previous row.
    pub policy_loss: Option<f32>,
    /// Mean critic loss since the previous row.
    pub value_loss: Option<f32>,
    /// Mean policy entropy since the previous row.
    pub entropy: Option<f32>,
    /// Online steps per wall-clock second since the previous row (not deterministic).
    pub steps_per_s: f32,
}

/// The CSV header every trainer's log shares.
pub const CSV_HEADER: &str = "timesteps,episodes,mean_reward_20,success_rate_20,policy_loss,value_loss,entropy,approx_kl,clip_fraction,steps_per_s";

fn opt(v: Option<f32>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

impl LogRow {
    /// The row as CSV.
    pub fn csv(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},,,{:.1}",
            self.timesteps,
            self.episodes,
            opt(self.mean_reward_20),
            opt(self.success_rate_20),
            opt(self.policy_loss),
            opt(self.value_loss),
            opt(self.entropy),
            self.steps_per_s
        )
    }

    /// Everything but the wall-clock rate (the determinism checks compare this).
    pub fn same_as(&self, o: &LogRow) -> bool {
        let b = |x: Option<f32>| x.map(f32::to_bits);
        self.timesteps == o.timesteps
            && self.episodes == o.episodes
            && b(self.mean_reward_20) == b(o.mean_reward_20)
            && b(self.success_rate_20) == b(o.success_rate_20)
            && b(self.policy_loss) == b(o.policy_loss)
            && b(self.value_loss) == b(o.value_loss)
            && b(self.entropy) == b(o.entropy)
    }
}

/// Where a run stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Phase {
    /// The teacher flies.
    Teacher = 0,
    /// Behaviour cloning.
    Clone = 1,
    /// Critic-only updates.
    Warmup = 2,
    /// Online SAC.
    Online = 3,
    /// Budget spent.
    Done = 4,
    /// DAgger rounds (after cloning, before the critic warm-up; numbered last so the older
    /// checkpoints' phase numbers keep their meaning).
    Dagger = 5,
}

impl Phase {
    fn from_u8(v: u8) -> Option<Phase> {
        [
            Phase::Teacher,
            Phase::Clone,
            Phase::Warmup,
            Phase::Online,
            Phase::Done,
            Phase::Dagger,
        ]
        .into_iter()
        .find(|p| *p as u8 == v)
    }

    /// Name for progress bars.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Teacher => "teacher",
            Phase::Clone => "behaviour cloning",
            Phase::Dagger => "DAgger",
            Phase::Warmup => "critic warm-up",
            Phase::Online => "SAC",
            Phase::Done => "done",
        }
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
            rng: TrainRng::new(cfg.seed),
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
        Ok(())
    }

    /// Steps the open episode with `action`; bookkeeping for online episodes.
    fn env_step(&mut self, action: Vec<f32>, teacher: bool) -> Result<()> {
        let Some((obs, ret)) = self.open.take() else {
            return Err(SacError::Config("no open episode".into()));
        };
        let s = self.env.step(&action)?;
        if let Some(ep) = self.log.last_mut() {
            ep.actions.extend_from_slice(&action);
        }
        let ret = ret + f64::from(s.reward);
        self.replay.push(Transition {
            obs,
            action,
            reward: s.reward,
            terminated: s.terminated,
            next_obs: s.obs.clone(),
            teacher,
        });
        if s.terminated || s.truncated {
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

    fn sac_update(&mut self, parts: UpdateParts) -> Result<UpdateStats> {
        let n = self.replay.len();
        let idx = Replay::<E::Obs>::draw(&mut self.rng, n, self.cfg.batch_size);
        let dev: Device = self.learner.nets.store().device().clone();
        let batch = self.replay.batch(&self.learner.nets, &idx, &dev)?;
        let teacher = match (parts, self.cfg.actor_bc_kappa) {
            (UpdateParts::All, Some(kappa)) => Some((self.actor_bc_batch(&dev)?, kappa)),
            _ => None,
        };
        let bc = teacher.as_ref().map(|((obs, action, w), kappa)| ActorBc {
            obs,
            action,
            weights: w,
            kappa: *kappa,
        });
        let s = self.learner.update(&batch, &mut self.rng, parts, bc)?;
        if parts == UpdateParts::All {
            self.acc.pi += f64::from(s.actor_loss);
        }
        self.acc.q += f64::from(s.q_loss);
        self.acc.ent += f64::from(s.entropy);
        self.acc.n += 1;
        Ok(s)
    }

    /// A minibatch (observations, teacher actions) of the TD3+BC term's data: the teacher's
    /// transitions still in the replay, and DAgger's labels with `actor_bc_labels`. The weights
    /// are 1 / label variance over all of it, recomputed only once eviction has shortened the
    /// teacher's prefix.
    fn actor_bc_batch(&mut self, dev: &Device) -> Result<(N::Batch, Tensor, Tensor)> {
        let n_teacher = self.replay.teacher_len();
        let n = n_teacher + self.labelled.len();
        if n_teacher == 0 {
            return Err(SacError::Config(
                "the TD3+BC term has no teacher transitions left in the replay (raise \
                 --replay-capacity)"
                    .into(),
            ));
        }
        let w = match &self.actor_bc_weights {
            Some((m, w)) if *m == n => w.clone(),
            _ => {
                let w = self.inverse_variance_weights(n_teacher)?;
                self.actor_bc_weights = Some((n, w.clone()));
                w
            }
        };
        let (obs, action) = self.cloning_minibatch(n_teacher, dev)?;
        Ok((obs, action, w))
    }

    /// A minibatch (observations, teacher actions) drawn from the cloning set: the replay's
    /// first `n_teacher` transitions and DAgger's labels.
    fn cloning_minibatch(&mut self, n_teacher: usize, dev: &Device) -> Result<(N::Batch, Tensor)> {
        let n = n_teacher + self.labelled.len();
        let idx = Replay::<E::Obs>::draw(&mut self.rng, n, self.cfg.bc_batch);
        let (obs, action) = aggregate_batch(
            &self.learner.nets,
            &idx,
            &self.replay,
            n_teacher,
            &self.labelled,
        )?;
        Ok((obs, action.to_device(dev)?))
    }

    fn bc_step(&mut self) -> Result<f32> {
        let n = self.replay.teacher_len();
        if n == 0 {
            return Err(SacError::Config("no teacher transitions to clone".into()));
        }
        // Over the teacher's transitions, which do not change while cloning: computed once.
        let w = match &self.bc_weights {
            Some(w) => w.clone(),
            None => {
                let w = self.label_weights(n)?;
                self.bc_weights = Some(w.clone());
                w
            }
        };
        let idx = Replay::<E::Obs>::draw(&mut self.rng, n, self.cfg.bc_batch);
        let dev: Device = self.learner.nets.store().device().clone();
        let b = self.replay.batch(&self.learner.nets, &idx, &dev)?;
        let loss = self
            .learner
            .bc_update(&b.obs, &b.action, self.cfg.bc_loss, &w)?;
        self.last_bc_loss = Some(loss);
        Ok(loss)
    }

    /// `[1, A]`: 1 / the label variance per component over the cloning set (the replay's
    /// first `n_teacher` transitions and DAgger's labels) for the standardized loss; all 1
    /// for the likelihood, which does not read them.
    fn label_weights(&self, n_teacher: usize) -> Result<Tensor> {
        match self.cfg.bc_loss {
            BcLoss::Likelihood => {
                let a = self.learner.nets.action_dim();
                Ok(Tensor::ones(
                    (1, a),
                    DType::F32,
                    self.learner.nets.store().device(),
                )?)
            }
            BcLoss::StandardizedMse => self.inverse_variance_weights(n_teacher),
        }
    }

    /// `[1, A]`: 1 / the label variance per component over the cloning set (the replay's
    /// first `n_teacher` transitions and DAgger's labels).
    fn inverse_variance_weights(&self, n_teacher: usize) -> Result<Tensor> {
        let a = self.learner.nets.action_dim();
        let w = crate::teacher::inverse_label_variance(
            (0..n_teacher)
                .filter_map(|i| self.replay.get(i).map(|t| t.action.as_slice()))
                .chain(self.labelled.iter().map(|(_, l)| l.as_slice())),
            a,
        );
        Ok(Tensor::from_vec(
            w,
            (1, a),
            self.learner.nets.store().device(),
        )?)
    }

    /// One DAgger round: the actor flies, the teacher labels, then behaviour cloning over
    /// the teacher's transitions and every label so far.
    fn dagger_round(&mut self) -> Result<()> {
        let round = self.dagger_log.len() as u64;
        let mut stats = fly_round(
            &mut self.env,
            &self.learner,
            &self.cfg.dagger,
            self.cfg.seed,
            round,
            &mut self.rng,
            &mut self.labelled,
        )?;
        let n_teacher = self.replay.teacher_len();
        let n = n_teacher + self.labelled.len();
        let updates = self.cfg.dagger.bc_updates(n, self.cfg.bc_batch);
        let dev: Device = self.learner.nets.store().device().clone();
        let w = self.label_weights(n_teacher)?;
        let mut loss_sum = 0.0f64;
        for _ in 0..updates {
            let (obs, action) = self.cloning_minibatch(n_teacher, &dev)?;
            let loss = self
                .learner
                .bc_update(&obs, &action, self.cfg.bc_loss, &w)?;
            loss_sum += f64::from(loss);
            self.last_bc_loss = Some(loss);
        }
        stats.bc_updates = updates;
        stats.bc_mean_loss = (loss_sum / updates.max(1) as f64) as f32;
        self.dagger_log.push(stats);
        Ok(())
    }

    /// The end of imitation: the targets (encoder included) start from the cloned networks.
    fn finish_imitation(&mut self) -> Result<()> {
        if self.cfg.bc_updates > 0 {
            self.learner.nets.update_targets(1.0)?;
        }
        if !self.cfg.actor_bc_labels {
            self.labelled = Vec::new();
        }
        self.phase = Phase::Warmup;
        Ok(())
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
                    let a = match &self.open {
                        Some((o, _)) => self.learner.act(o, &mut self.rng)?,
                        None => return Err(SacError::Config("no open episode".into())),
                    };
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

    /// Writes the checkpoint. Only between phases or during the online phase: the teacher's
    /// own state (the MPC's references) is not in it, so a run stopped while the teacher flies
    /// restarts that phase.
    pub fn save_checkpoint(&self, path: &Path) -> Result<()> {
        if self.phase == Phase::Teacher && self.teacher_steps > 0 {
            return Err(SacError::Checkpoint(
                "no checkpoint while the teacher flies".into(),
            ));
        }
        if self.phase == Phase::Dagger {
            // The labelled states are not in it (they are ~46 KB each).
            return Err(SacError::Checkpoint(
                "no checkpoint during the DAgger rounds".into(),
            ));
        }
        let dev = Device::Cpu;
        let mut t: Vec<(String, Tensor)> = Vec::new();
        for (name, var) in self.learner.nets.store().vars() {
            t.push((format!("net.{name}"), var.as_tensor().detach()));
        }
        t.push((
            "log_alpha".into(),
            self.learner.log_alpha.as_tensor().detach(),
        ));
        let l = &self.learner;
        for (name, o) in [
            ("opt.critic", &l.critic_opt),
            ("opt.actor", &l.actor_opt),
            ("opt.alpha", &l.alpha_opt),
            ("opt.bc", &l.bc_opt),
        ] {
            t.extend(o.state(name));
        }
        let counters: Vec<i64> = [
            self.phase as u64,
            self.teacher_steps,
            self.bc_done,
            self.warmup_done,
            self.timesteps,
            self.episodes,
            self.episodes_started,
            self.rng.state(),
            l.critic_opt.steps(),
            l.actor_opt.steps(),
            l.alpha_opt.steps(),
            l.bc_opt.steps(),
            u64::from(self.open.is_some()),
            self.timesteps_to_800.map_or(u64::MAX, |v| v),
            self.acc.n,
        ]
        .iter()
        .map(|&v| v as i64)
        .collect();
        t.push(("counters".into(), Tensor::new(counters.as_slice(), &dev)?));
        t.push((
            "acc".into(),
            Tensor::new(&[self.acc.pi, self.acc.q, self.acc.ent], &dev)?,
        ));
        let cfg = serde_json::to_vec(&self.cfg).map_err(|e| SacError::Checkpoint(e.to_string()))?;
        t.push(("config_json".into(), Tensor::new(cfg.as_slice(), &dev)?));
        let dagger = serde_json::to_vec(&self.dagger_log)
            .map_err(|e| SacError::Checkpoint(e.to_string()))?;
        t.push(("dagger_json".into(), Tensor::new(dagger.as_slice(), &dev)?));
        // A leading marker byte: zero-size tensors do not round-trip, and the identity may be "".
        let mut id = vec![b'#'];
        id.extend_from_slice(self.env.identity().as_bytes());
        t.push(("env_identity".into(), Tensor::new(id.as_slice(), &dev)?));
        let n = self.log.len();
        let mut meta: Vec<i64> = Vec::with_capacity(4 * n + 1);
        let mut actions: Vec<f32> = vec![0.0]; // never empty: zero-size tensors do not round-trip
        for e in &self.log {
            meta.extend([
                e.seed as i64,
                e.reset_timesteps as i64,
                i64::from(e.teacher),
                e.actions.len() as i64,
            ]);
            actions.extend_from_slice(&e.actions);
        }
        meta.push(0);
        t.push(("log.meta".into(), Tensor::new(meta.as_slice(), &dev)?));
        t.push(("log.actions".into(), Tensor::new(actions.as_slice(), &dev)?));
        let mut rows: Vec<f64> = vec![0.0];
        let nan = |v: Option<f32>| v.map_or(f64::NAN, f64::from);
        for r in &self.rows {
            rows.extend([
                r.timesteps as f64,
                r.episodes as f64,
                nan(r.mean_reward_20),
                nan(r.success_rate_20),
                nan(r.policy_loss),
                nan(r.value_loss),
                nan(r.entropy),
                f64::from(r.steps_per_s),
            ]);
        }
        t.push(("rows".into(), Tensor::new(rows.as_slice(), &dev)?));
        let map: std::collections::HashMap<String, Tensor> = t.into_iter().collect();
        let tmp = path.with_extension("tmp");
        models::candle_core::safetensors::save(&map, &tmp).map_err(|e| io_err(&tmp, e))?;
        std::fs::rename(&tmp, path).map_err(|e| io_err(path, e))
    }

    /// Resumes the run saved at `path` over a fresh `env` and `nets` built as the original
    /// were. `cfg` may differ from the saved one only in `timesteps` (extending a run).
    pub fn resume(cfg: SacRunConfig, env: E, nets: N, path: &Path) -> Result<Self> {
        let map = models::candle_core::safetensors::load(path, &Device::Cpu)
            .map_err(|e| io_err(path, e))?;
        let get = |k: &str| map.get(k).cloned();
        let need = |k: &str| get(k).ok_or_else(|| SacError::Checkpoint(format!("missing `{k}`")));
        let saved: SacRunConfig = serde_json::from_slice(&need("config_json")?.to_vec1::<u8>()?)
            .map_err(|e| SacError::Checkpoint(format!("config: {e}")))?;
        let same = SacRunConfig {
            timesteps: cfg.timesteps,
            ..saved.clone()
        } == cfg;
        if !same {
            return Err(SacError::Checkpoint(
                "the run config differs from the checkpoint's (only `timesteps` may change)".into(),
            ));
        }
        let recorded = match get("env_identity") {
            Some(t) => {
                let b = t.to_vec1::<u8>()?;
                String::from_utf8(b.get(1..).unwrap_or_default().to_vec())
                    .map_err(|_| SacError::Checkpoint("`env_identity` is not UTF-8".into()))?
            }
            None => env.legacy_identity(),
        };
        if recorded != env.identity() {
            return Err(SacError::Checkpoint(format!(
                "the checkpoint's environment was `{recorded}`, this run's is `{}`",
                env.identity()
            )));
        }
        let mut tr = SacTrainer::new(cfg, env, nets)?;
        for (name, var) in tr.learner.nets.store().vars() {
            let x = need(&format!("net.{name}"))?;
            if x.dims() != var.as_tensor().dims() {
                return Err(SacError::Checkpoint(format!(
                    "`{name}` has shape {:?}",
                    x.dims()
                )));
            }
            var.set(&x)?;
        }
        tr.learner.log_alpha.set(&need("log_alpha")?)?;
        let c: Vec<i64> = need("counters")?.to_vec1::<i64>()?;
        let [phase, teacher, bc, warm, ts, eps, started, rng, oc, oa, oal, obc, open, t800, acc_n] =
            <[i64; 15]>::try_from(c.as_slice())
                .map_err(|_| SacError::Checkpoint("counters".into()))?;
        let u = |v: i64| v as u64;
        let l = &mut tr.learner;
        l.critic_opt.restore("opt.critic", u(oc), &get)?;
        l.actor_opt.restore("opt.actor", u(oa), &get)?;
        l.alpha_opt.restore("opt.alpha", u(oal), &get)?;
        l.bc_opt.restore("opt.bc", u(obc), &get)?;
        tr.phase = Phase::from_u8(phase as u8)
            .ok_or_else(|| SacError::Checkpoint(format!("phase {phase}")))?;
        if tr.cfg.actor_bc_labels && matches!(tr.phase, Phase::Warmup | Phase::Online | Phase::Done)
        {
            return Err(SacError::Checkpoint(
                "a run whose TD3+BC term reads DAgger's labels cannot resume after its \
                 imitation: the labels are not in the checkpoint (start it again)"
                    .into(),
            ));
        }
        tr.teacher_steps = u(teacher);
        tr.bc_done = u(bc);
        tr.warmup_done = u(warm);
        tr.episodes_started = u(started);
        tr.rng = TrainRng::from_state(u(rng));
        let acc = need("acc")?.to_vec1::<f64>()?;
        tr.acc = Acc {
            pi: acc.first().copied().unwrap_or(0.0),
            q: acc.get(1).copied().unwrap_or(0.0),
            ent: acc.get(2).copied().unwrap_or(0.0),
            n: u(acc_n),
        };
        let rows = need("rows")?.to_vec1::<f64>()?;
        let opt = |v: f64| (!v.is_nan()).then_some(v as f32);
        tr.rows = rows
            .get(1..)
            .unwrap_or(&[])
            .chunks_exact(8)
            .map(|r| LogRow {
                timesteps: r[0] as u64,
                episodes: r[1] as u64,
                mean_reward_20: opt(r[2]),
                success_rate_20: opt(r[3]),
                policy_loss: opt(r[4]),
                value_loss: opt(r[5]),
                entropy: opt(r[6]),
                steps_per_s: r[7] as f32,
            })
            .collect();
        tr.refly(
            &need("log.meta")?.to_vec1::<i64>()?,
            &need("log.actions")?.to_vec1::<f32>()?,
            open != 0,
        )?;
        if tr.timesteps != u(ts) || tr.episodes != u(eps) {
            return Err(SacError::Checkpoint(format!(
                "re-flying the log gave {} steps / {} episodes, the checkpoint says {ts} / {eps}",
                tr.timesteps, tr.episodes
            )));
        }
        tr.timesteps_to_800 = (t800 != -1).then_some(u(t800));
        // A checkpoint from before DAgger has no record: it flew none.
        if let Some(d) = get("dagger_json") {
            tr.dagger_log = serde_json::from_slice(&d.to_vec1::<u8>()?)
                .map_err(|e| SacError::Checkpoint(format!("DAgger log: {e}")))?;
        }
        // A finished run resumed with more `timesteps` goes on flying.
        if tr.phase == Phase::Done && tr.timesteps < tr.cfg.timesteps {
            tr.phase = Phase::Online;
        }
        Ok(tr)
    }

    /// Rebuilds the buffer, the online returns and the open episode from the episode log.
    fn refly(&mut self, meta: &[i64], actions: &[f32], last_open: bool) -> Result<()> {
        let a_dim = self.learner.nets.action_dim();
        let mut cursor = 1usize; // skips the padding value
        let entries: Vec<&[i64]> = meta.chunks_exact(4).collect();
        for (i, e) in entries.iter().enumerate() {
            let (seed, reset_ts, teacher, len) =
                (e[0] as u64, e[1] as u64, e[2] != 0, e[3] as usize);
            let acts = actions
                .get(cursor..cursor + len)
                .ok_or_else(|| SacError::Checkpoint("episode log shorter than its index".into()))?;
            cursor += len;
            self.timesteps = reset_ts;
            let obs = self.env.reset(seed, reset_ts)?;
            self.log.push(EpisodeLog {
                seed,
                reset_timesteps: reset_ts,
                teacher,
                actions: Vec::with_capacity(len),
            });
            self.open = Some((obs, 0.0));
            for a in acts.chunks_exact(a_dim) {
                if self.open.is_none() {
                    return Err(SacError::Checkpoint(
                        "episode log runs past an episode's end".into(),
                    ));
                }
                self.env_step(a.to_vec(), teacher)?;
                if !teacher {
                    self.timesteps += 1;
                }
            }
            let is_last = i + 1 == entries.len();
            if !(is_last && last_open) {
                self.open = None;
            }
        }
        Ok(())
    }
}

/// Reads back the f32 values of a tensor of any float dtype (tests and reports).
pub fn to_f32_vec(t: &Tensor) -> Result<Vec<f32>> {
    Ok(t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?)
}
