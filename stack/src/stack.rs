//! [`FlightStack`]: the flight software of one vehicle, cycle by cycle: navigation filter,
//! fault-module scores, LiDAR obstacles, π_safe, the MPC, the learned pilot and
//! `fsw::FlightCore`. The SIL executive is a plant + this stack + telemetry; the C ABI and the
//! Python binding drive the same stack with recorded frames.
//!
//! Everything here is a pure function of the configuration, the reset facts and the sequence of
//! observations and times, so the stack fed the frames a plant recorded gives that flight's
//! commands bit for bit.

use std::cell::Cell;
use std::path::{Path, PathBuf};

use fsw::icd::{
    ActuatorCommand, AnomalyScores, ControllerOutputs, CycleInputs, InferenceStatus, MpcStatus,
    NavEstimate, MAJOR_FRAME_US,
};
use fsw::rate_groups::{Clock, GroupId, RATE_GROUPS};
use fsw::{FlightCore, Mode};
use gnc::attitude::quat_from_icd;
use gnc::mpc::{to_icd, Mpc, Obstacle};
use gnc::nav::NavFilter;
use gnc::safe::{PiSafe, SafeConfig, SafeMode};

use crate::calibration::DetectorCalibration;
use crate::config::{FaultHooks, StackConfig};
use crate::error::StackError;
use crate::frame::SensorInput;
use crate::health::HealthMonitor;
use crate::method::{Method, MethodError};
use crate::monitors::FrameMonitors;
use crate::obstacles::obstacles_from_points;
use crate::pilot::LearnedPilot;
use crate::scrub::{flip_bit, Flip, Scrubber, Upset};

/// What the stack needs to know about the episode at release.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StackInit {
    /// Attitude `q_ib` (w, x, y, z) handed over at release: the navigation filter's prior (a
    /// star-tracker fix, ours). The position comes from the first beacon fix, as the filter is
    /// designed, so the goal itself is not needed.
    pub initial_att_q_ib: [f32; 4],
}

/// Whether a learned detector's scores reach the fault latch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arming {
    /// The latch uses the τ calibration beside the weights (a VAE without one is an error).
    Calibrated,
    /// The VAE scores are computed and reported but the latch sees none and never sets: the
    /// detector is not armed yet (nominal data collection for `aeronav calibrate`).
    Unarmed,
}

/// One cycle's outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StackOutput {
    /// The guarded command for the thrusters.
    pub command: ActuatorCommand,
    /// The mode after this cycle.
    pub mode: Mode,
    /// The mode changed this cycle.
    pub mode_changed: bool,
    /// `CommandSource` code of `command`.
    pub source: u8,
    /// The fault module's scores this cycle (zero for methods without one).
    pub scores: AnomalyScores,
    /// τ in force in the latch.
    pub tau: f32,
    /// The fault latch is set.
    pub latched: bool,
    /// π_θ's `InferenceStatus` code as the core saw it.
    pub policy_status: u8,
    /// The MPC's `MpcStatus` code.
    pub mpc_status: u8,
    /// The navigation estimate.
    pub nav: NavEstimate,
    /// The filter's position relative to the goal, `I`, m.
    pub nav_position_i: [f64; 3],
    /// Obstacles the MPC avoided this cycle.
    pub obstacles: usize,
    /// What the weight scrubber did this cycle.
    pub scrub: ScrubEvent,
    /// The pilot's weights differ from their load-time digests and await a reload: it flies no
    /// command until then.
    pub weights_upset: bool,
}

/// The weight scrubber's news of one cycle (`crate::scrub`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ScrubEvent {
    /// Nothing new (no housekeeping tick, or a clean one).
    #[default]
    None,
    /// A chunk's digest differed: the pilot is unavailable from this cycle on.
    Detected,
    /// The weights were reloaded from their (digest-checked) file and fly again.
    Reloaded,
    /// A reload failed (the file missing, refused by its manifest, or not the network loaded at
    /// first); the pilot stays unavailable and the next housekeeping tick tries again.
    ReloadFailed,
}

/// The learned pilot's scrubber and what a reload needs.
#[derive(Debug, Clone)]
struct WeightScrub {
    scrubber: Scrubber,
    upset: Option<Upset>,
    weights_dir: PathBuf,
    camera_size: (usize, usize),
    channel_scores: bool,
    fixed_memory: bool,
}

impl StackOutput {
    /// The core switched into SafeHold or MpcFallback this cycle (the reward's 1_fault).
    pub fn fault_switch(&self) -> bool {
        self.mode_changed && matches!(self.mode, Mode::SafeHold | Mode::MpcFallback)
    }
}

/// Where the per-cycle anomaly scores come from.
#[derive(Debug, Clone)]
enum ScoreSource {
    /// No fault module.
    None,
    /// The frame-health monitor (`mpc-fdir`).
    Health(HealthMonitor),
    /// The learned pilot's VAE; `armed` decides whether the latch sees its scores.
    Vae { armed: bool },
    /// The fused detector: the VAE's score of z_perct as `overall` and the frame monitors'
    /// scores as the channels; `armed` as for `Vae`.
    Fused {
        monitors: Box<FrameMonitors>,
        armed: bool,
    },
}

impl ScoreSource {
    fn armed(&self) -> bool {
        match self {
            ScoreSource::None => false,
            ScoreSource::Health(_) => true,
            ScoreSource::Vae { armed } | ScoreSource::Fused { armed, .. } => *armed,
        }
    }
}

/// The core's clock: the time the caller hands to [`FlightStack::step`].
struct StepClock(Cell<u64>);

impl Clock for StepClock {
    fn now_us(&self) -> u64 {
        self.0.get()
    }
}

/// The flight software of one episode.
pub struct FlightStack {
    method: Method,
    dt_s: f32,
    hooks: FaultHooks,
    pilot: Option<LearnedPilot>,
    scores: ScoreSource,
    nav: NavFilter,
    mpc: Mpc,
    safe: PiSafe,
    brake: PiSafe,
    core: FlightCore,
    clock: StepClock,
    obstacles: Vec<Obstacle>,
    prev_mode: Mode,
    scrub: Option<WeightScrub>,
}

impl std::fmt::Debug for FlightStack {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FlightStack")
            .field("method", &self.method)
            .field("prev_mode", &self.prev_mode)
            .finish_non_exhaustive()
    }
}

impl FlightStack {
    /// The stack of `method` (weights from `cfg.weights_dir`), its learned detector armed from
    /// its calibration file.
    pub fn new(method: Method, cfg: &StackConfig, init: &StackInit) -> Result<Self, StackError> {
        Self::with_arming(method, cfg, init, Arming::Calibrated)
    }

    /// [`FlightStack::new`] with the learned detector armed or not.
    pub fn with_arming(
        method: Method,
        cfg: &StackConfig,
        init: &StackInit,
        arming: Arming,
    ) -> Result<Self, StackError> {
        method.check_available(&cfg.weights_dir)?;
        let files = crate::manifest::read_checked(method, &cfg.weights_dir)?;
        let mut core_cfg = cfg.core;
        let mut channel_scores = true;
        let (mut pilot, scores) = if let Some(bytes) = &files.weights {
            let path = method.weights_path(&cfg.weights_dir);
            let mut p = LearnedPilot::from_bytes(method, &path, bytes, cfg.camera_size)?;
            if cfg.fixed_memory_inference {
                p = p.into_fixed_memory(method)?;
            }
            let armed = arming == Arming::Calibrated;
            let scores = if !(p.has_detector() && method.has_fault_module()) {
                ScoreSource::None
            } else if method.has_frame_monitors() {
                // The monitors give the channel evidence; the channel VAEs are not scored.
                channel_scores = false;
                p.set_channel_scores(false);
                ScoreSource::Fused {
                    monitors: Box::new(FrameMonitors::new(cfg.cycle_s)),
                    armed,
                }
            } else {
                ScoreSource::Vae { armed }
            };
            if armed && !matches!(scores, ScoreSource::None) {
                core_cfg.latch =
                    load_calibration(method, &cfg.weights_dir, files.calibration.as_ref())?;
            }
            (Some(p), scores)
        } else if method.has_fault_module() {
            (None, ScoreSource::Health(HealthMonitor::new()))
        } else {
            (None, ScoreSource::None)
        };
        // A prior the filter cannot use is refused, not replaced: a wrong attitude would be
        // trusted as a star-tracker fix.
        let q0 = quat_from_icd(&init.initial_att_q_ib)
            .ok_or(StackError::BadInitialAttitude(init.initial_att_q_ib))?;
        let nav = NavFilter::new(cfg.nav, q0).map_err(|e| StackError::NavSetup(e.to_string()))?;
        let mpc = Mpc::new(cfg.mpc).map_err(|e| StackError::MpcSetup(e.to_string()))?;
        let scrub = match &mut pilot {
            Some(p) if cfg.scrub_weights => Some(WeightScrub {
                scrubber: Scrubber::new(&p.memory()).map_err(StackError::Scrub)?,
                upset: None,
                weights_dir: cfg.weights_dir.clone(),
                camera_size: cfg.camera_size,
                channel_scores,
                fixed_memory: cfg.fixed_memory_inference,
            }),
            _ => None,
        };
        Ok(FlightStack {
            method,
            dt_s: cfg.cycle_s,
            hooks: cfg.hooks.clone(),
            pilot,
            scores,
            nav,
            mpc,
            safe: PiSafe::new(cfg.safe),
            brake: PiSafe::new(SafeConfig {
                mode: SafeMode::VelocityNulling,
                ..cfg.safe
            }),
            core: FlightCore::new(core_cfg),
            clock: StepClock(Cell::new(0)),
            obstacles: Vec::new(),
            prev_mode: Mode::Boot,
            scrub,
        })
    }

    /// An exact copy of this stack's state (filter, fault latch, modes, the pilot's recurrent
    /// state, the MPC's references), sharing the candle runtime's weights (a fixed-memory pilot
    /// is copied, so a later upset of one is not seen by the other): fed the same frames from
    /// here on it gives the same outputs bit for bit (SIL-058). The SIL flies one beside the real stack
    /// from a fault's onset, fed the frames the plant would have produced without the fault,
    /// to measure how long the fault disturbs the flight.
    pub fn fork(&self) -> Result<Self, StackError> {
        Ok(FlightStack {
            method: self.method,
            dt_s: self.dt_s,
            hooks: self.hooks.clone(),
            pilot: self.pilot.as_ref().map(LearnedPilot::fork),
            scores: self.scores.clone(),
            nav: self.nav.clone(),
            mpc: self
                .mpc
                .fork()
                .map_err(|e| StackError::MpcSetup(e.to_string()))?,
            safe: self.safe.clone(),
            brake: self.brake.clone(),
            core: self.core.clone(),
            clock: StepClock(Cell::new(self.clock.0.get())),
            obstacles: self.obstacles.clone(),
            prev_mode: self.prev_mode,
            scrub: self.scrub.clone(),
        })
    }

    /// The housekeeping group's weight scrub (`crate::scrub`): a reload if an upset is pending,
    /// else the next chunks' digests. A reload is a recovery action outside the per-tick bound:
    /// it reads the file (its manifest digests checked first) and digests the whole network,
    /// which must equal the load-time digests; a failed reload is tried again next tick.
    fn scrub_tick(&mut self) -> ScrubEvent {
        let (Some(ws), Some(pilot)) = (self.scrub.as_mut(), self.pilot.as_mut()) else {
            return ScrubEvent::None;
        };
        if ws.upset.is_none() {
            return match ws.scrubber.tick(&pilot.memory()) {
                Ok(None) => ScrubEvent::None,
                Ok(Some(u)) => {
                    ws.upset = Some(u);
                    ScrubEvent::Detected
                }
                Err(reason) => {
                    // Memory the scrubber cannot read is memory it cannot vouch for.
                    ws.upset = Some(Upset {
                        tensor: format!("unreadable: {reason}"),
                        first_value: 0,
                    });
                    ScrubEvent::Detected
                }
            };
        }
        let path = self.method.weights_path(&ws.weights_dir);
        let reloaded = crate::manifest::read_checked(self.method, &ws.weights_dir)
            .and_then(|files| {
                // Invariant: a stack with a pilot flies a method that needs weights, so
                // read_checked read them; a None is refused like any failed reload.
                let bytes = files.weights.ok_or_else(|| MethodError::LoadFailed {
                    method: self.method.name(),
                    path: path.display().to_string(),
                    reason: "no weights read".into(),
                })?;
                let p = LearnedPilot::from_bytes(self.method, &path, &bytes, ws.camera_size)?;
                match ws.fixed_memory {
                    true => p.into_fixed_memory(self.method),
                    false => Ok(p),
                }
            })
            .ok()
            .and_then(|mut p| {
                p.set_channel_scores(ws.channel_scores);
                Scrubber::new(&p.memory()).ok().map(|s| (p, s))
            })
            .filter(|(_, s)| s.same_digests(&ws.scrubber));
        match reloaded {
            Some((p, s)) => {
                *pilot = p;
                ws.scrubber = s;
                ws.upset = None;
                ScrubEvent::Reloaded
            }
            None => ScrubEvent::ReloadFailed,
        }
    }

    /// Whether the learned pilot decides in fixed memory (`None` without a pilot).
    pub fn pilot_in_fixed_memory(&self) -> Option<bool> {
        self.pilot.as_ref().map(LearnedPilot::is_fixed_memory)
    }

    /// Housekeeping ticks one scrub pass over the pilot's weights takes (`None` without one).
    pub fn scrub_ticks_per_pass(&self) -> Option<usize> {
        self.scrub.as_ref().map(|w| w.scrubber.ticks_per_pass())
    }

    /// Flips one bit of the learned pilot's weights (see [`crate::scrub::flip_bit`]): the SIL's
    /// radiation upset, applied from outside the flight software. `None` without a pilot.
    pub fn flip_weight_bit(&mut self, pick: u64) -> Option<Result<Flip, String>> {
        self.pilot.as_mut().map(|p| flip_bit(p.memory(), pick))
    }

    /// Flips one bit of the flight core's RAM (`region`'s word image; see
    /// [`FlightCore::inject_upset`]): the SIL's upset of the core's configuration, repaired by
    /// the core's own housekeeping scrub. True if what is stored changed.
    pub fn flip_core_bit(&mut self, region: fsw::integrity::Region, word: usize, bit: u32) -> bool {
        self.core.inject_upset(region, word, bit)
    }

    /// Flips one bit of the navigation filter's state estimate (see
    /// [`NavFilter::flip_state_bit`]): the SIL's upset of the flight state, which no scrub covers
    /// (the estimate changes every cycle); the filter's own innovation gate and beacon reset are
    /// what meet it.
    pub fn flip_nav_bit(&mut self, pick: u64) -> gnc::nav::StateFlip {
        self.nav.flip_state_bit(pick)
    }

    /// The navigation filter's acceptance counters (its beacon resets among them).
    pub fn nav_counters(&self) -> gnc::nav::NavCounters {
        self.nav.counters()
    }

    /// The method flown.
    pub fn method(&self) -> Method {
        self.method
    }

    /// The flight core (events, telemetry ring, counters).
    pub fn core(&self) -> &FlightCore {
        &self.core
    }

    /// One GNC cycle at flight-clock time `time_us` (a multiple of the 50 ms major frame;
    /// scripted [`FaultHooks`] are scheduled by the cycle it falls in).
    pub fn step(&mut self, obs: &SensorInput, time_us: u64) -> StackOutput {
        self.clock.0.set(time_us);
        let cycle = time_us / u64::from(MAJOR_FRAME_US);
        let t = cycle as f32 * self.dt_s;

        let housekeeping = RATE_GROUPS[GroupId::Housekeeping.index()].is_due(cycle as u32);
        let scrub = if housekeeping {
            self.scrub_tick()
        } else {
            ScrubEvent::None
        };
        let weights_upset = self.scrub.as_ref().is_some_and(|w| w.upset.is_some());

        let nav_out = self.nav.step(&obs.frame);
        let est = nav_out.estimate;
        let mut scores = match &mut self.scores {
            ScoreSource::Health(h) => Some(h.score(obs, &nav_out)),
            ScoreSource::Fused { monitors, .. } => Some(AnomalyScores {
                overall: 0.0,
                channel: monitors.score(obs, &est),
            }),
            _ => None,
        };
        if obs.lidar_fresh {
            self.obstacles = if obs.lidar.valid {
                obstacles_from_points(&obs.lidar.points)
            } else {
                Vec::new()
            };
        }
        if self.prev_mode != Mode::SafeHold {
            // π_safe holds the attitude it finds on the first cycle it may be flown.
            self.safe.reset();
        }
        let safe_cmd = self.safe.step(&est);
        let mut mpc_result = self.mpc.step_nav(&est, &self.obstacles);
        if FaultHooks::hit(&self.hooks.mpc_failure_s, t) {
            mpc_result = Err(gnc::mpc::MpcError::OutOfTime { iterations: 0 });
        }
        let (mpc_cmd, mpc_status) = to_icd(&mpc_result);
        // The MPC methods fly the MPC as π_θ. An infeasible horizon means an obstacle's keep-out
        // row is already violated (seen late, or drifting in): the controller brakes (velocity
        // nulling, attitude held) until a plan exists again. Any other failed solve means no
        // policy action this cycle.
        let brake_cmd = self.brake.step(&est);
        let (mut policy, mut policy_status) = if weights_upset {
            // Upset weights fly nothing: the core sees inference unavailable (InferenceFault).
            (ActuatorCommand::ZERO, InferenceStatus::Unavailable as u8)
        } else if let Some(p) = self.pilot.as_mut() {
            match p.decide(obs, &est) {
                Some(d) => {
                    match (&self.scores, scores.as_mut(), d.scores) {
                        (ScoreSource::Vae { .. }, _, _) => scores = d.scores,
                        (ScoreSource::Fused { .. }, Some(s), Some(v)) => s.overall = v.overall,
                        _ => {}
                    }
                    (d.action, InferenceStatus::Ok as u8)
                }
                None => (ActuatorCommand::ZERO, InferenceStatus::Unavailable as u8),
            }
        } else if mpc_status == MpcStatus::Solved as u8 {
            self.brake.reset();
            (mpc_cmd, InferenceStatus::Ok as u8)
        } else if mpc_status == MpcStatus::Infeasible as u8 {
            (brake_cmd, InferenceStatus::Ok as u8)
        } else {
            (ActuatorCommand::ZERO, InferenceStatus::Unavailable as u8)
        };
        if FaultHooks::hit(&self.hooks.overrun_s, t) {
            policy_status = InferenceStatus::Overrun as u8;
            policy = ActuatorCommand::ZERO;
        }
        // A failed decision gives no VAE sample: the latch then skips the cycle rather than
        // counting a made-up clean score.
        // The fused detector's monitors score every cycle; without a decision its overall score
        // stays 0, which decides nothing: its calibration must decide on the channels
        // (`load_calibration` refuses any other rule for it).
        let (to_latch, scores_fresh) = match &self.scores {
            s if !s.armed() => (AnomalyScores::default(), true),
            ScoreSource::Vae { .. } => (scores.unwrap_or_default(), scores.is_some()),
            _ => (scores.unwrap_or_default(), true),
        };
        let inputs = CycleInputs {
            time_us,
            sensors: obs.frame,
            nav: est,
            scores: to_latch,
            scores_fresh,
            controllers: ControllerOutputs {
                policy,
                policy_status,
                safe: safe_cmd,
                mpc: mpc_cmd,
                mpc_status,
            },
            ground: Default::default(),
        };
        let out = self.core.step(&self.clock, &inputs, &mut ());
        let mode = Mode::try_from(out.mode).unwrap_or(Mode::Passive);
        self.prev_mode = mode;
        let tele = self.core.latest_telemetry().copied().unwrap_or_default();
        let p = self.nav.position_i();
        StackOutput {
            command: out.command,
            mode,
            mode_changed: out.mode_changed,
            source: out.source,
            scores: scores.unwrap_or_default(),
            tau: tele.tau,
            latched: out.fault_latched,
            policy_status,
            mpc_status,
            nav: est,
            nav_position_i: [p[0], p[1], p[2]],
            obstacles: self.obstacles.len(),
            scrub,
            weights_upset,
        }
    }
}

/// The latch of `method`'s calibration in `weights_dir`, from the file as
/// [`crate::manifest::read_checked`] read and checked it; missing or unusable is a typed error
/// naming the file and the command that writes it.
fn load_calibration(
    method: Method,
    weights_dir: &Path,
    file: Option<&Result<Vec<u8>, String>>,
) -> Result<fsw::latch::LatchConfig, StackError> {
    let path = method.calibration_path(weights_dir);
    let command = method.calibrate_command(weights_dir);
    let invalid = |reason: String| MethodError::CalibrationInvalid {
        method: method.name(),
        path: path.display().to_string(),
        reason,
        command: command.clone(),
    };
    let bytes = match file {
        None => {
            return Err(MethodError::CalibrationMissing {
                method: method.name(),
                path: path.display().to_string(),
                command,
            }
            .into())
        }
        Some(Err(reason)) => return Err(invalid(reason.clone()).into()),
        Some(Ok(bytes)) => bytes,
    };
    let text = std::str::from_utf8(bytes).map_err(|e| invalid(e.to_string()))?;
    let cal = DetectorCalibration::parse(text, &path).map_err(|e| invalid(e.to_string()))?;
    // The fused detector has no overall score on a failed decision, so it may only decide on its
    // channels, which the monitors score every cycle.
    if method.has_frame_monitors() && cal.decide_on != fsw::latch::DecideOn::Channels {
        return Err(invalid(format!(
            "decide_on is `{}`; the fused detector decides on `channels`",
            cal.decide_on.name()
        ))
        .into());
    }
    Ok(cal
        .latch_config(&path)
        .map_err(|e| invalid(e.to_string()))?)
}
