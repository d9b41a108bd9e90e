//! Choosing the weights to ship by flying them.
//!
//! `aeronav train` ships one of its seeds. By default it ships the seed with the best final
//! training reward, which ranks seeds poorly: in one measured set of runs (docs/training.md) it
//! put a seed that flies 39 % above one that flies 70 %, and the PPO
//! phase often lowers what its imitation start flies. With `--select-episodes N` every
//! candidate flies N episodes of the SIL instead, and the most successful one ships.
//!
//! The selection seeds lie in the training seed space (bit 62 set, as every training
//! episode's), far above the small seeds of evaluation campaigns, so selecting never looks at
//! an evaluation episode. A candidate flies the whole flight stack with its detector unarmed:
//! the VAE has no calibration before `aeronav calibrate`, so what is selected is π_θ under the
//! flight core (the flight of `ta-ppo-no-fdrm`), through the evaluation's faults.

use std::path::{Path, PathBuf};

use fsw::icd::MAJOR_FRAME_US;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::error::{Result, TrainError};
use sim_harness::env::Env;
use sim_harness::sil::{Arming, FlightStack, Method, SilConfig, StackInit};

/// Selection episode `i` flies seed `SELECTION_SEED_BASE + i` (a training seed, never an
/// evaluation one; the constant lives with the campaigns' seed policy).
pub use sim_harness::sil::spec::SELECTION_SEED_BASE;

/// How a candidate flew its selection episodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SelectionScore {
    /// Episodes flown.
    pub episodes: usize,
    /// Of which reached the goal without a collision.
    pub successes: usize,
    /// Of which hit a fragment.
    pub collisions: usize,
}

/// A set of weights that could ship.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// The training seed it comes from.
    pub seed: u64,
    /// Which of that seed's weights.
    pub stage: Stage,
    /// The weights file.
    pub weights: PathBuf,
    /// The seed's final mean training reward (the tie-break).
    pub final_reward: f32,
}

/// Where in a seed's run a candidate's weights were taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stage {
    /// After the PPO phase.
    Final,
    /// The policy the PPO phase started from (behaviour cloning, DAgger or `--imitation-from`).
    PpoStart,
    /// The policy SAC's online phase started from (behaviour cloning, DAgger and the critic
    /// warm-up, which moves the encoder the actor reads).
    SacStart,
}

impl Stage {
    /// The name in manifests and messages.
    pub const fn name(self) -> &'static str {
        match self {
            Stage::Final => "final",
            Stage::PpoStart => "ppo-start",
            Stage::SacStart => "sac-start",
        }
    }
}

/// Flies one selection episode of `method` (weights from `sil.stack.weights_dir`); (success,
/// collided). The loop of the calibration's nominal rollouts without their sampling.
fn fly_one(method: Method, sil: &SilConfig, seed: u64) -> Result<(bool, bool)> {
    let setup = |e: stack::StackError| TrainError::Setup(e.to_string());
    let mut env = Env::new(sil.env.clone())?;
    let (mut obs, _) = env.reset(seed);
    let truth0 = env
        .plant()
        .map(|p| p.vehicle_state())
        .ok_or(TrainError::Setup("plant not reset".into()))?;
    let init = StackInit {
        initial_att_q_ib: truth0.att_q_ib,
    };
    let mut stack =
        FlightStack::with_arming(method, &sil.stack, &init, Arming::Unarmed).map_err(setup)?;
    // The plant truncates at `max_steps`; the bound only guards against a plant that does not.
    for cycle in 0..=sil.env.max_steps {
        let out = stack.step(&obs, u64::from(cycle) * u64::from(MAJOR_FRAME_US));
        let step = env.step(&out.command, out.fault_switch())?;
        if step.terminated || step.truncated {
            return Ok((step.info.success, step.info.collided));
        }
        obs = step.obs;
    }
    Err(TrainError::Setup(format!(
        "selection episode {seed} did not end within {} cycles",
        sil.env.max_steps
    )))
}

/// Flies `method` from the weights file `weights` on selection episodes `0..episodes`, with
/// `sil` (its weights folder replaced by a copy under `scratch`); `progress` after each one.
pub fn fly_candidate(
    method: Method,
    weights: &Path,
    sil: &SilConfig,
    scratch: &Path,
    episodes: usize,
    progress: &(dyn Fn() + Sync),
) -> Result<SelectionScore> {
    std::fs::create_dir_all(scratch).map_err(|e| super::error::io_err(scratch, e))?;
    let target = method.weights_path(scratch);
    std::fs::copy(weights, &target).map_err(|e| super::error::io_err(&target, e))?;
    let mut sil = sil.clone();
    sil.stack.weights_dir = scratch.to_path_buf();
    sil.record_figures = false;
    let flown: Vec<(bool, bool)> = (0..episodes)
        .into_par_iter()
        .map(|i| {
            let r = fly_one(method, &sil, SELECTION_SEED_BASE + i as u64);
            progress();
            r
        })
        .collect::<Result<_>>()?;
    Ok(SelectionScore {
        episodes,
        successes: flown.iter().filter(|f| f.0).count(),
        collisions: flown.iter().filter(|f| f.1).count(),
    })
}

/// The manifest's `selection` record: how many episodes from which seed, how they were flown
/// (`flight`), and every candidate's seed, stage, successes and collisions.
pub fn selection_record(
    episodes: usize,
    flight: &str,
    candidates: &[Candidate],
    scores: &[SelectionScore],
) -> serde_json::Value {
    serde_json::json!({
        "episodes": episodes,
        "first_seed": SELECTION_SEED_BASE,
        "flight": flight,
        "candidates": candidates.iter().zip(scores).map(|(c, s)| serde_json::json!({
            "seed": c.seed,
            "stage": c.stage.name(),
            "successes": s.successes,
            "collisions": s.collisions,
        })).collect::<Vec<_>>(),
    })
}

/// The index of the candidate to ship: most successes, then fewest collisions, then the best
/// final training reward (a NaN ranks last), then the earliest. `None` if there are none or
/// the lengths differ.
pub fn choose(candidates: &[Candidate], scores: &[SelectionScore]) -> Option<usize> {
    if candidates.len() != scores.len() {
        return None;
    }
    let reward = |c: &Candidate| {
        if c.final_reward.is_finite() {
            c.final_reward
        } else {
            f32::NEG_INFINITY
        }
    };
    (0..candidates.len()).reduce(|best, i| {
        let (a, b) = (&scores[i], &scores[best]);
        let better = a
            .successes
            .cmp(&b.successes)
            .then(b.collisions.cmp(&a.collisions))
            .then(reward(&candidates[i]).total_cmp(&reward(&candidates[best])));
        if better.is_gt() {
            i
        } else {
            best
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cand(seed: u64, stage: Stage, final_reward: f32) -> Candidate {
        Candidate {
            seed,
            stage,
            weights: PathBuf::new(),
            final_reward,
        }
    }

    fn score(successes: usize, collisions: usize) -> SelectionScore {
        SelectionScore {
            episodes: 10,
            successes,
            collisions,
        }
    }

    /// TRN-041: the most successful candidate ships whatever its training reward; collisions
    /// then the reward break ties, and a NaN reward never wins a tie.
    #[test]
    fn trn_041_the_most_successful_candidate_ships() {
        let c = [
            cand(1, Stage::Final, -100.0),
            cand(2, Stage::Final, -900.0),
            cand(1, Stage::PpoStart, f32::NAN),
        ];
        assert_eq!(
            choose(&c, &[score(3, 1), score(7, 2), score(5, 0)]),
            Some(1)
        );
        assert_eq!(
            choose(&c, &[score(7, 3), score(7, 2), score(5, 0)]),
            Some(1)
        );
        assert_eq!(
            choose(&c, &[score(7, 2), score(7, 2), score(5, 0)]),
            Some(0)
        );
        assert_eq!(
            choose(&c, &[score(1, 2), score(1, 2), score(8, 0)]),
            Some(2)
        );
        let nan = [
            cand(1, Stage::PpoStart, f32::NAN),
            cand(2, Stage::Final, -5.0),
        ];
        assert_eq!(choose(&nan, &[score(4, 0), score(4, 0)]), Some(1));
        assert_eq!(choose(&c, &[score(1, 0)]), None);
        assert_eq!(choose(&[], &[]), None);
    }
}
