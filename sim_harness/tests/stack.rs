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
