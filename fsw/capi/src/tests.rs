//! Edge cases of the C ABI, run through the `*_in` bodies on cells of their own (so the tests run
//! in parallel) and, once, through the exported functions on the real static core.

use core::cell::Cell;
use core::ffi::c_void;
use core::ptr;

use fsw::icd::{
    ActuatorCommand, CycleInputs, CycleOutputs, TelemetryFrame, MAJOR_FRAME_US, NUM_RATE_GROUPS,
};
use fsw::modes::Mode;

use crate::abi::*;
use crate::cell::CoreCell;
use crate::config::FswConfig;
use crate::event::{EventId, EventRecord};
use crate::status::Status;

/// A small, fast configuration: τ = 3.2, 2 of 3 to latch, 4 clean to clear, 3 boot, 5 dwell.
fn small_config() -> FswConfig {
    FswConfig {
        n: 2,
        m: 3,
        k_clear: 4,
        boot_cycles: 3,
        min_dwell_cycles: 5,
        ..FswConfig::default()
    }
}

fn inputs(cycle: u64, overall: f32) -> CycleInputs {
    let mut i = CycleInputs {
        time_us: cycle * u64::from(MAJOR_FRAME_US),
        scores_fresh: true,
        ..CycleInputs::default()
    };
    i.scores.overall = overall;
    i.scores.channel = [0.1; 4];
    i.controllers.policy_status = 0;
    i.controllers.policy = ActuatorCommand::from_array([0.5, -0.25, 0.0, 0.1, 0.0, 0.0]);
    i.controllers.mpc_status = 0;
    i.nav.valid = true;
    i.nav.att_q_ib = [1.0, 0.0, 0.0, 0.0];
    i
}

fn init(cell: &CoreCell<Slot>, cfg: &FswConfig) -> Status {
    // SAFETY: `cfg` is a live reference; no clock.
    unsafe { init_in(cell, cfg, None, ptr::null_mut()) }
}

fn step(cell: &CoreCell<Slot>, i: &CycleInputs) -> Result<CycleOutputs, Status> {
    let mut out = CycleOutputs::default();
    // SAFETY: both pointers come from live references.
    match unsafe { step_in(cell, i, &mut out) } {
        Status::Ok => Ok(out),
        s => Err(s),
    }
}

fn telemetry(cell: &CoreCell<Slot>) -> Result<TelemetryFrame, Status> {
    let mut t = TelemetryFrame::default();
    // SAFETY: a live local.
    match unsafe { telemetry_in(cell, &mut t) } {
        Status::Ok => Ok(t),
        s => Err(s),
    }
}

fn drain(cell: &CoreCell<Slot>) -> std::vec::Vec<EventRecord> {
    let mut v = std::vec::Vec::new();
    let mut e = EventRecord::default();
    // SAFETY: a live local.
    while unsafe { pop_event_in(cell, &mut e) } == Status::Ok {
        v.push(e);
    }
    v
}

fn mode(cell: &CoreCell<Slot>) -> Mode {
    let code = mode_in(cell);
    match u8::try_from(code).ok().and_then(|c| Mode::try_from(c).ok()) {
        Some(m) => m,
        None => panic!("mode_in returned {code}"),
    }
}

/// FSW-081: every pointer argument is checked; null gives NULL_POINTER and changes nothing.
#[test]
fn fsw_081_null_pointers_are_refused() {
    let cell = CoreCell::new();
    // SAFETY: null pointers are what is under test; the non-null ones point to live locals.
    unsafe {
        assert_eq!(default_config_in(ptr::null_mut()), Status::NullPointer);
        assert_eq!(
            init_in(&cell, ptr::null(), None, ptr::null_mut()),
            Status::NullPointer
        );
        assert_eq!(
            mode_in(&cell),
            Status::NotInitialized as i32,
            "null cfg must not init"
        );
        assert_eq!(init(&cell, &small_config()), Status::Ok);
        let i = inputs(0, 0.5);
        let mut out = CycleOutputs::default();
        assert_eq!(step_in(&cell, ptr::null(), &mut out), Status::NullPointer);
        assert_eq!(step_in(&cell, &i, ptr::null_mut()), Status::NullPointer);
        assert_eq!(telemetry_in(&cell, ptr::null_mut()), Status::NullPointer);
        assert_eq!(pop_event_in(&cell, ptr::null_mut()), Status::NullPointer);
    }
    // No null call ran a cycle.
    assert_eq!(telemetry(&cell), Err(Status::NoTelemetry));
    assert_eq!(
        cell.with(|s| s.as_ref().map(|s| s.core.cycle())),
        Ok(Some(0))
    );
}

/// FSW-081: before init every call that needs the core says NOT_INITIALIZED and writes nothing.
#[test]
fn fsw_081_calls_before_init() {
    let cell = CoreCell::new();
    let sentinel = CycleOutputs {
        cycle: 77,
        ..CycleOutputs::default()
    };
    let mut out = sentinel;
    // SAFETY: live locals.
    let s = unsafe { step_in(&cell, &inputs(0, 0.5), &mut out) };
    assert_eq!(s, Status::NotInitialized);
    assert_eq!(out, sentinel);
    assert_eq!(mode_in(&cell), Status::NotInitialized as i32);
    assert_eq!(telemetry(&cell), Err(Status::NotInitialized));
    let mut e = EventRecord::default();
    // SAFETY: a live local.
    let s = unsafe { pop_event_in(&cell, &mut e) };
    assert_eq!(s, Status::NotInitialized);
    // The default config needs no core.
    let mut cfg = FswConfig {
        k: -1.0,
        ..FswConfig::default()
    };
    // SAFETY: a live local.
    assert_eq!(unsafe { default_config_in(&mut cfg) }, Status::Ok);
    assert_eq!(cfg, FswConfig::default());
}

/// FSW-082: a bad config is refused with BAD_CONFIG and the running core is left exactly as it
/// was; it keeps stepping from where it stood.
#[test]
fn fsw_082_bad_config_leaves_core_intact() {
    let cell = CoreCell::new();
    assert_eq!(init(&cell, &small_config()), Status::Ok);
    for c in 0..12 {
        step(&cell, &inputs(c, 0.5)).unwrap_or_else(|s| panic!("step {c}: {s:?}"));
    }
    assert_eq!(mode(&cell), Mode::Nominal);
    let before = telemetry(&cell);
    let cfg_before = cell.with(|s| s.as_ref().map(|s| *s.core.config()));
    let bad = FswConfig {
        n: 9,
        m: 4,
        ..small_config()
    };
    assert_eq!(init(&cell, &bad), Status::BadConfig);
    assert_eq!(mode(&cell), Mode::Nominal);
    assert_eq!(telemetry(&cell), before);
    assert_eq!(
        cell.with(|s| s.as_ref().map(|s| *s.core.config())),
        cfg_before
    );
    let out = step(&cell, &inputs(12, 0.5));
    assert_eq!(out.map(|o| o.cycle), Ok(12));

    // Re-init with a good config is a power-on reset.
    assert_eq!(init(&cell, &small_config()), Status::Ok);
    assert_eq!(mode(&cell), Mode::Boot);
    assert_eq!(step(&cell, &inputs(0, 0.5)).map(|o| o.cycle), Ok(0));
}

/// FSW-086: NaN and infinite inputs on every port still give a finite, saturated command, and
/// the rejections arrive as events.
#[test]
fn fsw_086_nan_inputs_give_finite_saturated_outputs() {
    let cell = CoreCell::new();
    assert_eq!(init(&cell, &small_config()), Status::Ok);
    for c in 0..12 {
        let _ = step(&cell, &inputs(c, 0.5));
    }
    assert_eq!(mode(&cell), Mode::Nominal);
    drain(&cell);

    // Out of range but finite: clamped, policy still flies.
    let mut i = inputs(12, 0.5);
    i.controllers.policy = ActuatorCommand::from_array([7.0, -3.0, 0.5, 1e30, -1e30, 0.0]);
    let o = step(&cell, &i).unwrap_or_else(|s| panic!("{s:?}"));
    assert_eq!(o.command.to_array(), [1.0, -1.0, 0.5, 1.0, -1.0, 0.0]);

    let bad = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY];
    for (n, x) in bad.into_iter().enumerate() {
        let mut i = inputs(13 + n as u64, x);
        i.scores.channel = [x; 4];
        i.controllers.policy = ActuatorCommand::from_array([x; 6]);
        i.controllers.safe = ActuatorCommand::from_array([x; 6]);
        i.controllers.mpc = ActuatorCommand::from_array([x; 6]);
        i.nav.goal_pos_body_m = [x; 3];
        let o = step(&cell, &i).unwrap_or_else(|s| panic!("{s:?}"));
        for v in o.command.to_array() {
            assert!(v.is_finite() && v.abs() <= 1.0, "command {v} for input {x}");
        }
    }
    let t = telemetry(&cell).unwrap_or_else(|s| panic!("{s:?}"));
    assert!(
        t.inputs_rejected >= 3,
        "rejections counted: {}",
        t.inputs_rejected
    );
    let ev = drain(&cell);
    assert!(ev.iter().any(|e| e.id == EventId::InputRejected as u32));
    assert!(ev.iter().any(|e| e.id == EventId::CommandSanitized as u32));
}

/// A simulated clock: each reading advances time by `charge`; it can also try to re-enter.
struct SimClock {
    now: Cell<u64>,
    charge: Cell<u64>,
    cell: *const CoreCell<Slot>,
    reentry: Cell<Option<i32>>,
}

unsafe extern "C" fn sim_now(ctx: *mut c_void) -> u64 {
    // SAFETY: the tests pass a pointer to a SimClock that outlives the core's use of it.
    let c = unsafe { &*ctx.cast::<SimClock>() };
    if c.reentry.get().is_none() && !c.cell.is_null() {
        // SAFETY: the cell outlives the test that set it.
        c.reentry.set(Some(mode_in(unsafe { &*c.cell })));
    }
    c.now.set(c.now.get() + c.charge.get());
    c.now.get()
}

/// FSW-084: a call from inside the clock callback (re-entry) gets BUSY instead of aliasing the core.
#[test]
fn fsw_084_reentrant_call_is_busy() {
    let cell = CoreCell::new();
    let clock = SimClock {
        now: Cell::new(0),
        charge: Cell::new(10),
        cell: &cell,
        reentry: Cell::new(None),
    };
    let ctx = (&clock as *const SimClock).cast_mut().cast::<c_void>();
    // SAFETY: `clock` outlives every step below.
    let s = unsafe { init_in(&cell, &small_config(), Some(sim_now), ctx) };
    assert_eq!(s, Status::Ok);
    assert!(step(&cell, &inputs(0, 0.5)).is_ok());
    assert_eq!(clock.reentry.get(), Some(Status::Busy as i32));
    // And the core is usable again afterwards.
    assert_eq!(mode(&cell), Mode::Boot);
}

/// FSW-087: with a clock, an overrun is a counted slip and an event; with a NULL clock, execution
/// times read 0 and nothing slips, however long the cycle takes.
#[test]
fn fsw_087_clock_callback_and_null_clock() {
    let cell = CoreCell::new();
    let clock = SimClock {
        now: Cell::new(0),
        charge: Cell::new(100),
        cell: ptr::null(),
        reentry: Cell::new(None),
    };
    let ctx = (&clock as *const SimClock).cast_mut().cast::<c_void>();
    // SAFETY: `clock` outlives every step below.
    let s = unsafe { init_in(&cell, &small_config(), Some(sim_now), ctx) };
    assert_eq!(s, Status::Ok);
    let _ = step(&cell, &inputs(0, 0.5));
    clock.charge.set(30_000);
    let _ = step(&cell, &inputs(1, 0.5));
    let t = telemetry(&cell).unwrap_or_else(|s| panic!("{s:?}"));
    // Every reading charges 30 ms, so every group due on tick 1 slips, in table order:
    // perception (index 1), GNC (0), housekeeping (2).
    assert_eq!(t.slips, [1, 1, 1], "each group slipped once");
    assert_eq!(t.max_exec_us[0], 30_000);
    let slips: Vec<_> = drain(&cell)
        .into_iter()
        .filter(|e| e.id == EventId::CycleSlip as u32)
        .map(|e| (e.cycle, e.arg[0], e.arg[1]))
        .collect();
    assert_eq!(slips, [(1, 1, 30_000), (1, 0, 30_000), (1, 2, 30_000)]);

    assert_eq!(init(&cell, &small_config()), Status::Ok);
    for c in 0..25 {
        let _ = step(&cell, &inputs(c, 0.5));
    }
    let t = telemetry(&cell).unwrap_or_else(|s| panic!("{s:?}"));
    assert_eq!(
        (t.slips, t.max_exec_us),
        ([0; NUM_RATE_GROUPS], [0; NUM_RATE_GROUPS])
    );
}

/// FSW-083: a scripted fault read back through the ABI: the latch event carries its onset and
/// attribution, the mode events the table's transitions, in order.
#[test]
fn fsw_083_events_through_the_abi() {
    let cell = CoreCell::new();
    assert_eq!(init(&cell, &small_config()), Status::Ok);
    let mut c = 0;
    let mut run = |n: u64, overall: f32, lidar: f32| {
        for _ in 0..n {
            let mut i = inputs(c, overall);
            i.scores.channel[0] = lidar;
            let _ = step(&cell, &i);
            c += 1;
        }
    };
    run(10, 0.5, 0.1);
    run(3, 9.0, 8.0);
    run(15, 0.5, 0.1);
    let ev = drain(&cell);
    let modes: std::vec::Vec<_> = ev
        .iter()
        .filter(|e| e.id == EventId::ModeChanged as u32)
        .map(|e| (e.arg[0], e.arg[1]))
        .collect();
    let (b, n, s) = (
        Mode::Boot as u32,
        Mode::Nominal as u32,
        Mode::SafeHold as u32,
    );
    assert_eq!(modes, [(b, n), (n, s), (s, n)]);
    let latched = ev.iter().find(|e| e.id == EventId::FaultLatched as u32);
    // 2 of 3: the fault starts at cycle 10 and latches at 11, attributed to LiDAR.
    assert_eq!(
        latched.map(|e| (e.cycle, e.arg[0], e.arg[1], e.value)),
        Some((11, 10, 0, 9.0))
    );
    assert!(ev.iter().any(|e| e.id == EventId::FaultCleared as u32));
    assert!(
        ev.windows(2).all(|w| w[0].cycle <= w[1].cycle),
        "events in cycle order"
    );
}

/// FSW-080: the exported functions work end to end on the one static core (the only test that
/// touches it, so parallel tests cannot race on it).
#[test]
fn fsw_080_exported_functions_end_to_end() {
    let mut cfg = FswConfig::default();
    // SAFETY: every pointer below points to a live local.
    unsafe {
        assert_eq!(aeronav_fsw_default_config(&mut cfg), Status::Ok);
        cfg.boot_cycles = 2;
        cfg.k_clear = 3;
        assert_eq!(aeronav_fsw_init(&cfg, None, ptr::null_mut()), Status::Ok);
        assert_eq!(aeronav_fsw_mode(), Mode::Boot as i32);
        let mut t = TelemetryFrame::default();
        assert_eq!(aeronav_fsw_telemetry(&mut t), Status::NoTelemetry);
        let mut out = CycleOutputs::default();
        for c in 0..5 {
            assert_eq!(aeronav_fsw_step(&inputs(c, 0.5), &mut out), Status::Ok);
        }
        assert_eq!(aeronav_fsw_mode(), Mode::Nominal as i32);
        assert_eq!(out.source, fsw::icd::CommandSource::Policy as u8);
        assert_eq!(aeronav_fsw_telemetry(&mut t), Status::Ok);
        assert_eq!((t.cycle, t.mode, t.tau), (4, Mode::Nominal as u8, 3.2));
        let mut e = EventRecord::default();
        assert_eq!(aeronav_fsw_pop_event(&mut e), Status::Ok);
        assert_eq!(
            (e.id, e.arg[1]),
            (EventId::ModeChanged as u32, Mode::Nominal as u32)
        );
        assert_eq!(aeronav_fsw_pop_event(&mut e), Status::NoEvent);
    }
}

/// FSW-002 through the ABI: two cores fed the same inputs give the same outputs and events, bit
/// for bit.
#[test]
fn fsw_088_deterministic_through_the_abi() {
    let run = || {
        let cell = CoreCell::new();
        assert_eq!(init(&cell, &small_config()), Status::Ok);
        let mut trace = std::vec::Vec::new();
        for c in 0..60u64 {
            let overall = if (20..24).contains(&c) {
                6.0
            } else {
                0.3 + (c % 7) as f32 * 0.1
            };
            let mut i = inputs(c, overall);
            i.controllers.policy.force[0] = (c as f32 * 0.37).sin() * 1.5;
            if c == 40 {
                i.ground.opcode = crate::AERONAV_OPCODE_INHIBIT;
            }
            let o = step(&cell, &i).unwrap_or_else(|s| panic!("{s:?}"));
            trace.push((
                o.cycle,
                o.mode,
                o.source,
                o.command.to_array().map(f32::to_bits),
            ));
        }
        let ev: std::vec::Vec<_> = drain(&cell)
            .into_iter()
            .map(|e| (e.cycle, e.id, e.arg, e.value.to_bits()))
            .collect();
        (trace, ev)
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    assert!(
        a.0.iter().any(|t| t.1 == Mode::Passive as u8),
        "the script reached Passive"
    );
}

#[test]
fn fsw_081_status_codes_distinct_and_signed_by_kind() {
    for (i, a) in Status::ALL.iter().enumerate() {
        for b in &Status::ALL[i + 1..] {
            assert_ne!(*a as i32, *b as i32);
        }
    }
    assert!(!Status::Ok.is_error() && !Status::NoEvent.is_error());
    assert!(Status::Busy.is_error() && Status::NullPointer.is_error());
}
