//! The host flight executive: one SIL episode, 50 ms of simulated time per cycle.
//!
//! Per cycle: plant sensor frame → navigation filter → fault module score → obstacles from the
//! LiDAR → candidate commands (π_θ, π_safe, MPC) → `fsw::FlightCore` (latch, mode manager,
//! guard) → the guarded command to the plant. The core's clock is simulated time, so every
//! recorded figure except decision latency is a pure function of the seed.

use std::cell::Cell;
use std::time::Instant;

use fsw::icd::{
    ActuatorCommand, AnomalyScores, ControllerOutputs, CycleInputs, InferenceStatus, MpcStatus,
    MAJOR_FRAME_US,
};
use fsw::rate_groups::Clock;
use fsw::{CoreConfig, FlightCore, Mode};
use gnc::attitude::quat_from_icd;
use gnc::mpc::{to_icd, Mpc, MpcConfig, Obstacle};
use gnc::nav::{NavConfig, NavFilter};
use gnc::safe::{PiSafe, SafeConfig, SafeMode};
use nalgebra::{UnitQuaternion, Vector3};

use super::error::SilError;
use super::health::HealthMonitor;
use super::learned::LearnedPilot;
use super::method::{Method, MethodError};
use super::perception::obstacles_from_points;
use super::telemetry::CycleRow;
use crate::config::EnvConfig;
use crate::env::{Env, ResetInfo};

/// Scripted failures of the flight software itself (not of the plant's sensors), for tests and
/// what-if runs: intervals `[start, end)` in seconds of simulated time.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Injections {
    /// The policy's decision overruns its deadline (status Overrun, action not flown).
    pub overrun_s: Vec<(f32, f32)>,
    /// The MPC solve runs out of time (status OutOfTime).
    pub mpc_failure_s: Vec<(f32, f32)>,
}

impl Injections {
    fn hit(iv: &[(f32, f32)], t: f32) -> bool {
        iv.iter().any(|&(a, b)| t >= a && t < b)
    }
}

/// MPC time limit in the SIL, s: far above any solve, so only the iteration limit binds.
pub const SIL_MPC_TIME_LIMIT_S: f64 = 10.0;

/// Everything one SIL episode needs besides the method and the seed.
#[derive(Debug, Clone, PartialEq)]
pub struct SilConfig {
    /// The plant.
    pub env: EnvConfig,
    /// The flight core (latch calibration, mode timing).
    pub core: CoreConfig,
    /// Navigation filter.
    pub nav: NavConfig,
    /// MPC (π_θ of the MPC methods and the MpcFallback controller).
    pub mpc: MpcConfig,
    /// π_safe.
    pub safe: SafeConfig,
    /// Flight-software failures to inject.
    pub injections: Injections,
    /// Directory of the learned methods' weight files.
    pub weights_dir: std::path::PathBuf,
    /// Keep what the figures need (debris, a LiDAR sweep at the fault).
    pub record_figures: bool,
}

impl SilConfig {
    /// Evaluation protocol (SPEC §3) with the given plant preset.
    pub fn evaluation(mut env: EnvConfig) -> Self {
        env.faults = crate::config::FaultConfig::evaluation();
        SilConfig {
            env,
            core: CoreConfig::default(),
            nav: NavConfig::default(),
            // Iteration limit only: a wall-clock limit would make the flight depend on machine
            // load. Decision latency is measured instead.
            mpc: MpcConfig {
                time_limit_s: SIL_MPC_TIME_LIMIT_S,
                ..MpcConfig::default()
            },
            safe: SafeConfig::default(),
            injections: Injections::default(),
            weights_dir: super::campaign::DEFAULT_WEIGHTS_DIR.into(),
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

/// The core's clock: simulated time, so rate-group timing is deterministic.
struct SimClock(Cell<u64>);

impl Clock for SimClock {
    fn now_us(&self) -> u64 {
        self.0.get()
    }
}

/// Flies one episode of `method` from `seed`; learned methods load their weights from
/// `cfg.weights_dir`.
pub fn run_episode(method: Method, cfg: &SilConfig, seed: u64) -> Result<EpisodeResult, SilError> {
    let mut env = Env::new(cfg.env.clone())?;
    let (mut obs, reset) = env.reset(seed);
    fly(method, cfg, &mut env, &mut obs, reset, seed)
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
    method.check_available(&cfg.weights_dir)?;
    let mut pilot = if method.needs_weights() {
        let path = method.weights_path(&cfg.weights_dir);
        let p = LearnedPilot::load(method, &path, &cfg.env)?;
        if p.has_detector() {
            // τ for a VAE comes from its calibration, which nothing writes yet.
            return Err(MethodError::CalibrationMissing {
                method: method.name(),
                path: path
                    .with_extension("calibration.json")
                    .display()
                    .to_string(),
            }
            .into());
        }
        Some(p)
    } else {
        None
    };
    let truth0 = env
        .plant()
        .map(|p| p.vehicle_state())
        .ok_or(SilError::Sim(crate::error::SimError::NotReset))?;
    // The attitude prior is the hand-over attitude at release (a star-tracker fix, ours); the
    // position comes from the first beacon fix, as the filter is designed.
    let q0 = quat_from_icd(&truth0.att_q_ib).unwrap_or_else(UnitQuaternion::identity);
    let mut nav = NavFilter::new(cfg.nav, q0).map_err(|e| SilError::NavSetup(e.to_string()))?;
    let mut mpc = Mpc::new(cfg.mpc).map_err(|e| SilError::MpcSetup(e.to_string()))?;
    let mut safe = PiSafe::new(cfg.safe);
    let mut brake = PiSafe::new(SafeConfig {
        mode: SafeMode::VelocityNulling,
        ..cfg.safe
    });
    let mut health = HealthMonitor::new();
    let mut core = FlightCore::new(cfg.core);
    let clock = SimClock(Cell::new(0));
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

    let mut obstacles: Vec<Obstacle> = Vec::new();
    let mut rows = Vec::with_capacity(cfg.env.max_steps as usize);
    let mut latency_us = Vec::with_capacity(cfg.env.max_steps as usize);
    let mut total_reward = 0.0f64;
    let mut prev_mode = Mode::Boot;
    let dt = cfg.env.dt_s;
    let outcome = loop {
        let cycle = rows.len() as u32;
        let t = cycle as f32 * dt;
        let time_us = u64::from(cycle) * u64::from(MAJOR_FRAME_US);
        clock.0.set(time_us);

        let started = Instant::now();
        let nav_out = nav.step(&obs.frame);
        let est = nav_out.estimate;
        let scores = if method.has_fault_module() {
            health.score(obs, &nav_out)
        } else {
            AnomalyScores::default()
        };
        if obs.lidar_fresh {
            obstacles = if obs.lidar.valid {
                obstacles_from_points(&obs.lidar.points)
            } else {
                Vec::new()
            };
        }
        if prev_mode != Mode::SafeHold {
            // π_safe holds the attitude it finds on the first cycle it may be flown.
            safe.reset();
        }
        let safe_cmd = safe.step(&est);
        let mut mpc_result = mpc.step_nav(&est, &obstacles);
        if Injections::hit(&cfg.injections.mpc_failure_s, t) {
            mpc_result = Err(gnc::mpc::MpcError::OutOfTime { iterations: 0 });
        }
        let (mpc_cmd, mpc_status) = to_icd(&mpc_result);
        // The MPC methods fly the MPC as π_θ. An infeasible horizon means an obstacle's keep-out
        // row is already violated (seen late, or drifting in): the controller brakes (velocity
        // nulling, attitude held) until a plan exists again. Any other failed solve means no
        // policy action this cycle.
        let brake_cmd = brake.step(&est);
        let (mut policy, mut policy_status) = if let Some(p) = pilot.as_mut() {
            match p.decide(obs, &est) {
                Some(a) => (a, InferenceStatus::Ok as u8),
                None => (ActuatorCommand::ZERO, InferenceStatus::Unavailable as u8),
            }
        } else if mpc_status == MpcStatus::Solved as u8 {
            brake.reset();
            (mpc_cmd, InferenceStatus::Ok as u8)
        } else if mpc_status == MpcStatus::Infeasible as u8 {
            (brake_cmd, InferenceStatus::Ok as u8)
        } else {
            (ActuatorCommand::ZERO, InferenceStatus::Unavailable as u8)
        };
        if Injections::hit(&cfg.injections.overrun_s, t) {
            policy_status = InferenceStatus::Overrun as u8;
            policy = ActuatorCommand::ZERO;
        }
        let inputs = CycleInputs {
            time_us,
            sensors: obs.frame,
            nav: est,
            scores,
            scores_fresh: true,
            controllers: ControllerOutputs {
                policy,
                policy_status,
                safe: safe_cmd,
                mpc: mpc_cmd,
                mpc_status,
            },
            ground: Default::default(),
        };
        let out = core.step(&clock, &inputs, &mut ());
        latency_us.push(started.elapsed().as_secs_f32() * 1e6);

        let mode = Mode::try_from(out.mode).unwrap_or(Mode::Passive);
        let fault_switch = out.mode_changed && matches!(mode, Mode::SafeHold | Mode::MpcFallback);
        prev_mode = mode;
        let step = env.step(&out.command, fault_switch)?;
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
        let nav_error_m = (nav.position_i() - p_rel).norm() as f32;
        let fault_active = reset
            .faults
            .iter()
            .any(|f| f.components.iter().any(|c| c.active_at(f.onset_s, t + dt)));
        let tele = core.latest_telemetry().copied().unwrap_or_default();
        rows.push(CycleRow {
            cycle,
            t_s: t,
            mode,
            source: out.source,
            score: scores.overall,
            channel_scores: scores.channel,
            tau: tele.tau,
            latched: out.fault_latched,
            command: out.command,
            policy_status,
            mpc_status,
            nav_valid: est.valid,
            nav_error_m: if nav_error_m.is_finite() {
                nav_error_m
            } else {
                f32::MAX
            },
            distance_m: step.info.distance_to_goal_m,
            clearance_m: step.info.clearance_m,
            fault_active,
            faulted: step.info.faulted,
            obstacles: obstacles.len().min(usize::from(u16::MAX)) as u16,
            reward: step.reward,
            position_m: truth.position_m,
            collided: step.info.collided,
            success: step.info.success,
        });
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
    })
}
