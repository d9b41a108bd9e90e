//! The flight stack's work in one major frame, by rate group (`fsw::rate_groups`'s table), which
//! `fsw::FlightCore` runs in table order and times against each group's budget:
//!
//! | group | work here | then the core |
//! |---|---|---|
//! | perception | navigation filter, frame-health or frame-monitor scores, LiDAR obstacles, the learned pilot's tokenizers, encoder and VAE (`perceive`) | — |
//! | GNC | π_θ's heads on that z_perct (`act`), π_safe, the MPC, the braking law; the candidate commands and scores go into the cycle's inputs | latch, mode manager, guard |
//! | housekeeping | the weight scrub (a chunk's digest, or the reload after an upset) | its own table and configuration scrub first |
//!
//! Under the wall clock a perception run past its budget makes the frame's decision late, which
//! the core reads as an inference overrun (FSW-016).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use fsw::events::EventLog;
use fsw::executive::GroupWork;
use fsw::icd::{
    ActuatorCommand, AnomalyScores, ControllerOutputs, CycleInputs, InferenceStatus, MpcStatus,
    NavEstimate,
};
use fsw::Mode;
use gnc::mpc::{to_icd, Mpc, MpcError, Obstacle};
use gnc::nav::NavFilter;
use gnc::safe::PiSafe;

use crate::config::{FaultHooks, PilotRuntime};
use crate::frame::SensorInput;
use crate::health::HealthMonitor;
use crate::method::{Method, MethodError};
use crate::monitors::FrameMonitors;
use crate::obstacles::obstacles_from_points;
use crate::pilot::LearnedPilot;
use crate::scrub::{Scrubber, Upset};
use crate::stack::ScrubEvent;

/// Where the per-cycle anomaly scores come from.
#[derive(Debug, Clone)]
pub(crate) enum ScoreSource {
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

/// The learned pilot's scrubber and what a reload needs.
#[derive(Debug, Clone)]
pub(crate) struct WeightScrub {
    pub(crate) scrubber: Scrubber,
    pub(crate) upset: Option<Upset>,
    pub(crate) weights_dir: PathBuf,
    pub(crate) camera_size: (usize, usize),
    pub(crate) channel_scores: bool,
    pub(crate) runtime: PilotRuntime,
}

impl WeightScrub {
    /// One housekeeping tick (`crate::scrub`): a reload if an upset is pending, else the next
    /// chunks' digests. A reload is a recovery action outside the per-tick bound: it reads the
    /// file (its manifest digests checked first) and digests the whole network, which must equal
    /// the load-time digests; a failed reload is tried again next tick.
    fn tick(&mut self, method: Method, pilot: &mut LearnedPilot) -> ScrubEvent {
        if self.upset.is_none() {
            return match self.scrubber.tick(&mut pilot.memory()) {
                Ok(None) => ScrubEvent::None,
                Ok(Some(u)) => {
                    self.upset = Some(u);
                    ScrubEvent::Detected
                }
                Err(reason) => {
                    // Memory the scrubber cannot read is memory it cannot vouch for.
                    self.upset = Some(Upset {
                        tensor: format!("unreadable: {reason}"),
                        first_value: 0,
                    });
                    ScrubEvent::Detected
                }
            };
        }
        let path = method.weights_path(&self.weights_dir);
        let reloaded = crate::manifest::read_checked(method, &self.weights_dir)
            .and_then(|files| {
                // Invariant: a stack with a pilot flies a method that needs weights, so
                // read_checked read them; a None is refused like any failed reload.
                let bytes = files.weights.ok_or_else(|| MethodError::LoadFailed {
                    method: method.name(),
                    path: path.display().to_string(),
                    reason: "no weights read".into(),
                })?;
                let p = LearnedPilot::from_bytes(method, &path, &bytes, self.camera_size)?;
                match self.runtime {
                    PilotRuntime::FixedMemory(precision) => p.into_fixed_memory(method, precision),
                    PilotRuntime::Candle => Ok(p),
                }
            })
            .ok()
            .and_then(|mut p| {
                p.set_channel_scores(self.channel_scores);
                Scrubber::new(&mut p.memory()).ok().map(|s| (p, s))
            })
            .filter(|(_, s)| s.same_digests(&self.scrubber));
        match reloaded {
            Some((p, s)) => {
                *pilot = p;
                self.scrubber = s;
                self.upset = None;
                ScrubEvent::Reloaded
            }
            None => ScrubEvent::ReloadFailed,
        }
    }
}

/// The stack's components one frame works on (borrowed from the `FlightStack`).
pub(crate) struct Parts<'a> {
    pub(crate) method: Method,
    pub(crate) hooks: &'a FaultHooks,
    pub(crate) pilot: Option<&'a mut LearnedPilot>,
    pub(crate) scores: &'a mut ScoreSource,
    pub(crate) nav: &'a mut NavFilter,
    pub(crate) mpc: &'a mut Mpc,
    pub(crate) safe: &'a mut PiSafe,
    pub(crate) brake: &'a mut PiSafe,
    pub(crate) obstacles: &'a mut Vec<Obstacle>,
    pub(crate) scrub: Option<&'a mut WeightScrub>,
}

/// What the frame's groups produced, for the stack's output.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Products {
    /// The navigation estimate (perception).
    pub(crate) nav: NavEstimate,
    /// This cycle's anomaly scores as reported (`None` for methods without a fault module, and
    /// for a learned detector whose decision failed).
    pub(crate) scores: Option<AnomalyScores>,
    /// The MPC's status.
    pub(crate) mpc_status: u8,
    /// What the housekeeping scrub did.
    pub(crate) scrub: ScrubEvent,
}

/// One frame's work: the stack's parts, the frame's input and what each group leaves for the next.
pub(crate) struct Frame<'a> {
    parts: Parts<'a>,
    obs: &'a SensorInput,
    /// Flight time of the frame, s (the hooks' schedule).
    t_s: f32,
    /// The mode the previous frame ended in.
    prev_mode: Mode,
    /// The pilot's weights await a reload (an upset found by an earlier frame's scrub): it flies
    /// nothing this frame.
    weights_upset: bool,
    /// The pilot's perception, when it ran and succeeded: its detector's scores (`None` without
    /// a detector).
    perceived: Option<Option<AnomalyScores>>,
    pub(crate) products: Products,
}

impl<'a> Frame<'a> {
    pub(crate) fn new(
        parts: Parts<'a>,
        obs: &'a SensorInput,
        t_s: f32,
        prev_mode: Mode,
        weights_upset: bool,
    ) -> Self {
        Frame {
            parts,
            obs,
            t_s,
            prev_mode,
            weights_upset,
            perceived: None,
            products: Products::default(),
        }
    }
}

/// Spins for `d` of wall time: the slow-perception hook's stand-in for a heavy network.
fn burn(d: Duration) {
    let start = Instant::now();
    while start.elapsed() < d {
        std::hint::spin_loop();
    }
}

impl GroupWork for Frame<'_> {
    fn perception(&mut self, _tick: u32, _events: &mut EventLog) {
        let p = &mut self.parts;
        if let Some(slow) = p.hooks.slow_perception {
            if FaultHooks::hit(&[slow.interval_s], self.t_s) {
                burn(Duration::from_micros(u64::from(slow.burn_us)));
            }
        }
        let nav_out = p.nav.step(&self.obs.frame);
        let est = nav_out.estimate;
        self.products.nav = est;
        self.products.scores = match &mut *p.scores {
            ScoreSource::Health(h) => Some(h.score(self.obs, &nav_out)),
            ScoreSource::Fused { monitors, .. } => Some(AnomalyScores {
                overall: 0.0,
                channel: monitors.score(self.obs, &est),
            }),
            _ => None,
        };
        if self.obs.lidar_fresh {
            *p.obstacles = if self.obs.lidar.valid {
                obstacles_from_points(&self.obs.lidar.points)
            } else {
                Vec::new()
            };
        }
        if !self.weights_upset {
            self.perceived = p
                .pilot
                .as_mut()
                .and_then(|pilot| pilot.perceive(self.obs, &est).ok());
        }
    }

    fn gnc(&mut self, _tick: u32, inputs: &mut CycleInputs, _events: &mut EventLog) {
        let p = &mut self.parts;
        let est = self.products.nav;
        if self.prev_mode != Mode::SafeHold {
            // π_safe holds the attitude it finds on the first cycle it may be flown.
            p.safe.reset();
        }
        let safe_cmd = p.safe.step(&est);
        let mut mpc_result = p.mpc.step_nav(&est, p.obstacles);
        if FaultHooks::hit(&p.hooks.mpc_failure_s, self.t_s) {
            mpc_result = Err(MpcError::OutOfTime { iterations: 0 });
        }
        let (mpc_cmd, mpc_status) = to_icd(&mpc_result);
        // The MPC methods fly the MPC as π_θ. An infeasible horizon means an obstacle's keep-out
        // row is already violated (seen late, or drifting in): the controller brakes (velocity
        // nulling, attitude held) until a plan exists again. Any other failed solve means no
        // policy action this cycle.
        let brake_cmd = p.brake.step(&est);
        let scores = &mut self.products.scores;
        let unavailable = (ActuatorCommand::ZERO, InferenceStatus::Unavailable as u8);
        let (mut policy, mut policy_status) = if self.weights_upset {
            // Upset weights fly nothing: the core sees inference unavailable (InferenceFault).
            unavailable
        } else if let Some(pilot) = p.pilot.as_mut() {
            match self.perceived.take() {
                Some(vae) => match pilot.act() {
                    Ok(action) => {
                        match (&*p.scores, scores.as_mut(), vae) {
                            (ScoreSource::Vae { .. }, _, _) => *scores = vae,
                            (ScoreSource::Fused { .. }, Some(s), Some(v)) => s.overall = v.overall,
                            _ => {}
                        }
                        (action, InferenceStatus::Ok as u8)
                    }
                    Err(_) => unavailable,
                },
                None => unavailable,
            }
        } else if mpc_status == MpcStatus::Solved as u8 {
            p.brake.reset();
            (mpc_cmd, InferenceStatus::Ok as u8)
        } else if mpc_status == MpcStatus::Infeasible as u8 {
            (brake_cmd, InferenceStatus::Ok as u8)
        } else {
            unavailable
        };
        if FaultHooks::hit(&p.hooks.overrun_s, self.t_s) {
            policy_status = InferenceStatus::Overrun as u8;
            policy = ActuatorCommand::ZERO;
        }
        // A failed decision gives no VAE sample: the latch then skips the cycle rather than
        // counting a made-up clean score.
        // The fused detector's monitors score every cycle; without a decision its overall score
        // stays 0, which decides nothing: its calibration must decide on the channels
        // (`load_calibration` refuses any other rule for it).
        let (to_latch, scores_fresh) = match &*p.scores {
            s if !s.armed() => (AnomalyScores::default(), true),
            ScoreSource::Vae { .. } => (scores.unwrap_or_default(), scores.is_some()),
            _ => (scores.unwrap_or_default(), true),
        };
        inputs.nav = est;
        inputs.scores = to_latch;
        inputs.scores_fresh = scores_fresh;
        inputs.controllers = ControllerOutputs {
            policy,
            policy_status,
            safe: safe_cmd,
            mpc: mpc_cmd,
            mpc_status,
        };
        self.products.mpc_status = mpc_status;
    }

    fn housekeeping(&mut self, _tick: u32, _events: &mut EventLog) {
        let p = &mut self.parts;
        if let (Some(ws), Some(pilot)) = (p.scrub.as_mut(), p.pilot.as_mut()) {
            self.products.scrub = ws.tick(p.method, pilot);
        }
    }
}
