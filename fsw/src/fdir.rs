//! Fault detection, isolation and recovery: the whole per-cycle decision as one pure function.
//!
//! [`fdir_step`] composes, in this order: input validation ([`crate::ports`]), the fault latch
//! ([`crate::latch`]), the mode manager ([`crate::modes`]), controller selection and the actuator
//! guard ([`crate::guard`]). Given the same configuration, state, cycle and inputs it returns the
//! same decision, bit for bit (FSW-002); the stateful [`crate::executive::FlightCore`] only stores
//! its results, throttles its events and times it.

use heapless::Vec;

use crate::events::{EventKind, Port, Rejection};
use crate::guard::{guard, GuardReport};
use crate::icd::{ActuatorCommand, CommandSource, CycleInputs, CycleOutputs};
use crate::latch::{FaultLatch, LatchConfig, LatchEvent, LATCH_WORDS};
use crate::modes::{self, GroundCommand, Mode, ModeConfig, ModeInputs, ModeState};
use crate::ports::{validate, ValidInputs, MAX_REJECTIONS};

/// Most events one cycle can raise: every port rejected, a latch event, a mode change, a rejected
/// ground command, a sanitized command, a throttle reset.
pub const MAX_CYCLE_EVENTS: usize = MAX_REJECTIONS + 5;

/// The core's configuration: the latch's calibration and debounce, and the mode timing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoreConfig {
    /// Fault latch (τ, N-of-M, K).
    pub latch: LatchConfig,
    /// Mode manager timing.
    pub modes: ModeConfig,
}

/// Words of [`CoreConfig::to_words`].
pub const CONFIG_WORDS: usize = LATCH_WORDS + 4;

impl CoreConfig {
    /// The configuration as the words it occupies in memory: the latch's, then the modes'
    /// (the input of [`crate::integrity::config_crc`]).
    pub fn to_words(&self) -> [u32; CONFIG_WORDS] {
        let mut w = [0; CONFIG_WORDS];
        w[..LATCH_WORDS].copy_from_slice(&self.latch.to_words());
        w[LATCH_WORDS..].copy_from_slice(&self.modes.to_words());
        w
    }

    /// Decodes [`Self::to_words`] without validation (fault injection: what an upset leaves).
    pub(crate) fn from_words(w: &[u32; CONFIG_WORDS]) -> Self {
        let mut latch = [0; LATCH_WORDS];
        latch.copy_from_slice(&w[..LATCH_WORDS]);
        let mut modes = [0; 4];
        modes.copy_from_slice(&w[LATCH_WORDS..]);
        CoreConfig {
            latch: LatchConfig::from_words(&latch),
            modes: ModeConfig::from_words(&modes),
        }
    }
}

impl Default for CoreConfig {
    fn default() -> Self {
        CoreConfig {
            latch: LatchConfig::default_unit(),
            modes: ModeConfig::DEFAULT,
        }
    }
}

/// Everything the decision carries from one cycle to the next.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FdirState {
    /// The fault latch.
    pub latch: FaultLatch,
    /// The mode manager.
    pub mode: ModeState,
}

impl FdirState {
    /// Power-on state at `cycle`.
    pub const fn boot(cycle: u32) -> Self {
        FdirState {
            latch: FaultLatch::new(),
            mode: ModeState::boot(cycle),
        }
    }
}

/// One cycle's decision.
#[derive(Debug, Clone, PartialEq)]
pub struct FdirDecision {
    /// State for the next cycle.
    pub state: FdirState,
    /// What leaves the core.
    pub outputs: CycleOutputs,
    /// What the guard did to the selected command.
    pub guard: GuardReport,
    /// Events of this cycle, before throttling.
    pub events: Vec<EventKind, MAX_CYCLE_EVENTS>,
    /// Ground asked for the event throttles to be reset.
    pub clear_throttles: bool,
}

/// The command each mode flies, before the guard.
fn select(mode: Mode, v: &ValidInputs) -> (CommandSource, ActuatorCommand) {
    match mode {
        Mode::Boot | Mode::Passive => (CommandSource::Zero, ActuatorCommand::ZERO),
        // The table only holds Nominal while inference is Ok (InferenceFault leaves it).
        Mode::Nominal => (CommandSource::Policy, v.policy),
        Mode::SafeHold => (CommandSource::Safe, v.safe),
        // Entered by ground force on a cycle whose solve failed: hold station until it leaves.
        Mode::MpcFallback if !v.mpc.is_usable() => (CommandSource::Safe, v.safe),
        Mode::MpcFallback => (CommandSource::Mpc, v.mpc_command),
    }
}

/// The per-cycle decision: a pure function of (configuration, state, cycle, inputs) (FSW-002).
pub fn fdir_step(
    cfg: &CoreConfig,
    state: &FdirState,
    cycle: u32,
    raw: &CycleInputs,
) -> FdirDecision {
    let mut events: Vec<EventKind, MAX_CYCLE_EVENTS> = Vec::new();
    // Invariant: MAX_CYCLE_EVENTS counts every push below, so no push can fail.
    let mut raise = |e| {
        let _ = events.push(e);
    };

    let (v, rejections) = validate(raw);
    for (port, reason) in rejections {
        raise(EventKind::InputRejected { port, reason });
    }

    let mut latch = state.latch;
    if let Some(scores) = v.scores {
        let (next, ev) = latch.step(&cfg.latch, cycle, &scores);
        latch = next;
        match ev {
            Some(LatchEvent::Latched {
                onset_cycle,
                channel,
                score,
            }) => raise(EventKind::FaultLatched {
                onset_cycle,
                channel,
                score,
            }),
            Some(LatchEvent::Cleared { latched_for }) => {
                raise(EventKind::FaultCleared { latched_for })
            }
            None => {}
        }
    }

    let mode_inputs = ModeInputs {
        ground: v.ground,
        latched: latch.is_latched(),
        clean_for_k: latch.clean_for_k(&cfg.latch),
        latched_since: if latch.is_latched() {
            latch.latch_cycle
        } else {
            None
        },
        inference: v.inference,
        mpc: v.mpc,
    };
    let md = modes::step(&cfg.modes, &state.mode, cycle, &mode_inputs);
    if let Some(t) = md.transition {
        raise(EventKind::ModeChanged(t));
    }
    if let Some(g) = md.rejected_ground {
        raise(EventKind::InputRejected {
            port: Port::Ground,
            reason: Rejection::NotHonoured(g),
        });
    }
    let clear_throttles = v.ground == Some(GroundCommand::ClearThrottles);
    if clear_throttles {
        raise(EventKind::ThrottlesCleared);
    }

    let (source, selected) = select(md.state.mode, &v);
    let (command, report) = guard(&selected);
    if report.sanitized() {
        raise(EventKind::CommandSanitized {
            non_finite: report.non_finite,
            clamped: report.clamped,
        });
    }
    let source = if report.non_finite {
        CommandSource::Zero
    } else {
        source
    };

    FdirDecision {
        state: FdirState {
            latch,
            mode: md.state,
        },
        outputs: CycleOutputs {
            cycle,
            mode: md.state.mode as u8,
            source: source as u8,
            command,
            fault_latched: latch.is_latched(),
            mode_changed: md.transition.is_some(),
        },
        guard: report,
        events,
        clear_throttles,
    }
}
