//! DAgger for SAC's warm start (Ross et al., 2011), as `train::dagger` runs it for the PPO
//! methods: the cloned actor flies (its deterministic action tanh(μ) plus exploration), the
//! teacher labels every `stride`-th state *the policy* visits, and the actor is cloned again on
//! the teacher's transitions and every label so far. Plain behaviour cloning only sees the
//! teacher's own states; the PPO clones were at 0 % success before DAgger gave them labels from
//! their own (docs/training.md), and SAC's clone was at 0 % without it (docs/training_sac.md).
//!
//! The flights are not replay transitions and not in the episode log: nothing of them outlives
//! the imitation phase but the networks they trained, which the checkpoint holds. A run stopped
//! during DAgger restarts its imitation, as one stopped while the teacher flies does.

use models::candle_core::Tensor;
use serde::{Deserialize, Serialize};

use super::core::SacLearner;
use super::nets::SacNets;
use super::replay::Replay;
use super::trainer::SacEnv;
use crate::dagger::DAGGER_SEED_BIT;
use crate::error::{Result, TrainError};
use crate::rng::{hashed_episode_seed as episode_seed, TrainRng};
use crate::teacher::FULL_NOISE_TIMESTEPS;

/// Mixed into the run seed so the DAgger episode seeds are not the teacher's or SAC's.
const DAGGER_STREAM: u64 = 0xDA66_E500_0000_0000;

/// How the policy's own states are gathered and learned. `rounds` 0 (the default, and what a
/// checkpoint from before DAgger reads as) is plain behaviour cloning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct SacDagger {
    /// Rounds of (fly, label, clone on the aggregate).
    pub rounds: u64,
    /// Episodes the policy flies per round.
    pub episodes: u64,
    /// Label every `stride`-th decision.
    pub stride: u64,
    /// Decisions per episode at most.
    pub max_steps: u64,
    /// σ of the Gaussian added to the policy's deterministic action.
    pub explore_sigma: f32,
    /// Behaviour-cloning epochs over the aggregate after each round.
    pub bc_epochs: u64,
}

impl SacDagger {
    /// Refuses a schedule that would fly or learn nothing while claiming rounds.
    pub fn validate(&self) -> Result<()> {
        if self.rounds == 0 {
            return Ok(());
        }
        if self.episodes == 0 || self.stride == 0 || self.max_steps == 0 || self.bc_epochs == 0 {
            return Err(TrainError::Config(
                "DAgger rounds need episodes, a stride, steps and BC epochs, all positive".into(),
            ));
        }
        if !self.explore_sigma.is_finite() || self.explore_sigma < 0.0 {
            return Err(TrainError::Config(format!(
                "DAgger exploration σ {} is not a finite non-negative number",
                self.explore_sigma
            )));
        }
        Ok(())
    }

    /// Behaviour-cloning gradient steps for `epochs` passes over `samples` in minibatches of
    /// `batch` (rounded up, so a pass covers every sample once on average).
    pub fn bc_updates(&self, samples: usize, batch: usize) -> u64 {
        let b = batch.max(1) as u64;
        (self.bc_epochs * samples as u64).div_ceil(b)
    }
}

/// What one round's flights showed (the policy before that round's cloning).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SacDaggerRound {
    /// Round index.
    pub round: u64,
    /// Episodes flown.
    pub episodes: u64,
    /// Of which reached the goal.
    pub successes: u64,
    /// Of which ended early without reaching it (collision or leaving the workspace).
    pub failed_early: u64,
    /// Mean episodic return.
    pub mean_return: f64,
    /// Decisions flown in all.
    pub decisions: u64,
    /// Labels added.
    pub labels: u64,
    /// Behaviour-cloning steps run on the aggregate after the flights.
    pub bc_updates: u64,
    /// Their mean loss (the negative log-likelihood, or the standardized squared error).
    pub bc_mean_loss: f32,
}

/// The seed of episode `e` of round `round` of run `run_seed`, with the PPO trainers' DAgger
/// bit: never an evaluation seed (small integers) nor a selection seed.
pub fn dagger_seed(run_seed: u64, round: u64, e: u64) -> u64 {
    episode_seed(run_seed ^ DAGGER_STREAM, (round << 20) | e) | DAGGER_SEED_BIT
}

/// Flies round `round` with the learner's actor and appends the labelled states to `labelled`.
/// The exploration noise comes from `rng` (so the run stays one deterministic stream). Returns
/// the round's figures without its BC fields, which the caller fills in.
pub fn fly_round<E: SacEnv, N: SacNets<Obs = E::Obs>>(
    env: &mut E,
    learner: &SacLearner<N>,
    cfg: &SacDagger,
    run_seed: u64,
    round: u64,
    rng: &mut TrainRng,
    labelled: &mut Vec<(E::Obs, Vec<f32>)>,
) -> Result<SacDaggerRound> {
    let before = labelled.len();
    let mut stats = SacDaggerRound {
        round,
        episodes: cfg.episodes,
        successes: 0,
        failed_early: 0,
        mean_return: 0.0,
        decisions: 0,
        labels: 0,
        bc_updates: 0,
        bc_mean_loss: f32::NAN,
    };
    let mut return_sum = 0.0f64;
    for e in 0..cfg.episodes {
        let timesteps = if e % 2 == 0 { 0 } else { FULL_NOISE_TIMESTEPS };
        let mut obs = env.reset(dagger_seed(run_seed, round, e), timesteps)?;
        let mut ret = 0.0f64;
        for k in 0..cfg.max_steps {
            // A label observes the frame itself; between labels the teacher only observes.
            if k % cfg.stride == 0 {
                labelled.push((obs.clone(), env.teacher_action()?));
            } else {
                env.teacher_observe()?;
            }
            let mean = learner.mean_action(&obs)?;
            let action: Vec<f32> = mean
                .iter()
                .map(|m| (m + cfg.explore_sigma * rng.normal()).clamp(-1.0, 1.0))
                .collect();
            let s = env.step(&action)?;
            stats.decisions += 1;
            ret += f64::from(s.reward);
            obs = s.obs;
            if s.terminated || s.truncated {
                if s.success {
                    stats.successes += 1;
                } else if s.terminated {
                    stats.failed_early += 1;
                }
                break;
            }
        }
        return_sum += ret;
    }
    stats.mean_return = return_sum / cfg.episodes.max(1) as f64;
    stats.labels = (labelled.len() - before) as u64;
    Ok(stats)
}

/// The behaviour-cloning minibatch `idx` over the aggregate: indices below `n_teacher` are the
/// replay's teacher transitions (their action is the label; they lead the buffer), the rest
/// index `labelled`.
pub fn aggregate_batch<O: Clone, N: SacNets<Obs = O>>(
    nets: &N,
    idx: &[usize],
    replay: &Replay<O>,
    n_teacher: usize,
    labelled: &[(O, Vec<f32>)],
) -> Result<(N::Batch, Tensor)> {
    let mut obs: Vec<&O> = Vec::with_capacity(idx.len());
    let mut actions: Vec<f32> = Vec::with_capacity(idx.len() * nets.action_dim());
    for &i in idx {
        let (o, a) = if i < n_teacher {
            replay.get(i).map(|t| (&t.obs, t.action.as_slice()))
        } else {
            labelled.get(i - n_teacher).map(|(o, a)| (o, a.as_slice()))
        }
        .ok_or_else(|| TrainError::Config(format!("BC sample {i} out of range")))?;
        obs.push(o);
        actions.extend_from_slice(a);
    }
    let dev = nets.store().device().clone();
    let rows = obs.len();
    Ok((
        nets.batch(&obs)?,
        Tensor::from_vec(actions, (rows, nets.action_dim()), &dev)?,
    ))
}
