//! The flight stack on its own (SIL-050 onwards): the executive is the plant + `FlightStack` +
//! telemetry, so the stack driven with recorded frames gives the executive's commands, and the
//! extraction of the stack from the executive changed no flight.

use aeronav_sim::config::FaultConfig;
use aeronav_sim::faults::FaultKind;
use aeronav_sim::sil::telemetry::csv_header;
use aeronav_sim::sil::{run_episode, Method, SilConfig};
use aeronav_sim::EnvConfig;

/// Golden telemetry of the executive: mpc and mpc-fdir over a blackout and a multi-fault
/// episode, 400 rows. A dev build (what `cargo test` runs) and a release build give this same
/// file (SIM-018). Regenerate only on a deliberate change of the plant, of gnc or of the stack,
/// with `AERONAV_BLESS=1 cargo test -p aeronav-sim --test stack`, and say why in the commit
/// (the commit log holds every earlier re-blessing and its reason).
const GOLDEN: &str = "tests/data/stack_golden.csv";

fn golden_config(kind: FaultKind) -> SilConfig {
    let mut cfg = SilConfig::evaluation(EnvConfig::train());
    cfg.env.max_steps = 5 * 20;
    cfg.env.faults = FaultConfig {
        onset_s: (1.5, 2.5),
        duration_s: (1.0, 2.0),
        kinds: vec![kind],
        ..FaultConfig::evaluation()
    };
    cfg
}

fn golden_telemetry() -> String {
    let mut out = csv_header();
    out.push('\n');
    for (kind, seed) in [(FaultKind::Blackout, 21u64), (FaultKind::Multi, 22)] {
        let cfg = golden_config(kind);
        for method in [Method::Mpc, Method::MpcFdir] {
            let ep = run_episode(method, &cfg, seed).expect("MPC methods fly");
            for r in &ep.rows {
                out.push_str(&r.csv(method.name(), seed));
                out.push('\n');
            }
        }
    }
    out
}

/// SIL-050: an mpc and an mpc-fdir episode (a blackout, a multi-channel fault) give telemetry
/// bit-identical to the golden file in every column it holds (columns added since come last).
#[test]
fn sil_050_flight_stack_extraction_keeps_telemetry_bit_identical() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(GOLDEN);
    let now = golden_telemetry();
    if std::env::var_os("AERONAV_BLESS").is_some() {
        std::fs::create_dir_all(path.parent().expect("has a parent")).expect("data dir");
        std::fs::write(&path, &now).expect("golden written");
    }
    let golden = std::fs::read_to_string(&path).expect("golden telemetry present");
    assert_eq!(golden.lines().count(), now.lines().count(), "row count");
    // Columns added after the golden was recorded (the shadow's command) come last: every
    // column the golden holds must still be bit for bit what it was.
    let columns = golden.lines().next().map_or(0, |h| h.split(',').count());
    for (i, (g, n)) in golden.lines().zip(now.lines()).enumerate() {
        let n: Vec<&str> = n.split(',').take(columns).collect();
        assert_eq!(g, n.join(","), "telemetry line {i} differs");
    }
}

/// SIL-051: the executive is the plant + the flight stack + telemetry: a stack stepped by hand
/// against the plant gives the executive's commands, modes and scores, and a fresh stack fed the
/// frames the plant recorded (no plant at all) gives the same commands bit for bit.
#[test]
fn sil_051_stack_driven_by_recorded_frames_matches_executive() {
    use aeronav_sim::icd::MAJOR_FRAME_US;
    use aeronav_sim::sil::{FlightStack, StackInit};
    use aeronav_sim::Env;

    let cfg = golden_config(FaultKind::Blackout);
    let (method, seed) = (Method::MpcFdir, 21);
    let ep = run_episode(method, &cfg, seed).expect("episode flies");

    let mut env = Env::new(cfg.env.clone()).expect("valid config");
    let (mut obs, _) = env.reset(seed);
    let init = StackInit {
        initial_att_q_ib: env.plant().expect("reset").vehicle_state().att_q_ib,
    };
    let mut stack = FlightStack::new(method, &cfg.stack, &init).expect("stack builds");
    let mut frames = Vec::new();
    let mut commands = Vec::new();
    for (cycle, row) in ep.rows.iter().enumerate() {
        let time_us = cycle as u64 * u64::from(MAJOR_FRAME_US);
        let out = stack.step(&obs, time_us);
        assert_eq!(out.command, row.command, "cycle {cycle}: command");
        assert_eq!(out.mode, row.mode, "cycle {cycle}: mode");
        assert_eq!(out.scores.overall.to_bits(), row.score.to_bits());
        assert_eq!(out.latched, row.latched);
        frames.push((time_us, obs.clone()));
        commands.push(out.command);
        obs = env
            .step(&out.command, out.fault_switch())
            .expect("steps")
            .obs;
    }
    assert!(
        ep.rows.iter().any(|r| r.latched),
        "the blackout exercised the latch"
    );

    let mut replay = FlightStack::new(method, &cfg.stack, &init).expect("stack builds");
    for ((time_us, frame), cmd) in frames.iter().zip(&commands) {
        let out = replay.step(frame, *time_us);
        let (a, b) = (out.command.to_array(), cmd.to_array());
        assert!(
            a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
            "replayed command at {time_us} µs"
        );
    }
}

/// SIL-091: the `seu` fault. An upset of the flight core's configuration memory is reported by
/// the core's next 1 Hz scrub (≤ 1 s); an upset of the navigation estimate flies without a panic;
/// a weights upset on a method without a learned pilot is a typed error; the same seed flies the
/// same episode twice, bit for bit.
#[test]
fn sil_091_seu_fault_reported_and_deterministic() {
    use aeronav_sim::sil::{fly_upset_episode, SilError, UpsetArm, UpsetTarget};
    let mut cfg = SilConfig::evaluation(EnvConfig::train());
    cfg.env.max_steps = 6 * 20;
    let arm = |target| UpsetArm {
        target: Some(target),
        scrub_weights: true,
        window_s: (1.0, 3.0),
    };
    let mut reported = 0;
    for seed in 0..4 {
        let core = fly_upset_episode(Method::MpcFdir, &cfg, arm(UpsetTarget::CoreMemory), seed)
            .expect("mpc-fdir flies");
        assert!(!core.ended_before, "seed {seed}");
        if core.effective {
            let s = core
                .detect_s
                .expect("an upset that changed memory is reported");
            assert!(s <= 1.0, "reported after {s} s");
            reported += 1;
        }
        let again = fly_upset_episode(Method::MpcFdir, &cfg, arm(UpsetTarget::CoreMemory), seed)
            .expect("mpc-fdir flies");
        assert_eq!(core, again);
        let nav = fly_upset_episode(Method::MpcFdir, &cfg, arm(UpsetTarget::NavState), seed)
            .expect("mpc-fdir flies");
        assert!(nav.effective && nav.cycles_after > 0);
    }
    assert!(reported >= 3, "{reported} of 4 upsets changed memory");
    match fly_upset_episode(Method::Mpc, &cfg, arm(UpsetTarget::Weights), 0) {
        Err(SilError::InvalidParameter { field: "upset", .. }) => {}
        other => panic!("expected a typed error, got {other:?}"),
    }
}

/// The golden blackout episode's configuration with no fault, `hook` slowing perception.
fn slow_config(clock: aeronav_sim::sil::ExecClock, burn_us: u32) -> SilConfig {
    let mut cfg = golden_config(FaultKind::Blackout);
    cfg.env.faults = FaultConfig::none();
    cfg.stack.clock = clock;
    cfg.stack.hooks.slow_perception = Some(aeronav_sim::sil::SlowPerception {
        interval_s: (3.0, 3.15),
        burn_us,
    });
    cfg
}

/// SIL-093: under the wall clock, perception slowed past its budget on three cycles (the
/// slow-perception hook) is measured by the flight core: three slips, three CycleSlip events,
/// the decision read as an inference overrun and the mode table's InferenceFault row taken
/// (Nominal → SafeHold on the first slow cycle). Under the simulated clock the same hook changes
/// nothing: the flight is bit for bit the one without it.
#[test]
fn sil_093_a_slow_perception_slips_and_is_an_inference_overrun_under_the_wall_clock() {
    use aeronav_sim::icd::{InferenceStatus, MAJOR_FRAME_US};
    use aeronav_sim::sil::{ExecClock, FlightStack, StackInit};
    use aeronav_sim::Env;
    use fsw::events::EventKind;
    use fsw::rate_groups::{rate_group, GroupId};
    use fsw::Mode;

    let budget = rate_group(GroupId::Perception).budget_us;
    let cfg = slow_config(ExecClock::Wall, budget + 5_000);
    let method = Method::MpcFdir;
    let mut env = Env::new(cfg.env.clone()).expect("valid config");
    let (mut obs, _) = env.reset(21);
    let init = StackInit {
        initial_att_q_ib: env.plant().expect("reset").vehicle_state().att_q_ib,
    };
    let mut stack = FlightStack::new(method, &cfg.stack, &init).expect("stack builds");
    let mut slow_cycles = Vec::new();
    let mut modes = Vec::new();
    for cycle in 0..100u32 {
        let out = stack.step(&obs, u64::from(cycle) * u64::from(MAJOR_FRAME_US));
        let perception = stack.core().scheduler().stats()[GroupId::Perception.index()];
        if perception.last_exec_us > budget {
            slow_cycles.push(cycle);
            assert_eq!(
                stack.core().policy_status(),
                InferenceStatus::Overrun as u8,
                "cycle {cycle}: a late decision is an overrun"
            );
        }
        modes.push(out.mode);
        obs = env
            .step(&out.command, out.fault_switch())
            .expect("steps")
            .obs;
    }
    // The hook's cycles slip for certain; a loaded test machine may add one of its own.
    assert!(
        [60, 61, 62].iter().all(|c| slow_cycles.contains(c)),
        "{slow_cycles:?}"
    );
    let slips = stack.core().scheduler().stats()[GroupId::Perception.index()].slips;
    assert_eq!(slips as usize, slow_cycles.len());
    let events = stack
        .core()
        .events()
        .iter()
        .filter(|e| {
            matches!(
                e.kind,
                EventKind::CycleSlip {
                    group: GroupId::Perception,
                    ..
                }
            )
        })
        .count();
    assert_eq!(
        events,
        slow_cycles.len().min(5),
        "raised through the throttle"
    );
    assert_eq!((modes[59], modes[60]), (Mode::Nominal, Mode::SafeHold));

    let plain = {
        let mut c = slow_config(ExecClock::Simulated, 0);
        c.stack.hooks.slow_perception = None;
        run_episode(method, &c, 21).expect("flies")
    };
    let slowed = run_episode(
        method,
        &slow_config(ExecClock::Simulated, budget + 5_000),
        21,
    )
    .expect("flies");
    assert!(
        slowed.same_flight(&plain),
        "the simulated clock is not slowed"
    );
    assert!(slowed.budget.is_none());
    assert!(plain.rows.iter().all(|r| r.mode != Mode::SafeHold));
}

/// SIL-094: an episode flown under the wall clock is paced in real time and logs every rate
/// group's runs against the one table: 20 frames (1 s) take at least their 0.95 s of slots, with
/// perception and GNC run on every frame and housekeeping once, and the budget summary counts
/// them.
#[test]
fn sil_094_a_real_time_episode_is_paced_and_logs_each_group() {
    use aeronav_sim::sil::budget::BudgetSummary;
    use aeronav_sim::sil::ExecClock;
    use fsw::rate_groups::GroupId;

    let mut cfg = slow_config(ExecClock::Wall, 0);
    cfg.stack.hooks.slow_perception = None;
    cfg.env.max_steps = 20;
    let started = std::time::Instant::now();
    let ep = run_episode(Method::Mpc, &cfg, 4).expect("flies");
    assert!(started.elapsed().as_secs_f64() >= 0.95, "paced");
    let log = ep
        .budget
        .as_ref()
        .expect("a real-time episode logs its groups");
    assert_eq!(log.frames, 20);
    let runs = |g: GroupId| log.exec_us[g.index()].len();
    assert_eq!(
        (
            runs(GroupId::Perception),
            runs(GroupId::Gnc),
            runs(GroupId::Housekeeping)
        ),
        (20, 20, 1)
    );
    let s = BudgetSummary::of([log]).expect("one log");
    assert_eq!(s.frames, 20);
    assert_eq!(
        s.groups.iter().map(|g| g.runs).collect::<Vec<_>>(),
        [20, 20, 1]
    );
    assert!(s
        .groups
        .iter()
        .all(|g| g.p50_us <= g.p99_us && g.p99_us <= f64::from(g.max_us)));
    assert!(s.frames_met <= s.frames);
}

/// MOD-036 on recorded frames: ta-ppo's f32 fixed-memory stack flies 4 s of an evaluation
/// episode, and on each frame the same weights with the encoder in int8 decide beside an f32
/// copy from the frame and the stack's navigation estimate: the action components differ by at
/// most 0.01 on average and 0.25 at worst (docs/latency.md: 0.0026 and 0.15 over 32,049 frames).
#[test]
fn mod_036_int8_on_recorded_frames_within_its_documented_bound() {
    use aeronav_sim::icd::MAJOR_FRAME_US;
    use aeronav_sim::sil::{FlightStack, StackInit};
    use aeronav_sim::Env;
    use stack::pilot::LearnedPilot;
    use stack::{PilotRuntime, Precision};

    let mut cfg = SilConfig::evaluation(EnvConfig::train());
    cfg.stack.weights_dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/weights");
    cfg.stack.pilot_runtime = PilotRuntime::FixedMemory(Precision::F32);
    let method = Method::TaPpo;
    let path = method.weights_path(&cfg.stack.weights_dir);
    let pilot = |p| {
        LearnedPilot::load(method, &path, cfg.stack.camera_size)
            .and_then(|l| l.into_fixed_memory(method, p))
            .expect("the shipped ta-ppo loads")
    };
    let (mut f32_pilot, mut int8_pilot) = (pilot(Precision::F32), pilot(Precision::Int8));
    let mut env = Env::new(cfg.env.clone()).expect("valid config");
    let (mut obs, _) = env.reset(960_000);
    let init = StackInit {
        initial_att_q_ib: env.plant().expect("reset").vehicle_state().att_q_ib,
    };
    let mut stack = FlightStack::new(method, &cfg.stack, &init).expect("stack builds");
    let mut gaps = Vec::new();
    for cycle in 0..80u64 {
        let out = stack.step(&obs, cycle * u64::from(MAJOR_FRAME_US));
        f32_pilot.perceive(&obs, &out.nav).expect("perceives");
        int8_pilot.perceive(&obs, &out.nav).expect("perceives");
        let (a, b) = (
            f32_pilot.act().expect("acts"),
            int8_pilot.act().expect("acts"),
        );
        gaps.extend(
            a.to_array()
                .iter()
                .zip(b.to_array())
                .map(|(x, y)| (x - y).abs()),
        );
        obs = env
            .step(&out.command, out.fault_switch())
            .expect("steps")
            .obs;
    }
    let mean = gaps.iter().sum::<f32>() / gaps.len() as f32;
    let worst = gaps.iter().fold(0.0f32, |m, &g| m.max(g));
    println!("int8 on 80 recorded frames: action gap mean {mean:.5}, max {worst:.4}");
    assert!(mean <= 0.01 && worst <= 0.25, "mean {mean}, max {worst}");
}
