//! Behaviour cloning from the MPC teacher: the Clarabel MPC flies the plant on
//! the privileged truth state (navigation estimate built from ground truth, obstacles from the
//! LiDAR sweep as in the SIL), a DART-style Gaussian perturbation widens the states visited, and
//! every `stride`-th decision is kept with the teacher's clean command as its label.
//!
//! Teacher data is stored as a replay: episode seeds, curriculum timesteps, the commands flown
//! and the labelled decisions. The plant is deterministic, so replaying regenerates every
//! observation bit for bit (LiDAR grid, RGB-D, IMU, navigation estimate) from a few KB per
//! episode instead of ~150 KB per decision.

use std::path::Path;

use candle_core::Tensor;
use fsw::icd::{NavEstimate, ACTION_DIM};
use gnc::attitude::quat_from_icd;
/// The teacher MPC's final approach, named in [`TeacherConfig`].
pub use gnc::mpc::Approach;
use gnc::mpc::{Mpc, MpcConfig, Obstacle};
use gnc::nav::NavConfig;
use gnc::safe::{PiSafe, SafeConfig, SafeMode};
use nalgebra::{UnitQuaternion, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::error::{io_err, Result, TrainError};
use super::plant::{AgentNet, PlantEnv, PlantObs};
use super::ppo::{PolicyNet, TrainEnv};
use super::rng::TrainRng;
use crate::optim::{Adam, AdamConfig};
use sim_harness::config::EnvConfig;
use stack::config::SIMULATED_MPC_TIME_LIMIT_S;
use stack::obstacles::obstacles_from_points;

/// How teacher data is gathered.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeacherConfig {
    /// Episodes flown.
    pub episodes: usize,
    /// Keep every `stride`-th decision.
    pub stride: usize,
    /// Decisions per episode at most (the rest of the episode is not flown).
    pub max_steps: u32,
    /// σ of the perturbation added to the flown command (the label stays clean).
    pub perturb_sigma: f32,
    /// Seed of the episode seeds and perturbations.
    pub seed: u64,
    /// The teacher MPC's final approach; DAgger's labels use the same teacher as the file.
    #[serde(default = "legacy_approach")]
    pub approach: Approach,
}

/// The approach of teacher files that do not record one (`mpc-teacher.json`, sac-cnn's
/// teacher): the MPC then had only the exponential one.
pub fn legacy_approach() -> Approach {
    Approach::Exponential
}

/// One teacher episode as a replay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeacherEpisode {
    /// Reset seed.
    pub seed: u64,
    /// Curriculum timesteps at reset.
    pub timesteps: u64,
    /// Commands flown, flattened `[steps × 6]`.
    pub flown: Vec<f32>,
    /// (decision index, teacher label) of the kept decisions.
    pub labels: Vec<(u32, [f32; ACTION_DIM])>,
    /// Return of the flown episode.
    pub ret: f64,
    /// The episode reached the goal.
    pub success: bool,
}

/// A teacher data set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeacherData {
    /// How it was gathered.
    pub cfg: TeacherConfig,
    /// The episodes.
    pub episodes: Vec<TeacherEpisode>,
}

impl TeacherData {
    /// Labelled decisions.
    pub fn samples(&self) -> usize {
        self.episodes.iter().map(|e| e.labels.len()).sum()
    }

    /// Writes the data as JSON.
    pub fn save(&self, path: &Path) -> Result<()> {
        let s = serde_json::to_string(self).map_err(|e| TrainError::Checkpoint(e.to_string()))?;
        std::fs::write(path, s).map_err(|e| io_err(path, e))
    }

    /// Reads data [`TeacherData::save`] wrote.
    pub fn load(path: &Path) -> Result<Self> {
        let s = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
        serde_json::from_str(&s)
            .map_err(|e| TrainError::Checkpoint(format!("{}: {e}", path.display())))
    }
}

/// The navigation estimate of the truth (the teacher's privilege).
pub fn truth_estimate(env: &sim_harness::env::Env, goal_m: [f32; 3]) -> Option<NavEstimate> {
    let s = env.plant()?.vehicle_state();
    let q = quat_from_icd(&s.att_q_ib).unwrap_or_else(UnitQuaternion::identity);
    let rel = Vector3::new(
        goal_m[0] - s.position_m[0],
        goal_m[1] - s.position_m[1],
        goal_m[2] - s.position_m[2],
    )
    .cast::<f64>();
    let g = q * rel;
    let v = q * Vector3::new(s.velocity_mps[0], s.velocity_mps[1], s.velocity_mps[2]).cast::<f64>();
    Some(NavEstimate {
        stamp_us: 0,
        goal_pos_body_m: [g.x as f32, g.y as f32, g.z as f32],
        vel_body_mps: [v.x as f32, v.y as f32, v.z as f32],
        att_q_ib: s.att_q_ib,
        omega_body_radps: s.omega_body_radps,
        pos_sigma_m: [0.0; 3],
        valid: true,
    })
}

/// The teacher's decision on the privileged state: the Clarabel MPC on the truth's navigation
/// estimate (attitude reference re-anchored every decision), PiSafe velocity nulling when the MPC has no solution, obstacles from the latest
/// LiDAR sweep (as in the SIL). Used by the teacher's own flights and to label the states a
/// policy visits (DAgger).
pub struct Labeller {
    mpc: Mpc,
    brake: PiSafe,
    obstacles: Vec<Obstacle>,
}

impl Labeller {
    /// A fresh teacher flying `approach` (call at every episode start: the MPC holds the
    /// first attitude it sees).
    pub fn new(approach: Approach) -> Result<Self> {
        let mpc = Mpc::new(MpcConfig {
            time_limit_s: SIMULATED_MPC_TIME_LIMIT_S,
            approach,
            ..MpcConfig::default()
        })
        .map_err(|e| TrainError::Setup(e.to_string()))?;
        Ok(Labeller {
            mpc,
            brake: PiSafe::new(SafeConfig {
                mode: SafeMode::VelocityNulling,
                ..SafeConfig::default()
            }),
            obstacles: Vec::new(),
        })
    }

    /// Takes the frame's LiDAR sweep when it is fresh (call every decision).
    pub fn observe(&mut self, obs: &sim_harness::env::Observation) {
        self.observe_with(obs, obstacles_from_points);
    }

    /// [`Labeller::observe`] with the obstacles built from the sweep's returns by `view`.
    pub fn observe_with(
        &mut self,
        obs: &sim_harness::env::Observation,
        view: impl Fn(&[[f32; 3]]) -> Vec<Obstacle>,
    ) {
        if obs.lidar_fresh {
            self.obstacles = if obs.lidar.valid {
                view(&obs.lidar.points)
            } else {
                Vec::new()
            };
        }
    }

    /// The teacher's command for the current truth of `env`.
    pub fn label(&mut self, env: &sim_harness::env::Env) -> Result<[f32; ACTION_DIM]> {
        let no_plant = || TrainError::Setup("no plant".into());
        let goal = env.goal_m().ok_or_else(no_plant)?;
        let est = truth_estimate(env, goal).ok_or_else(no_plant)?;
        // The MPC holds the attitude reference it is given, by default the first one it saw.
        // A policy cannot see that per-episode reference (it sees only the current attitude),
        // so a label that steers back to it is not a function of the policy's input: after
        // the first drift, the clone commands torques of a random sign and the vehicle spins
        // up. Re-anchored at the current attitude, the torque label is pure rate damping and
        // the force label is the body-frame translation plan, both functions of what the
        // policy sees.
        if let Some(q) = quat_from_icd(&est.att_q_ib) {
            self.mpc.set_attitude_reference(q);
        }
        Ok(match self.mpc.step_nav(&est, &self.obstacles) {
            Ok(sol) => {
                self.brake.reset();
                gnc::mpc::to_icd(&Ok(sol)).0
            }
            Err(_) => self.brake.step(&est),
        }
        .to_array())
    }
}

fn fly_teacher(env_cfg: &EnvConfig, cfg: &TeacherConfig, index: usize) -> Result<TeacherEpisode> {
    let mut rng = TrainRng::new(cfg.seed ^ ((index as u64) << 32));
    let seed = rng.next_u64() | (1 << 61);
    // Half the episodes at the curriculum's start, half at full noise.
    let timesteps = if index % 2 == 0 {
        0
    } else {
        FULL_NOISE_TIMESTEPS
    };
    let mut env = sim_harness::env::Env::new(env_cfg.clone())?;
    env.set_training_timesteps(timesteps);
    let (mut obs, _) = env.reset(seed);
    let mut teacher = Labeller::new(cfg.approach)?;
    let mut ep = TeacherEpisode {
        seed,
        timesteps,
        flown: Vec::new(),
        labels: Vec::new(),
        ret: 0.0,
        success: false,
    };
    for k in 0..cfg.max_steps {
        teacher.observe(&obs);
        let label = teacher.label(&env)?;
        let mut flown = label;
        for a in flown.iter_mut() {
            *a = (*a + cfg.perturb_sigma * rng.normal()).clamp(-1.0, 1.0);
        }
        if (k as usize) % cfg.stride.max(1) == 0 {
            ep.labels.push((k, label));
        }
        ep.flown.extend_from_slice(&flown);
        let step = env.step(&fsw::icd::ActuatorCommand::from_array(flown), false)?;
        ep.ret += f64::from(step.reward);
        obs = step.obs;
        if step.terminated || step.truncated {
            ep.success = step.info.success;
            break;
        }
    }
    Ok(ep)
}

/// Flies the teacher (episodes in parallel); `progress` is called after each episode.
pub fn collect(
    env_cfg: &EnvConfig,
    cfg: &TeacherConfig,
    progress: &(dyn Fn(&TeacherEpisode) + Sync),
) -> Result<TeacherData> {
    let episodes = (0..cfg.episodes)
        .into_par_iter()
        .map(|i| {
            let ep = fly_teacher(env_cfg, cfg, i)?;
            progress(&ep);
            Ok(ep)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(TeacherData {
        cfg: cfg.clone(),
        episodes,
    })
}

/// Replays the data through the plant and the navigation filter: the labelled decisions'
/// observations, exactly as a policy would have seen them.
pub fn replay(env_cfg: &EnvConfig, nav: NavConfig, data: &TeacherData) -> Result<Vec<Sample>> {
    let per: Vec<Result<Vec<Sample>>> = data
        .episodes
        .par_iter()
        .map(|ep| {
            let mut env = PlantEnv::new(env_cfg.clone(), nav)?;
            let mut obs = env.reset(ep.seed, ep.timesteps)?;
            let mut out = Vec::with_capacity(ep.labels.len());
            let mut next = ep.labels.iter().peekable();
            for (k, a) in ep.flown.chunks(ACTION_DIM).enumerate() {
                while let Some((i, label)) = next.peek() {
                    if *i as usize == k {
                        out.push((obs.clone(), *label));
                        next.next();
                    } else {
                        break;
                    }
                }
                let s = env.step(a)?;
                obs = s.obs;
            }
            Ok(out)
        })
        .collect();
    let mut all = Vec::new();
    for p in per {
        all.extend(p?);
    }
    Ok(all)
}

/// A labelled decision: what the policy sees, and the teacher's command.
pub type Sample = (PlantObs, [f32; ACTION_DIM]);

/// Behaviour-cloning settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BcConfig {
    /// Passes over the data.
    pub epochs: usize,
    /// Samples per minibatch.
    pub batch: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// σ the policy's log-std is set to after cloning (exploration of the fine-tuning).
    pub post_bc_std: f32,
    /// Seed of the sample order.
    pub seed: u64,
    /// Weigh each action component by the inverse variance of its labels (the loss is then
    /// the unexplained share of the label variance, 1 for predicting the mean). Without it the
    /// torque components, whose labels vary ~100× less than the along-track force, hardly
    /// enter the loss, and a small learned torque bias spins the vehicle up over a flight.
    pub standardize: bool,
    /// Weigh the samples close to the goal more (none: every sample weighs the same). The
    /// clones of the shipped recipe parked 0.5–0.7 m from the goal, just outside the 0.5 m
    /// success radius, with near-zero commands: the final approach is a few percent of the
    /// samples, and its small label errors hardly enter a loss dominated by cruise.
    #[serde(default)]
    pub near_goal: Option<ProximityWeight>,
    /// Weigh the samples with a LiDAR return close by more: the avoidance manoeuvres are a
    /// small share of a flight, and the clones' collisions are their main failure.
    #[serde(default)]
    pub near_obstacle: Option<ProximityWeight>,
}

/// Extra weight of the samples within a radius of something (the goal, a LiDAR return).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProximityWeight {
    /// Distance under which a sample weighs `weight`, m.
    pub radius_m: f32,
    /// Weight of those samples, relative to 1 for the others (before normalization).
    pub weight: f32,
}

impl ProximityWeight {
    /// Refuses a radius or weight that is not finite, or not positive.
    fn validate(&self, what: &str) -> Result<()> {
        let ok = self.radius_m.is_finite()
            && self.radius_m >= 0.0
            && self.weight.is_finite()
            && self.weight > 0.0;
        if ok {
            Ok(())
        } else {
            Err(TrainError::Config(format!(
                "{what} BC weight needs a finite radius >= 0 and a finite weight > 0, got {self:?}"
            )))
        }
    }
}

/// Curriculum timesteps at which the plant flies its full sensor noise: the odd episodes of the
/// teacher file and of every DAgger round fly there, the even ones at the curriculum's start.
pub const FULL_NOISE_TIMESTEPS: u64 = 500_000;

/// Variance below which a label component counts as constant (its weight stops growing).
const MIN_LABEL_VAR: f32 = 1e-3;

/// Per-component loss weights: 1 / variance of the labels (floored), or all 1.
pub fn label_weights(samples: &[Sample], standardize: bool) -> [f32; ACTION_DIM] {
    if !standardize || samples.is_empty() {
        return [1.0; ACTION_DIM];
    }
    let w = inverse_label_variance(samples.iter().map(|s| s.1.as_slice()), ACTION_DIM);
    let mut out = [1.0f32; ACTION_DIM];
    out.copy_from_slice(&w);
    out
}

/// 1 / variance of each of the `dim` components over `labels` (floored at [`MIN_LABEL_VAR`]),
/// the standardization of [`label_weights`] for any set of labels (SAC's cloning uses it too).
/// All 1 for no labels; a component a label lacks counts as 0.
pub fn inverse_label_variance<'a>(
    labels: impl Iterator<Item = &'a [f32]> + Clone,
    dim: usize,
) -> Vec<f32> {
    let n = labels.clone().count() as f64;
    if n == 0.0 {
        return vec![1.0; dim];
    }
    let at = |l: &[f32], j: usize| f64::from(l.get(j).copied().unwrap_or(0.0));
    (0..dim)
        .map(|j| {
            let mean = labels.clone().map(|l| at(l, j)).sum::<f64>() / n;
            let var = labels
                .clone()
                .map(|l| (at(l, j) - mean).powi(2))
                .sum::<f64>()
                / n;
            1.0 / (var as f32).max(MIN_LABEL_VAR)
        })
        .collect()
}

/// The sample's estimated goal distance is under `radius_m`.
pub fn is_near_goal(sample: &Sample, radius_m: f32) -> bool {
    let g = sample.0.nav.goal_pos_body_m;
    (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt() < radius_m
}

/// The sample's latest LiDAR sweep is valid and has a return under `radius_m` from the sensor.
pub fn is_near_obstacle(sample: &Sample, radius_m: f32) -> bool {
    let scan = &sample.0.obs.lidar;
    let r2 = radius_m * radius_m;
    scan.valid
        && scan
            .points
            .iter()
            .any(|p| p[0] * p[0] + p[1] * p[1] + p[2] * p[2] < r2)
}

/// Per-sample loss weights: the product of `near_goal.weight` (estimated goal distance under
/// its radius) and `near_obstacle.weight` (a LiDAR return under its radius), each 1 where it
/// does not apply or is `None`, scaled so that their mean is 1 (the loss, and with it the
/// learning rate's effect, stays on the scale of the unweighted one). All 1 without either.
pub fn sample_weights(
    samples: &[Sample],
    near_goal: Option<ProximityWeight>,
    near_obstacle: Option<ProximityWeight>,
) -> Vec<f32> {
    if near_goal.is_none() && near_obstacle.is_none() {
        return vec![1.0; samples.len()];
    }
    let raw: Vec<f32> = samples
        .iter()
        .map(|s| {
            let g = near_goal.filter(|n| is_near_goal(s, n.radius_m));
            let o = near_obstacle.filter(|n| is_near_obstacle(s, n.radius_m));
            g.map_or(1.0, |n| n.weight) * o.map_or(1.0, |n| n.weight)
        })
        .collect();
    let mean = raw.iter().map(|&w| f64::from(w)).sum::<f64>() / raw.len().max(1) as f64;
    if !(mean.is_finite() && mean > 0.0) {
        return vec![1.0; samples.len()];
    }
    raw.iter().map(|&w| (f64::from(w) / mean) as f32).collect()
}

/// Fits the actor's mean (and the encoder) to the teacher's labels by (optionally
/// standardized) mean squared error, with the input statistics (if the network normalizes its
/// inputs) set to those of `samples` first;
/// `progress(epoch, loss)` after each epoch. Returns the final epoch's mean loss.
pub fn behaviour_clone(
    net: &AgentNet,
    samples: &[Sample],
    cfg: &BcConfig,
    progress: &dyn Fn(usize, f32),
) -> Result<f32> {
    let mut adam = Adam::new(net.params(), AdamConfig::default())?;
    let mut rng = TrainRng::new(cfg.seed);
    let mut order: Vec<usize> = (0..samples.len()).collect();
    let dev = net.params().device().clone();
    let mut last = f32::NAN;
    let weights = Tensor::from_slice(
        &label_weights(samples, cfg.standardize),
        (1, ACTION_DIM),
        &dev,
    )?;
    if let Some(n) = cfg.near_goal {
        n.validate("near-goal")?;
    }
    if let Some(n) = cfg.near_obstacle {
        n.validate("near-obstacle")?;
    }
    let per_sample = sample_weights(samples, cfg.near_goal, cfg.near_obstacle);
    net.fit_input_stats(&samples.iter().map(|s| &s.0).collect::<Vec<_>>())?;
    for epoch in 0..cfg.epochs {
        rng.shuffle(&mut order);
        let (mut sum, mut n) = (0.0f64, 0usize);
        for mb in order.chunks(cfg.batch.max(1)) {
            let obs: Vec<&PlantObs> = mb.iter().map(|&i| &samples[i].0).collect();
            let lab: Vec<f32> = mb.iter().flat_map(|&i| samples[i].1).collect();
            let lab = Tensor::from_vec(lab, (mb.len(), ACTION_DIM), &dev)?;
            let z = net.encode(&obs)?;
            let mu = net.actor().mean(&z)?;
            let sw: Vec<f32> = mb.iter().map(|&i| per_sample[i]).collect();
            let sw = Tensor::from_vec(sw, (mb.len(), 1), &dev)?;
            let loss = (mu - lab)?
                .sqr()?
                .broadcast_mul(&weights)?
                .broadcast_mul(&sw)?
                .mean_all()?;
            let grads = loss.backward()?;
            adam.step(&grads, cfg.learning_rate, 1.0)?;
            sum += f64::from(loss.to_scalar::<f32>()?);
            n += 1;
        }
        last = (sum / n.max(1) as f64) as f32;
        progress(epoch, last);
    }
    let log_std = net.actor().log_std();
    let target = Tensor::full(cfg.post_bc_std.max(1e-3).ln(), log_std.dims(), &dev)?;
    if let Some(var) = net.params().vars().get("actor.log_std") {
        var.set(&target)?;
    }
    Ok(last)
}
