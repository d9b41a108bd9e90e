//! [`FlightStack`]: the flight software of one vehicle, cycle by cycle: navigation filter,
//! fault-module scores, LiDAR obstacles, π_safe, the MPC, the learned pilot and
//! `fsw::FlightCore`. The SIL executive is a plant + this stack + telemetry; the C ABI and the
//! Python binding drive the same stack with recorded frames.
//!
//! Everything here is a pure function of the configuration, the reset facts and the sequence of
//! observations and times, so the stack fed the frames a plant recorded gives that flight's
//! commands bit for bit.

use std::cell::Cell;
use std::path::Path;
use std::time::Instant;

use fsw::icd::{ActuatorCommand, AnomalyScores, CycleInputs, NavEstimate, MAJOR_FRAME_US};
use fsw::rate_groups::Clock;
use fsw::{FlightCore, Mode};
use gnc::attitude::quat_from_icd;
use gnc::mpc::{Mpc, Obstacle};
use gnc::nav::NavFilter;
use gnc::safe::{PiSafe, SafeConfig, SafeMode};

use crate::calibration::DetectorCalibration;
use crate::config::{ExecClock, FaultHooks, PilotRuntime, StackConfig};
use crate::error::StackError;
use crate::frame::SensorInput;
use crate::groups::{Frame, Parts, ScoreSource, WeightScrub};
use crate::health::HealthMonitor;
use crate::method::{Method, MethodError};
use crate::monitors::FrameMonitors;
use crate::pilot::LearnedPilot;
use crate::scrub::{flip_bit, Flip, Scrubber};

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

impl StackOutput {
    /// The core switched into SafeHold or MpcFallback this cycle (the reward's 1_fault).
    pub fn fault_switch(&self) -> bool {
        self.mode_changed && matches!(self.mode, Mode::SafeHold | Mode::MpcFallback)
    }
}

/// The core's clock ([`ExecClock`]): the frame time the caller hands to [`FlightStack::step`],
/// or wall time since `wall`.
#[derive(Debug, Clone)]
struct StepClock {
    frame_us: Cell<u64>,
    wall: Option<Instant>,
}

impl StepClock {
    fn new(kind: ExecClock) -> Self {
        StepClock {
            frame_us: Cell::new(0),
            wall: (kind == ExecClock::Wall).then(Instant::now),
        }
    }
}

impl Clock for StepClock {
    fn now_us(&self) -> u64 {
        match self.wall {
            // Saturates after 584,000 years.
            Some(t0) => u64::try_from(t0.elapsed().as_micros()).unwrap_or(u64::MAX),
            None => self.frame_us.get(),
        }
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
            if let PilotRuntime::FixedMemory(precision) = cfg.pilot_runtime {
                p = p.into_fixed_memory(method, precision)?;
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
                scrubber: Scrubber::new(&mut p.memory()).map_err(StackError::Scrub)?,
                upset: None,
                weights_dir: cfg.weights_dir.clone(),
                camera_size: cfg.camera_size,
                channel_scores,
                runtime: cfg.pilot_runtime,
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
            clock: StepClock::new(cfg.clock),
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
            clock: self.clock.clone(),
            obstacles: self.obstacles.clone(),
            prev_mode: self.prev_mode,
            scrub: self.scrub.clone(),
        })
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

    /// One major frame at flight-clock time `time_us` (a multiple of the 50 ms major frame;
    /// scripted [`FaultHooks`] are scheduled by the cycle it falls in): the core runs the
    /// frame's rate groups over this stack's parts (`crate::groups`) and decides.
    pub fn step(&mut self, obs: &SensorInput, time_us: u64) -> StackOutput {
        self.clock.frame_us.set(time_us);
        let cycle = time_us / u64::from(MAJOR_FRAME_US);
        let weights_upset = self.scrub.as_ref().is_some_and(|w| w.upset.is_some());
        let parts = Parts {
            method: self.method,
            hooks: &self.hooks,
            pilot: self.pilot.as_mut(),
            scores: &mut self.scores,
            nav: &mut self.nav,
            mpc: &mut self.mpc,
            safe: &mut self.safe,
            brake: &mut self.brake,
            obstacles: &mut self.obstacles,
            scrub: self.scrub.as_mut(),
        };
        let t_s = cycle as f32 * self.dt_s;
        let mut frame = Frame::new(parts, obs, t_s, self.prev_mode, weights_upset);
        // GNC's work fills the navigation, scores and commands in.
        let inputs = CycleInputs {
            time_us,
            sensors: obs.frame,
            ..CycleInputs::default()
        };
        let out = self.core.step(&self.clock, &inputs, &mut frame);
        let made = frame.products;
        let mode = Mode::try_from(out.mode).unwrap_or(Mode::Passive);
        self.prev_mode = mode;
        let tele = self.core.latest_telemetry().copied().unwrap_or_default();
        let p = self.nav.position_i();
        StackOutput {
            command: out.command,
            mode,
            mode_changed: out.mode_changed,
            source: out.source,
            scores: made.scores.unwrap_or_default(),
            tau: tele.tau,
            latched: out.fault_latched,
            policy_status: self.core.policy_status(),
            mpc_status: made.mpc_status,
            nav: made.nav,
            nav_position_i: [p[0], p[1], p[2]],
            obstacles: self.obstacles.len(),
            scrub: made.scrub,
            weights_upset: self.scrub.as_ref().is_some_and(|w| w.upset.is_some()),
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
