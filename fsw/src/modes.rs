//! Mode manager: the five modes, the one transition table, and the pure step function.
//!
//! PX4's failsafe pattern: [`step`] is a pure function of (cycle, state, inputs) with no hidden
//! state, so it can be property-tested and simulated in isolation. Requirements: FSW-020..FSW-029.
//!
//! The table [`TRANSITIONS`] is the whole of the mode logic's structure: `step` derives the set of
//! active [`Trigger`]s from its inputs, then fires the first row (in table order, which is priority
//! order) whose `from` is the current mode and whose trigger is active. No edge exists outside the
//! table. `docs/modes.md` shows the same table; `tests` check the two agree.

use crate::icd::{InferenceStatus, MpcStatus, UnknownCode};

/// Operating modes (SPEC §5).
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Mode {
    /// Start-up: thrusters off until the boot wait has passed.
    Boot = 0,
    /// The learned policy π_θ flies.
    Nominal = 1,
    /// The failsafe π_safe holds station (zero translational thrust, hold attitude).
    SafeHold = 2,
    /// The classical MPC flies on the navigation estimate.
    MpcFallback = 3,
    /// Thrusters inhibited by ground; left only by ground command.
    Passive = 4,
}

impl Mode {
    /// Every mode, in code order.
    pub const ALL: [Mode; 5] = [
        Mode::Boot,
        Mode::Nominal,
        Mode::SafeHold,
        Mode::MpcFallback,
        Mode::Passive,
    ];

    /// Name as written in telemetry, logs and docs.
    pub const fn name(self) -> &'static str {
        match self {
            Mode::Boot => "Boot",
            Mode::Nominal => "Nominal",
            Mode::SafeHold => "SafeHold",
            Mode::MpcFallback => "MpcFallback",
            Mode::Passive => "Passive",
        }
    }
}

impl TryFrom<u8> for Mode {
    type Error = UnknownCode;
    fn try_from(code: u8) -> Result<Self, UnknownCode> {
        Mode::ALL
            .iter()
            .copied()
            .find(|m| *m as u8 == code)
            .ok_or(UnknownCode(code))
    }
}

/// A decoded, valid ground command (see [`crate::icd::opcode`] for the wire form).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum GroundCommand {
    /// Inhibit thrusters (→ Passive from any mode).
    Inhibit,
    /// Leave Passive (→ SafeHold).
    Resume,
    /// Force a mode other than Boot and Passive, subject to the target's guard.
    ForceMode(Mode),
    /// Reset event throttles; no effect on the mode.
    ClearThrottles,
}

/// Conditions that can move the mode. Each is derived by [`step`] from its inputs; see
/// [`Trigger::description`] for the exact condition.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Trigger {
    /// Ground commanded Inhibit (or forced Passive).
    GroundInhibit = 0,
    /// Ground commanded Resume.
    GroundResume = 1,
    /// Ground forced Nominal and the recovery guard holds.
    ForceNominal = 2,
    /// Ground forced SafeHold.
    ForceSafeHold = 3,
    /// Ground forced MpcFallback.
    ForceMpc = 4,
    /// The boot wait is over and Nominal's guard holds.
    BootComplete = 5,
    /// The boot wait is over and Nominal's guard does not hold.
    BootDegraded = 6,
    /// The fault latch is set.
    FaultLatched = 7,
    /// The policy's inference overran or is unavailable this cycle.
    InferenceFault = 8,
    /// SafeHold has lasted its dwell, the anomaly (or the inference fault) has lasted the
    /// escalation limit, the lockout after an MPC failure is over, and this cycle's MPC solved.
    Escalate = 9,
    /// This cycle's MPC solve is not usable.
    MpcFailed = 10,
    /// The mode's dwell has passed and Nominal's guard holds.
    Recovered = 11,
}

impl Trigger {
    /// Number of triggers.
    pub const COUNT: usize = 12;

    /// Exact condition, as documented in `docs/modes.md`.
    pub const fn description(self) -> &'static str {
        match self {
            Trigger::GroundInhibit => "ground Inhibit, or ForceMode(Passive)",
            Trigger::GroundResume => "ground Resume",
            Trigger::ForceNominal => "ground ForceMode(Nominal) and nominal guard",
            Trigger::ForceSafeHold => "ground ForceMode(SafeHold)",
            Trigger::ForceMpc => "ground ForceMode(MpcFallback)",
            Trigger::BootComplete => "boot wait over and nominal guard",
            Trigger::BootDegraded => "boot wait over and not nominal guard",
            Trigger::FaultLatched => "fault latch set",
            Trigger::InferenceFault => "policy inference overrun or unavailable",
            Trigger::Escalate => {
                "dwell over, latched (or inference faulted) >= escalation limit, no MPC lockout, MPC solved"
            }
            Trigger::MpcFailed => "MPC infeasible, out of time, numerical error or not run",
            Trigger::Recovered => "dwell over and nominal guard",
        }
    }

    const fn bit(self) -> u16 {
        1 << (self as u8)
    }
}

/// One row of the transition table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TransitionRule {
    /// Mode the row applies in.
    pub from: Mode,
    /// Condition that fires it.
    pub trigger: Trigger,
    /// Mode it leads to.
    pub to: Mode,
}

const fn rule(from: Mode, trigger: Trigger, to: Mode) -> TransitionRule {
    TransitionRule { from, trigger, to }
}

use Mode::{Boot, MpcFallback, Nominal, Passive, SafeHold};
use Trigger::*;

/// The transition table, in priority order. Nominal's guard ("nominal guard" below) is: the latch
/// is clear, the last K detector samples were clean, and the policy's inference is Ok.
pub const TRANSITIONS: [TransitionRule; 23] = [
    // Ground inhibit wins in every mode: the crew can always safe the thrusters.
    rule(Boot, GroundInhibit, Passive),
    rule(Nominal, GroundInhibit, Passive),
    rule(SafeHold, GroundInhibit, Passive),
    rule(MpcFallback, GroundInhibit, Passive),
    // Passive is left only by ground command.
    rule(Passive, GroundResume, SafeHold),
    rule(Passive, ForceSafeHold, SafeHold),
    rule(Passive, ForceMpc, MpcFallback),
    rule(Passive, ForceNominal, Nominal),
    // Ground may force any mode elsewhere; forcing Nominal still needs its guard.
    rule(Boot, ForceSafeHold, SafeHold),
    rule(Nominal, ForceSafeHold, SafeHold),
    rule(Nominal, ForceMpc, MpcFallback),
    rule(SafeHold, ForceNominal, Nominal),
    rule(SafeHold, ForceMpc, MpcFallback),
    rule(MpcFallback, ForceNominal, Nominal),
    rule(MpcFallback, ForceSafeHold, SafeHold),
    // Autonomous fault handling.
    rule(Boot, BootComplete, Nominal),
    rule(Boot, BootDegraded, SafeHold),
    rule(Nominal, FaultLatched, SafeHold),
    rule(Nominal, InferenceFault, SafeHold),
    rule(SafeHold, Recovered, Nominal),
    rule(SafeHold, Escalate, MpcFallback),
    // Recovery outranks an MPC failure: once recovered, Nominal does not need the MPC.
    rule(MpcFallback, Recovered, Nominal),
    rule(MpcFallback, MpcFailed, SafeHold),
];

/// The table the mode step reads: [`TRANSITIONS`] as program data, so that the housekeeping scrub
/// checks the very bytes the step decides by (FSW-091).
pub static MODE_TABLE: [TransitionRule; TRANSITIONS.len()] = TRANSITIONS;

/// Timing of the mode logic, in GNC cycles (20 per second).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModeConfig {
    /// Cycles spent in Boot before leaving it.
    pub boot_cycles: u32,
    /// Minimum dwell in SafeHold and MpcFallback before an autonomous exit.
    pub min_dwell_cycles: u32,
    /// Cycles the latch (or an inference fault) must persist before SafeHold escalates to MPC.
    pub escalate_after_cycles: u32,
    /// Cycles after an MPC failure during which SafeHold does not escalate again.
    pub mpc_lockout_cycles: u32,
}

impl ModeConfig {
    /// Defaults (ours): 1 s boot, 1 s dwell, 1 s to escalation, 10 s lockout after an MPC failure.
    ///
    /// Escalation waits one dwell, not longer: π_safe cuts the thrust and the vehicle coasts at
    /// what it was flying, so every second in SafeHold near debris is a second closer to it. With
    /// 5 s, 13 of `ta-ppo`'s 22 collisions in 100 SIL episodes (seeds 600000–600099) happened in
    /// SafeHold, a median 3 s after entering it; with 1 s and the MPC's soft keep-out rows (which
    /// answer even where the vehicle is already too close) it collided 11 times, 2 in SafeHold
    /// (docs/modes.md "Escalation after one dwell").
    pub const DEFAULT: ModeConfig = ModeConfig {
        boot_cycles: 20,
        min_dwell_cycles: 20,
        escalate_after_cycles: 20,
        mpc_lockout_cycles: 200,
    };
}

impl ModeConfig {
    /// The configuration as the words it occupies in memory (boot, dwell, escalation, lockout).
    pub const fn to_words(&self) -> [u32; 4] {
        [
            self.boot_cycles,
            self.min_dwell_cycles,
            self.escalate_after_cycles,
            self.mpc_lockout_cycles,
        ]
    }

    /// Decodes [`Self::to_words`] (every value is valid).
    pub const fn from_words(w: &[u32; 4]) -> Self {
        ModeConfig {
            boot_cycles: w[0],
            min_dwell_cycles: w[1],
            escalate_after_cycles: w[2],
            mpc_lockout_cycles: w[3],
        }
    }
}

impl Default for ModeConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// What the mode manager reads each cycle. Everything here was validated on entry to the core.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModeInputs {
    /// This cycle's decoded ground command.
    pub ground: Option<GroundCommand>,
    /// The fault latch is set (after this cycle's update).
    pub latched: bool,
    /// The latch has seen at least K consecutive clean samples and is clear.
    pub clean_for_k: bool,
    /// Cycle the current latch set, if it is set.
    pub latched_since: Option<u32>,
    /// The policy's inference status this cycle.
    pub inference: InferenceStatus,
    /// This cycle's MPC status.
    pub mpc: MpcStatus,
}

/// The mode manager's state: everything [`step`] needs from the past.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModeState {
    /// The current mode.
    pub mode: Mode,
    /// Cycle the current mode was entered.
    pub entered_cycle: u32,
    /// Consecutive cycles with an inference fault, saturating.
    pub inference_fault_run: u32,
    /// Cycle of the last MPC failure in MpcFallback, if any.
    pub last_mpc_failure: Option<u32>,
}

impl ModeState {
    /// The state at power-on, entered at `cycle`.
    pub const fn boot(cycle: u32) -> Self {
        ModeState {
            mode: Mode::Boot,
            entered_cycle: cycle,
            inference_fault_run: 0,
            last_mpc_failure: None,
        }
    }

    /// Cycles spent in the current mode at `cycle` (wraps correctly across the u32 counter).
    pub const fn dwell(&self, cycle: u32) -> u32 {
        cycle.wrapping_sub(self.entered_cycle)
    }
}

/// A mode change, as the event log records it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Transition {
    /// Mode before.
    pub from: Mode,
    /// Mode after.
    pub to: Mode,
    /// The trigger of the row that fired.
    pub trigger: Trigger,
}

/// The result of one [`step`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModeDecision {
    /// State after this cycle.
    pub state: ModeState,
    /// The transition that fired, if any.
    pub transition: Option<Transition>,
    /// A ground command that could not be honoured (guard not met, or meaningless in this mode).
    pub rejected_ground: Option<GroundCommand>,
}

/// The set of triggers active this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TriggerSet(u16);

impl TriggerSet {
    /// Whether `t` is active.
    pub const fn contains(self, t: Trigger) -> bool {
        self.0 & t.bit() != 0
    }

    fn set(&mut self, t: Trigger, on: bool) {
        if on {
            self.0 |= t.bit();
        }
    }
}

/// Derives the active triggers from the state and inputs (the guards of the table's rows).
pub fn triggers(
    cfg: &ModeConfig,
    state: &ModeState,
    cycle: u32,
    inputs: &ModeInputs,
) -> TriggerSet {
    let inference_ok = inputs.inference == InferenceStatus::Ok;
    let nominal_guard = !inputs.latched && inputs.clean_for_k && inference_ok;
    let dwell = state.dwell(cycle);
    let dwell_over = dwell >= cfg.min_dwell_cycles;
    let boot_over = dwell >= cfg.boot_cycles;

    let latched_long = match inputs.latched_since {
        Some(since) if inputs.latched => cycle.wrapping_sub(since) >= cfg.escalate_after_cycles,
        _ => false,
    };
    let inference_fault_run = next_inference_fault_run(state, inputs);
    let inference_long = inference_fault_run >= cfg.escalate_after_cycles;
    let locked_out = match state.last_mpc_failure {
        Some(at) => cycle.wrapping_sub(at) < cfg.mpc_lockout_cycles,
        None => false,
    };

    let mut t = TriggerSet::default();
    let g = inputs.ground;
    t.set(
        GroundInhibit,
        matches!(
            g,
            Some(GroundCommand::Inhibit) | Some(GroundCommand::ForceMode(Mode::Passive))
        ),
    );
    t.set(GroundResume, g == Some(GroundCommand::Resume));
    t.set(
        ForceNominal,
        g == Some(GroundCommand::ForceMode(Mode::Nominal)) && nominal_guard,
    );
    t.set(
        ForceSafeHold,
        g == Some(GroundCommand::ForceMode(Mode::SafeHold)),
    );
    t.set(
        ForceMpc,
        g == Some(GroundCommand::ForceMode(Mode::MpcFallback)),
    );
    t.set(BootComplete, boot_over && nominal_guard);
    t.set(BootDegraded, boot_over && !nominal_guard);
    t.set(FaultLatched, inputs.latched);
    t.set(InferenceFault, !inference_ok);
    t.set(
        Escalate,
        dwell_over && (latched_long || inference_long) && !locked_out && inputs.mpc.is_usable(),
    );
    t.set(MpcFailed, !inputs.mpc.is_usable());
    t.set(Recovered, dwell_over && nominal_guard);
    t
}

fn next_inference_fault_run(state: &ModeState, inputs: &ModeInputs) -> u32 {
    if inputs.inference == InferenceStatus::Ok {
        0
    } else {
        state.inference_fault_run.saturating_add(1)
    }
}

/// One cycle of the mode manager: a pure function of (cycle, state, inputs) (FSW-020).
pub fn step(cfg: &ModeConfig, state: &ModeState, cycle: u32, inputs: &ModeInputs) -> ModeDecision {
    let active = triggers(cfg, state, cycle, inputs);
    // Read through black_box: the compiler may not fold the table into code, so the step reads
    // the memory the scrub checks.
    let fired = core::hint::black_box(&MODE_TABLE)
        .iter()
        .find(|r| r.from == state.mode && active.contains(r.trigger));

    let mut next = *state;
    next.inference_fault_run = next_inference_fault_run(state, inputs);
    let transition = fired.map(|r| Transition {
        from: r.from,
        to: r.to,
        trigger: r.trigger,
    });
    if let Some(tr) = transition {
        next.mode = tr.to;
        next.entered_cycle = cycle;
        if tr.trigger == MpcFailed {
            next.last_mpc_failure = Some(cycle);
        }
    }

    ModeDecision {
        state: next,
        transition,
        rejected_ground: rejected_ground(inputs.ground, state.mode, next.mode),
    }
}

/// A mode-changing ground command is rejected when the mode it asks for was not reached.
/// Asking for the mode already held is honoured (a no-op); Resume outside Passive is not.
fn rejected_ground(g: Option<GroundCommand>, before: Mode, after: Mode) -> Option<GroundCommand> {
    let honoured = match g? {
        GroundCommand::ClearThrottles => true,
        GroundCommand::Resume => before == Mode::Passive && after == Mode::SafeHold,
        GroundCommand::Inhibit => after == Mode::Passive,
        GroundCommand::ForceMode(m) => after == m,
    };
    if honoured {
        None
    } else {
        g
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quiet() -> ModeInputs {
        ModeInputs {
            ground: None,
            latched: false,
            clean_for_k: true,
            latched_since: None,
            inference: InferenceStatus::Ok,
            mpc: MpcStatus::Solved,
        }
    }

    /// FSW-021: every (from, trigger) pair appears at most once, so priority is unambiguous.
    #[test]
    fn fsw_021_table_rows_are_unique() {
        let rows = &TRANSITIONS;
        for (i, a) in rows.iter().enumerate() {
            for b in rows.iter().skip(i + 1) {
                assert!(
                    !(a.from == b.from && a.trigger == b.trigger),
                    "duplicate row {a:?}"
                );
            }
            assert_ne!(a.from, a.to, "self-loop {a:?}");
        }
    }

    /// FSW-022: Boot waits its cycles, then goes to Nominal when healthy.
    #[test]
    fn fsw_022_boot_then_nominal() {
        let cfg = ModeConfig::DEFAULT;
        let mut s = ModeState::boot(0);
        for c in 0..cfg.boot_cycles {
            let d = step(&cfg, &s, c, &quiet());
            assert_eq!(d.state.mode, Mode::Boot, "left Boot at cycle {c}");
            s = d.state;
        }
        let d = step(&cfg, &s, cfg.boot_cycles, &quiet());
        assert_eq!(d.state.mode, Mode::Nominal);
        assert_eq!(d.transition.map(|t| t.trigger), Some(BootComplete));
    }

    /// FSW-027: forcing Nominal while latched is refused and reported.
    #[test]
    fn fsw_027_force_nominal_needs_guard() {
        let cfg = ModeConfig::DEFAULT;
        let s = ModeState {
            mode: Mode::SafeHold,
            entered_cycle: 0,
            inference_fault_run: 0,
            last_mpc_failure: None,
        };
        let mut i = quiet();
        i.latched = true;
        i.clean_for_k = false;
        i.latched_since = Some(0);
        i.ground = Some(GroundCommand::ForceMode(Mode::Nominal));
        let d = step(&cfg, &s, 500, &i);
        assert_ne!(d.state.mode, Mode::Nominal);
        assert_eq!(d.rejected_ground, i.ground);
    }

    /// FSW-025: a long latch escalates SafeHold to MpcFallback; an MPC failure returns to SafeHold
    /// and locks escalation out for the configured time.
    #[test]
    fn fsw_025_escalation_and_lockout() {
        let cfg = ModeConfig::DEFAULT;
        let mut s = ModeState {
            mode: Mode::SafeHold,
            entered_cycle: 0,
            inference_fault_run: 0,
            last_mpc_failure: None,
        };
        let mut i = quiet();
        i.latched = true;
        i.clean_for_k = false;
        i.latched_since = Some(0);
        let at = cfg.escalate_after_cycles;
        assert_eq!(step(&cfg, &s, at - 1, &i).state.mode, Mode::SafeHold);
        let d = step(&cfg, &s, at, &i);
        assert_eq!(d.state.mode, Mode::MpcFallback);
        s = d.state;
        i.mpc = MpcStatus::Infeasible;
        let d = step(&cfg, &s, at + 1, &i);
        assert_eq!(d.state.mode, Mode::SafeHold);
        assert_eq!(d.state.last_mpc_failure, Some(at + 1));
        s = d.state;
        i.mpc = MpcStatus::Solved;
        let retry = at + 1 + cfg.mpc_lockout_cycles;
        assert_eq!(step(&cfg, &s, retry - 1, &i).state.mode, Mode::SafeHold);
        assert_eq!(step(&cfg, &s, retry, &i).state.mode, Mode::MpcFallback);
    }

    #[test]
    fn mode_codes_round_trip() {
        for m in Mode::ALL {
            assert_eq!(Mode::try_from(m as u8), Ok(m));
        }
        assert_eq!(Mode::try_from(5), Err(UnknownCode(5)));
    }
}
