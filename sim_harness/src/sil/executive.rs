//! The host flight executive: one SIL episode, 50 ms of simulated time per cycle.
//!
//! The executive is the plant + the flight software ([`stack::FlightStack`]: navigation
//! filter → fault module score → obstacles from the LiDAR → candidate commands (π_θ, π_safe,
//! MPC) → `fsw::FlightCore`) + telemetry: each cycle the plant's frame goes into the stack, the
//! guarded command goes to the plant, and one row is recorded. The core's clock is simulated
//! time, so every recorded figure except decision latency is a pure function of the seed.

use std::time::Instant;

use fsw::icd::MAJOR_FRAME_US;
use gnc::attitude::quat_from_icd;
use nalgebra::{UnitQuaternion, Vector3};
use stack::{ExecClock, FlightStack, Method, SensorPreset, StackConfig, StackInit};

use super::budget::{BudgetLog, Pacer};
use super::campaign::DEFAULT_WEIGHTS_DIR;
use super::error::SilError;
use super::telemetry::CycleRow;
use crate::config::EnvConfig;
use crate::env::{Env, ResetInfo};

/// Everything one SIL episode needs besides the method and the seed: the plant and the flight
/// stack it flies.
#[derive(Debug, Clone, PartialEq)]
pub struct SilConfig {
    /// The plant.
    pub env: EnvConfig,
    /// The flight software (its camera size and cycle follow `env`; [`fly`] checks it).
    pub stack: StackConfig,
    /// Keep what the figures need (debris, a LiDAR sweep at the fault).
    pub record_figures: bool,
}

impl SilConfig {
    /// Evaluation protocol (SPEC §3) with the given plant preset.
    pub fn evaluation(mut env: EnvConfig) -> Self {
        env.faults = crate::config::FaultConfig::evaluation();
        let mut stack = StackConfig::evaluation(SensorPreset::Train, DEFAULT_WEIGHTS_DIR);
        stack.camera_size = (env.sensors.camera.width, env.sensors.camera.height);
        stack.cycle_s = env.dt_s;
        SilConfig {
            env,
            stack,
            record_figures: false,
        }
    }
}

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Within the success radius, no collision.
    Success,
    /// Hit a fragment.
    Collision,
    /// Left the workspace.
    OutOfWorkspace,
    /// Ran out of time.
    Truncated,
}

impl Outcome {
    /// Name for tables.
    pub const fn name(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::Collision => "collision",
            Outcome::OutOfWorkspace => "out_of_workspace",
            Outcome::Truncated => "truncated",
        }
    }
}

/// A fragment for the figures: position in `I` and bounding radius, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DebrisMark {
    /// Centre, `I`.
    pub position_m: [f32; 3],
    /// Bounding radius.
    pub radius_m: f32,
}

/// What the figures need beyond the telemetry.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FigureData {
    /// Fragments at the start.
    pub debris: Vec<DebrisMark>,
    /// Vehicle position and the LiDAR returns (both `I`) of the first sweep at or after the
    /// fault onset (or the first sweep if no fault fired).
    pub sweep: Option<([f32; 3], Vec<[f32; 3]>)>,
}

/// One flown episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeResult {
    /// The method flown.
    pub method: Method,
    /// The episode seed.
    pub seed: u64,
    /// The plant's reset report (start, goal, fault schedule).
    pub reset: ResetInfo,
    /// One row per cycle, in order.
    pub rows: Vec<CycleRow>,
    /// How it ended.
    pub outcome: Outcome,
    /// Sum of the rewards.
    pub total_reward: f64,
    /// Wall-clock time of each decision (frame in → command out), µs. Not deterministic;
    /// left out of [`EpisodeResult::same_flight`].
    pub latency_us: Vec<f32>,
    /// Figure data, when asked for.
    pub figures: Option<FigureData>,
    /// The rate groups' execution times, for an episode flown in real time (under the wall
    /// clock; `None` under the simulated clock, where every group takes 0 µs). Not
    /// deterministic; left out of [`EpisodeResult::same_flight`].
    pub budget: Option<BudgetLog>,
}

impl EpisodeResult {
    /// Everything except the wall-clock latencies is equal (the determinism check).
    pub fn same_flight(&self, other: &EpisodeResult) -> bool {
        self.method == other.method
            && self.seed == other.seed
            && self.reset == other.reset
            && self.outcome == other.outcome
            && self.total_reward.to_bits() == other.total_reward.to_bits()
            && self.figures == other.figures
            && self.rows.len() == other.rows.len()
            && self
                .rows
                .iter()
                .zip(&other.rows)
                .all(|(a, b)| a.csv("", 0) == b.csv("", 0))
    }
}

/// Flies one episode of `method` from `seed`; learned methods load their weights from
/// `cfg.stack.weights_dir`.
pub fn run_episode(method: Method, cfg: &SilConfig, seed: u64) -> Result<EpisodeResult, SilError> {
    let mut env = Env::new(cfg.env.clone())?;
    // The clean frames a shadow of the stack flies on from the onset (recovery time).
    env.set_clean_twin(true);
    let (mut obs, reset) = env.reset(seed);
    fly(method, cfg, &mut env, &mut obs, reset, seed)
}

/// One cycle as an observer of the flight sees it (a replay export, a viewer): the frame the
/// stack decided on, the cycle's telemetry row (what it decided), the core and the plant after
/// the step.
pub struct CycleView<'a> {
    /// The telemetry row recorded for the cycle.
    pub row: &'a CycleRow,
    /// The sensor frame the stack decided on (stamped at `row.t_s`).
    pub seen: &'a crate::env::Observation,
    /// The plant after the cycle's step (at `row.t_s` + one cycle).
    pub plant: &'a crate::plant::Plant,
    /// The flight core after the decision (its configuration holds the calibrated τ).
    pub core: &'a fsw::FlightCore,
}

/// Flies one episode on an environment already reset (scripted scenarios use this).
pub fn fly(
    method: Method,
    cfg: &SilConfig,
    env: &mut Env,
    obs: &mut crate::env::Observation,
    reset: ResetInfo,
    seed: u64,
) -> Result<EpisodeResult, SilError> {
    fly_observed(method, cfg, env, obs, reset, seed, &mut |_| {})
}

/// [`fly`] with `observe` called once per cycle, after the cycle's row is recorded. The
/// observer sees the flight and cannot change it: the episode is the one `fly` flies, bit for
/// bit (a replay export uses this).
pub fn fly_observed(
    method: Method,
    cfg: &SilConfig,
    env: &mut Env,
    obs: &mut crate::env::Observation,
    reset: ResetInfo,
    seed: u64,
    observe: &mut dyn FnMut(&CycleView<'_>),
) -> Result<EpisodeResult, SilError> {
    let truth0 = env
        .plant()
        .map(|p| p.vehicle_state())
        .ok_or(SilError::Sim(crate::error::SimError::NotReset))?;
    let init = StackInit {
        initial_att_q_ib: truth0.att_q_ib,
    };
    let camera = (cfg.env.sensors.camera.width, cfg.env.sensors.camera.height);
    if cfg.stack.camera_size != camera || cfg.stack.cycle_s != cfg.env.dt_s {
        return Err(SilError::InvalidParameter {
            field: "stack",
            reason: format!(
                "the stack expects a {:?} camera and a {} s cycle, the plant gives {camera:?} and {} s",
                cfg.stack.camera_size, cfg.stack.cycle_s, cfg.env.dt_s
            ),
        });
    }
    let mut stack = FlightStack::new(method, &cfg.stack, &init)?;
    // From the onset: the same stack forked, fed the frames the plant would have produced
    // without the fault, and its next frame (the env's clean twin; none without one).
    let mut shadow: Option<(FlightStack, crate::env::Observation)> = None;
    let goal = Vector3::new(reset.goal_m[0], reset.goal_m[1], reset.goal_m[2]).cast::<f64>();

    let mut figures = cfg.record_figures.then(|| {
        let mut views = Vec::new();
        if let Some(p) = env.plant() {
            p.debris_views(&mut views);
        }
        FigureData {
            debris: views
                .iter()
                .map(|v| DebrisMark {
                    position_m: [
                        v.pose.translation.x,
                        v.pose.translation.y,
                        v.pose.translation.z,
                    ],
                    radius_m: v.radius,
                })
                .collect(),
            sweep: None,
        }
    });
    let onset = reset.faults.first().map(|f| f.onset_s);

    let mut rows = Vec::with_capacity(cfg.env.max_steps as usize);
    let mut latency_us = Vec::with_capacity(cfg.env.max_steps as usize);
    let mut total_reward = 0.0f64;
    let dt = cfg.env.dt_s;
    // Under the wall clock the frames are paced in real time and the groups' times logged.
    let mut pacer = (cfg.stack.clock == ExecClock::Wall).then(Pacer::start);
    let outcome = loop {
        let cycle = rows.len() as u32;
        let t = cycle as f32 * dt;
        let time_us = u64::from(cycle) * u64::from(MAJOR_FRAME_US);

        if let Some(p) = pacer.as_mut() {
            p.wait_for(cycle);
        }
        let started = Instant::now();
        let out = stack.step(obs, time_us);
        latency_us.push(started.elapsed().as_secs_f32() * 1e6);
        if let Some(p) = pacer.as_mut() {
            p.frame_done(stack.core().scheduler().stats());
        }
        // After the real decision, so the shadow never shows in the measured latency.
        let shadow_command = shadow
            .as_mut()
            .map(|(s, clean)| s.step(clean, time_us).command);

        let mut step = env.step(&out.command, out.fault_switch())?;
        if let Some(clean) = step.clean_obs.take() {
            match shadow.as_mut() {
                Some((_, next)) => *next = clean,
                // The fork holds the state before the first faulted frame: both stacks now
                // consume the step's frames, the real one the faulted, the shadow the clean.
                None => shadow = Some((stack.fork()?, clean)),
            }
        }
        total_reward += f64::from(step.reward);

        if let (Some(fig), true) = (figures.as_mut(), step.obs.lidar_fresh) {
            let due = onset.is_none_or(|o| t + dt >= o);
            if fig.sweep.is_none() && due && step.obs.lidar.valid {
                let s = step.info.truth;
                let q = quat_from_icd(&s.att_q_ib).unwrap_or_else(UnitQuaternion::identity);
                let q_bi = q.inverse();
                let pts = step
                    .obs
                    .lidar
                    .points
                    .iter()
                    .map(|p| {
                        let v = q_bi * Vector3::new(p[0], p[1], p[2]).cast::<f64>();
                        let x = |k: usize| (v[k] + f64::from(s.position_m[k])) as f32;
                        [x(0), x(1), x(2)]
                    })
                    .collect();
                fig.sweep = Some((s.position_m, pts));
            }
        }

        let truth = step.info.truth;
        let p_rel = Vector3::new(
            truth.position_m[0],
            truth.position_m[1],
            truth.position_m[2],
        )
        .cast::<f64>()
            - goal;
        let p_nav = Vector3::from(out.nav_position_i);
        let nav_error_m = (p_nav - p_rel).norm() as f32;
        let fault_active = reset
            .faults
            .iter()
            .any(|f| f.components.iter().any(|c| c.active_at(f.onset_s, t + dt)));
        rows.push(CycleRow {
            cycle,
            t_s: t,
            mode: out.mode,
            source: out.source,
            score: out.scores.overall,
            channel_scores: out.scores.channel,
            tau: out.tau,
            latched: out.latched,
            command: out.command,
            policy_status: out.policy_status,
            mpc_status: out.mpc_status,
            nav_valid: out.nav.valid,
            nav_error_m: if nav_error_m.is_finite() {
                nav_error_m
            } else {
                f32::MAX
            },
            distance_m: step.info.distance_to_goal_m,
            clearance_m: step.info.clearance_m,
            fault_active,
            faulted: step.info.faulted,
            obstacles: out.obstacles.min(usize::from(u16::MAX)) as u16,
            reward: step.reward,
            position_m: truth.position_m,
            collided: step.info.collided,
            success: step.info.success,
            shadow_command,
        });
        if let (Some(row), Some(plant)) = (rows.last(), env.plant()) {
            observe(&CycleView {
                row,
                seen: obs,
                plant,
                core: stack.core(),
            });
        }
        *obs = step.obs;
        if step.terminated || step.truncated {
            break if step.info.success {
                Outcome::Success
            } else if step.info.collided {
                Outcome::Collision
            } else if step.info.out_of_workspace {
                Outcome::OutOfWorkspace
            } else {
                Outcome::Truncated
            };
        }
    };
    Ok(EpisodeResult {
        method,
        seed,
        reset,
        rows,
        outcome,
        total_reward,
        latency_us,
        figures,
        budget: pacer.map(Pacer::finish),
    })
}
