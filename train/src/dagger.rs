//! DAgger (Ross et al., 2011) on top of the behaviour-cloning warm start: the cloned policy
//! flies the plant, the MPC teacher labels the states *the policy* visits, the labels join the
//! data set, and the policy is cloned again on the aggregate. Plain BC only ever sees the
//! teacher's own states, so one early mistake takes the policy where it has no data (what the
//! first shipped policies did: they drifted out of the workspace).
//!
//! A round flies its episodes in lockstep: one batched forward of the policy per decision for
//! every episode still running, the plant steps and the teacher's labels in parallel (rayon).

use fsw::icd::ACTION_DIM;
use gnc::mpc::Approach;
use gnc::nav::NavConfig;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::error::{Result, TrainError};
use super::plant::{AgentNet, PlantEnv, PlantObs};
use super::ppo::{PolicyNet, TrainEnv};
use super::rng::TrainRng;
use super::teacher::{Labeller, Sample, TeacherEpisode, FULL_NOISE_TIMESTEPS};
use sim_harness::config::EnvConfig;

/// Bit set in every DAgger episode seed: disjoint from the teacher's (bit 61), PPO's (bit 62)
/// and the evaluation seeds (small integers).
pub(crate) const DAGGER_SEED_BIT: u64 = 1 << 60;

/// How the policy's own states are gathered and learned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DaggerConfig {
    /// Rounds of (fly, label, clone on the aggregate).
    pub rounds: usize,
    /// Episodes the policy flies per round.
    pub episodes: usize,
    /// Label every `stride`-th decision.
    pub stride: usize,
    /// Decisions per episode at most.
    pub max_steps: u32,
    /// σ of the Gaussian added to the policy's mean command (widens the states visited).
    pub explore_sigma: f32,
    /// Behaviour-cloning epochs over the aggregate after each round.
    pub bc_epochs: usize,
    /// Seed of the episode seeds and the exploration noise.
    pub seed: u64,
    /// The labelling MPC's final approach: the teacher file's ([`super::teacher::TeacherConfig::approach`]).
    #[serde(default = "super::teacher::legacy_approach")]
    pub teacher_approach: Approach,
}

/// What one round's flights showed (the policy before that round's cloning).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundStats {
    /// Round index.
    pub round: usize,
    /// Episodes flown.
    pub episodes: usize,
    /// Of which reached the goal.
    pub successes: usize,
    /// Mean episodic return.
    pub mean_return: f64,
    /// Of which hit a fragment.
    pub collisions: usize,
    /// Of which left the workspace.
    pub out_of_workspace: usize,
    /// Mean distance to the goal when the episodes ended, metres.
    pub mean_final_distance_m: f64,
    /// Decisions flown in all.
    pub decisions: usize,
    /// Labels added.
    pub labels: usize,
}

struct Slot {
    env: PlantEnv,
    teacher: Labeller,
    obs: PlantObs,
    rng: TrainRng,
    ep: TeacherEpisode,
    samples: Vec<Sample>,
    done: bool,
    collided: bool,
    out_of_workspace: bool,
    final_distance_m: f32,
}

impl Slot {
    fn new(
        env_cfg: &EnvConfig,
        nav: NavConfig,
        cfg: &DaggerConfig,
        round: usize,
        i: usize,
    ) -> Result<Self> {
        let mut rng = TrainRng::new(cfg.seed ^ ((round as u64) << 40) ^ ((i as u64) << 20));
        let seed = rng.next_u64() | DAGGER_SEED_BIT;
        // Half the episodes at the curriculum's start, half at full noise (as the teacher's).
        let timesteps = if i % 2 == 0 { 0 } else { FULL_NOISE_TIMESTEPS };
        let mut env = PlantEnv::new(env_cfg.clone(), nav)?;
        let obs = env.reset(seed, timesteps)?;
        Ok(Slot {
            env,
            teacher: Labeller::new(cfg.teacher_approach)?,
            obs,
            rng,
            ep: TeacherEpisode {
                seed,
                timesteps,
                flown: Vec::new(),
                labels: Vec::new(),
                ret: 0.0,
                success: false,
            },
            samples: Vec::new(),
            done: false,
            collided: false,
            out_of_workspace: false,
            final_distance_m: f32::NAN,
        })
    }

    /// Labels decision `k` when it is due, then flies the policy's `mean` plus exploration.
    fn advance(&mut self, k: u32, mean: &[f32], cfg: &DaggerConfig) -> Result<()> {
        self.teacher.observe(&self.obs.obs);
        if (k as usize) % cfg.stride.max(1) == 0 {
            let label = self.teacher.label(self.env.env())?;
            self.ep.labels.push((k, label));
            self.samples.push((self.obs.clone(), label));
        }
        let mut a = [0.0f32; ACTION_DIM];
        for (d, m) in a.iter_mut().zip(mean) {
            *d = (m + cfg.explore_sigma * self.rng.normal()).clamp(-1.0, 1.0);
        }
        self.ep.flown.extend_from_slice(&a);
        let (step, info) = self.env.step_full(&a)?;
        self.ep.ret += f64::from(step.reward);
        self.final_distance_m = info.distance_to_goal_m;
        self.collided |= info.collided;
        self.out_of_workspace |= info.out_of_workspace;
        self.obs = step.obs;
        if step.terminated || step.truncated {
            self.ep.success = step.success;
            self.done = true;
        }
        Ok(())
    }
}

/// Flies round `round` with the policy `net` (its actor mean plus exploration) and returns the
/// episodes (replayable with `teacher::replay`), the labelled samples and the round's figures.
pub fn fly_round(
    env_cfg: &EnvConfig,
    nav: NavConfig,
    net: &AgentNet,
    cfg: &DaggerConfig,
    round: usize,
) -> Result<(Vec<TeacherEpisode>, Vec<Sample>, RoundStats)> {
    if cfg.episodes == 0 || cfg.max_steps == 0 {
        return Err(TrainError::Config(
            "DAgger needs at least one episode and one step".into(),
        ));
    }
    let mut slots = (0..cfg.episodes)
        .into_par_iter()
        .map(|i| Slot::new(env_cfg, nav, cfg, round, i))
        .collect::<Result<Vec<_>>>()?;
    for k in 0..cfg.max_steps {
        let obs: Vec<&PlantObs> = slots.iter().filter(|s| !s.done).map(|s| &s.obs).collect();
        if obs.is_empty() {
            break;
        }
        let means: Vec<Vec<f32>> = net.actor().mean(&net.encode(&obs)?)?.to_vec2()?;
        let mut running: Vec<(&mut Slot, Vec<f32>)> =
            slots.iter_mut().filter(|s| !s.done).zip(means).collect();
        running
            .par_iter_mut()
            .try_for_each(|(slot, mean)| slot.advance(k, mean, cfg))?;
    }
    let stats = RoundStats {
        round,
        episodes: slots.len(),
        successes: slots.iter().filter(|s| s.ep.success).count(),
        mean_return: slots.iter().map(|s| s.ep.ret).sum::<f64>() / slots.len() as f64,
        collisions: slots.iter().filter(|s| s.collided).count(),
        out_of_workspace: slots.iter().filter(|s| s.out_of_workspace).count(),
        mean_final_distance_m: slots
            .iter()
            .map(|s| f64::from(s.final_distance_m))
            .sum::<f64>()
            / slots.len() as f64,
        decisions: slots.iter().map(|s| s.ep.flown.len() / ACTION_DIM).sum(),
        labels: slots.iter().map(|s| s.samples.len()).sum(),
    };
    let mut episodes = Vec::with_capacity(slots.len());
    let mut samples = Vec::with_capacity(stats.labels);
    for s in slots {
        episodes.push(s.ep);
        samples.extend(s.samples);
    }
    Ok((episodes, samples, stats))
}
