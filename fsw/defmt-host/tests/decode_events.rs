//! FSW-063: every event the flight core raises is logged through defmt and decodes, against this
//! binary's own ELF, to the text, level and timestamp it was logged with.
//!
//! One test only: the capture buffer is process-wide, and a second logging test running on another
//! harness thread would interleave its frames with these.

use std::cell::Cell;

use aeronav_defmt_host as host;
use defmt_decoder::{DecodeError, Table};
use fsw::events::{Event, EventKind, Rejection};
use fsw::icd::{
    opcode, ActuatorCommand, Channel, CycleInputs, GroundCommandWire, InferenceStatus, MpcStatus,
    MAJOR_FRAME_US,
};
use fsw::integrity::Region;
use fsw::rate_groups::{rate_group, Clock, GroupId};
use fsw::{CoreConfig, FlightCore};

/// A flight clock that moves only when read, by `step` µs per read: the scheduler reads it before
/// and after each group, so a group's measured execution time is exactly `step`.
struct JumpClock {
    now: Cell<u64>,
    step: Cell<u64>,
}

impl Clock for JumpClock {
    fn now_us(&self) -> u64 {
        let t = self.now.get();
        self.now.set(t + self.step.get());
        t
    }
}

const QUIET_STEP_US: u64 = 10;
/// Cycle whose policy command is out of range (the guard clamps it).
const CLAMP_CYCLE: u32 = 25;
/// Cycle whose failsafe command carries a NaN.
const NAN_CYCLE: u32 = 30;
/// Cycle whose clock jumps past the GNC budget (odd and not a housekeeping tick: only GNC runs).
const SLIP_CYCLE: u32 = 35;
const SLIP_US: u64 = 30_000;
/// Cycles `FAULT_START..FAULT_END` carry a radiation anomaly.
const FAULT_START: u32 = 40;
const FAULT_END: u32 = 50;
const FAULT_SCORE: f32 = 10.0;
/// Cycle ground resets the event throttles.
const CLEAR_THROTTLES_CYCLE: u32 = 90;
/// Cycle the uplink carries an opcode that names no command.
const BAD_OPCODE_CYCLE: u32 = 95;
const BAD_OPCODE: u8 = 200;
/// Cycle ground inhibits the thrusters.
const INHIBIT_CYCLE: u32 = 100;
/// Cycle after which one bit of the configuration's shadow copy is flipped; the next housekeeping
/// tick's scrub repairs it (the flight never reads the shadow, so nothing else changes).
const UPSET_CYCLE: u32 = 75;
const SCRUB_CYCLE: u32 = 81;

fn inputs(cycle: u32) -> CycleInputs {
    let mut i = CycleInputs {
        time_us: u64::from(cycle) * u64::from(MAJOR_FRAME_US),
        scores_fresh: true,
        ..CycleInputs::default()
    };
    i.controllers.policy = ActuatorCommand::from_array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]);
    i.controllers.policy_status = InferenceStatus::Ok as u8;
    i.controllers.mpc_status = MpcStatus::Solved as u8;
    if cycle == CLAMP_CYCLE {
        i.controllers.policy.force[0] = 1.5;
    }
    if cycle == NAN_CYCLE {
        i.controllers.safe.force[1] = f32::NAN;
    }
    if (FAULT_START..FAULT_END).contains(&cycle) {
        i.scores.overall = FAULT_SCORE;
        i.scores.channel[Channel::Radiation.index()] = FAULT_SCORE;
    }
    let op = match cycle {
        CLEAR_THROTTLES_CYCLE => opcode::CLEAR_THROTTLES,
        BAD_OPCODE_CYCLE => BAD_OPCODE,
        INHIBIT_CYCLE => opcode::INHIBIT,
        _ => opcode::NONE,
    };
    i.ground = GroundCommandWire { opcode: op, arg: 0 };
    i
}

/// One decoded frame.
#[derive(Debug, PartialEq)]
struct Line {
    level: &'static str,
    timestamp: String,
    message: String,
}

fn decode(table: &Table, bytes: &[u8]) -> Vec<Line> {
    let mut stream = table.new_stream_decoder();
    stream.received(bytes);
    let mut lines = Vec::new();
    loop {
        match stream.decode() {
            Ok(frame) => lines.push(Line {
                level: frame.level().map_or("none", |l| l.as_str()),
                timestamp: frame
                    .display_timestamp()
                    .map(|t| t.to_string())
                    .unwrap_or_default(),
                message: frame.display_message().to_string(),
            }),
            Err(DecodeError::UnexpectedEof) => return lines,
            Err(DecodeError::Malformed) => {
                panic!("malformed frame after {} good ones", lines.len())
            }
        }
    }
}

/// How the host renders an event, independently of the defmt format strings: the two must agree.
fn render(ev: &Event) -> (&'static str, String) {
    let c = ev.cycle;
    match ev.kind {
        EventKind::ModeChanged(t) => (
            "info",
            format!("[{c}] mode {:?} -> {:?} on {:?}", t.from, t.to, t.trigger),
        ),
        EventKind::FaultLatched {
            onset_cycle,
            channel,
            score,
        } => (
            "warn",
            format!(
                "[{c}] fault latched: onset {onset_cycle}, channel {channel:?}, score {score:?}"
            ),
        ),
        EventKind::FaultCleared { latched_for } => (
            "info",
            format!("[{c}] fault cleared after {latched_for} cycles"),
        ),
        EventKind::CycleSlip {
            group,
            exec_us,
            budget_us,
        } => (
            "warn",
            format!("[{c}] cycle slip in {group:?}: {exec_us} us > {budget_us} us"),
        ),
        EventKind::InputRejected { port, reason } => (
            "warn",
            format!("[{c}] input rejected on {port:?}: {reason:?}"),
        ),
        EventKind::CommandSanitized {
            non_finite,
            clamped,
        } => (
            "warn",
            format!("[{c}] command sanitized: non_finite={non_finite} clamped={clamped}"),
        ),
        EventKind::ThrottlesCleared => ("info", format!("[{c}] event throttles cleared")),
        EventKind::MemoryUpset { region, repaired } => (
            "error",
            format!("[{c}] memory upset in {region:?}: repaired={repaired}"),
        ),
    }
}

/// The `{=u64:us}` timestamp of a cycle's frames: its flight time in seconds, six decimals.
fn stamp(cycle: u32) -> String {
    let us = u64::from(cycle) * u64::from(MAJOR_FRAME_US);
    format!("{}.{:06}", us / 1_000_000, us % 1_000_000)
}

/// Steps a core through the script; returns the events it raised and the frames it logged.
fn run_script(cfg: CoreConfig) -> (Vec<Event>, Vec<u8>) {
    let clock = JumpClock {
        now: Cell::new(0),
        step: Cell::new(QUIET_STEP_US),
    };
    let mut core = FlightCore::new(cfg);
    for cycle in 0..=INHIBIT_CYCLE {
        let i = inputs(cycle);
        host::set_time_us(i.time_us);
        clock.step.set(if cycle == SLIP_CYCLE {
            SLIP_US
        } else {
            QUIET_STEP_US
        });
        core.step(&clock, &i, &mut ());
        if cycle == UPSET_CYCLE {
            assert!(core.inject_upset(Region::ConfigShadow, 0, 17));
        }
    }
    let ring: Vec<Event> = core.events().iter().copied().collect();
    // The ring is large enough to hold the whole script, so it is the complete record.
    assert_eq!(core.events().total() as usize, ring.len());
    (ring, host::take_encoded())
}

#[test]
fn fsw_063_events_logged_through_defmt_decode_from_own_elf() {
    let cfg = CoreConfig::default();
    let (n, _) = cfg.latch.n_of_m();
    let k = cfg.latch.k_clear();
    let boot = cfg.modes.boot_cycles;
    let gnc_budget = rate_group(GroupId::Gnc).budget_us;
    let perception_budget = rate_group(GroupId::Perception).budget_us;
    // The script's expectations below hold for these settings (the defaults).
    assert!(
        k <= boot + 1 && boot < NAN_CYCLE,
        "boot must complete before the script starts"
    );
    assert!(SLIP_US > u64::from(gnc_budget.max(perception_budget)));
    assert!(FAULT_END - FAULT_START >= u32::from(n));
    let latch_at = FAULT_START + u32::from(n) - 1;
    let clear_at = FAULT_END + k - 1;
    // The latch outlasts the escalation: SafeHold hands over to the MPC, which flies until the
    // latch has cleared and its own dwell is spent.
    let escalate_at = latch_at
        + cfg
            .modes
            .escalate_after_cycles
            .max(cfg.modes.min_dwell_cycles);
    let recovered_at = clear_at.max(escalate_at + cfg.modes.min_dwell_cycles);
    assert!(escalate_at < clear_at && recovered_at > clear_at && recovered_at < INHIBIT_CYCLE);
    assert!(recovered_at < CLEAR_THROTTLES_CYCLE);
    let housekeeping = rate_group(GroupId::Housekeeping);
    assert!(clear_at < UPSET_CYCLE && SCRUB_CYCLE < recovered_at);
    assert!((UPSET_CYCLE + 1..SCRUB_CYCLE).all(|c| !housekeeping.is_due(c)));
    assert!(housekeeping.is_due(SCRUB_CYCLE));

    let (ring, encoded) = run_script(cfg);
    // Simulated time and a pure core: the log itself is bit-identical from run to run, except that
    // the encoder opens the stream (not each frame) with one separator byte, as after a reset.
    let (ring_again, encoded_again) = run_script(cfg);
    assert_eq!(encoded.first(), Some(&0));
    assert_eq!(ring_again, ring);
    assert_eq!(encoded_again[..], encoded[1..]);

    let elf =
        std::fs::read(std::env::current_exe().expect("test binary path")).expect("read own ELF");
    let table = Table::parse(&elf)
        .expect("parse .defmt")
        .expect("no .defmt section: linked without build.rs's script?");
    let lines = decode(&table, &encoded);
    assert!(
        !lines.is_empty(),
        "no frames captured: was fsw built with DEFMT_LOG=info (see .cargo/config.toml)?"
    );
    assert_eq!(host::nested_dropped(), 0);

    // The script, as an operator reading the log would see it.
    let s = |c: u32, level: &'static str, m: String| Line {
        level,
        timestamp: stamp(c),
        message: format!("[{c}] {m}"),
    };
    let expected = vec![
        s(boot, "info", "mode Boot -> Nominal on BootComplete".into()),
        s(
            CLAMP_CYCLE,
            "warn",
            "command sanitized: non_finite=false clamped=true".into(),
        ),
        s(
            NAN_CYCLE,
            "warn",
            "input rejected on Safe: NonFinite".into(),
        ),
        // Every clock reading of the slip cycle jumps, so both 20 Hz groups slip; the late
        // perception makes that cycle's decision an overrun (FSW-016), and SafeHold holds from
        // there through the latch.
        s(
            SLIP_CYCLE,
            "warn",
            format!("cycle slip in Perception: {SLIP_US} us > {perception_budget} us"),
        ),
        s(
            SLIP_CYCLE,
            "warn",
            format!("cycle slip in Gnc: {SLIP_US} us > {gnc_budget} us"),
        ),
        s(
            SLIP_CYCLE,
            "info",
            "mode Nominal -> SafeHold on InferenceFault".into(),
        ),
        s(
            latch_at,
            "warn",
            format!("fault latched: onset {FAULT_START}, channel Some(Radiation), score 10.0"),
        ),
        s(
            escalate_at,
            "info",
            "mode SafeHold -> MpcFallback on Escalate".into(),
        ),
        s(
            clear_at,
            "info",
            format!("fault cleared after {} cycles", clear_at - latch_at),
        ),
        s(
            SCRUB_CYCLE,
            "error",
            "memory upset in ConfigShadow: repaired=true".into(),
        ),
        s(
            recovered_at,
            "info",
            "mode MpcFallback -> Nominal on Recovered".into(),
        ),
        s(
            CLEAR_THROTTLES_CYCLE,
            "info",
            "event throttles cleared".into(),
        ),
        s(
            BAD_OPCODE_CYCLE,
            "warn",
            format!("input rejected on Ground: UnknownCode(UnknownCode({BAD_OPCODE}))"),
        ),
        s(
            INHIBIT_CYCLE,
            "info",
            "mode Nominal -> Passive on GroundInhibit".into(),
        ),
    ];
    assert_eq!(lines, expected, "decoded log differs from the script");

    // Every event in the ring was logged once, in order, with its data.
    assert_eq!(lines.len(), ring.len());
    for (line, ev) in lines.iter().zip(&ring) {
        let (level, message) = render(ev);
        assert_eq!((line.level, &line.message), (level, &message));
        assert_eq!(line.timestamp, stamp(ev.cycle));
    }
    // The script raised every kind of event (and both rejection shapes), so every format string in
    // fsw::log was exercised; the exhaustive match makes a new kind fail here until it is scripted.
    let shape = |k: &EventKind| match k {
        EventKind::ModeChanged(_) => 0,
        EventKind::FaultLatched { .. } => 1,
        EventKind::FaultCleared { .. } => 2,
        EventKind::CycleSlip { .. } => 3,
        EventKind::InputRejected {
            reason: Rejection::NonFinite,
            ..
        } => 4,
        EventKind::InputRejected { .. } => 5,
        EventKind::CommandSanitized { .. } => 6,
        EventKind::ThrottlesCleared => 7,
        EventKind::MemoryUpset { .. } => 8,
    };
    let seen: std::collections::BTreeSet<u8> = ring.iter().map(|e| shape(&e.kind)).collect();
    assert_eq!(seen.len(), 9, "shapes logged: {seen:?}");
}
