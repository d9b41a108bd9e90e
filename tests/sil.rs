//! SIL executive, metrics and campaigns: SIL-010 onwards. Episodes are short (a few
//! seconds of simulated time, `train` sensors) so the suite stays fast in the test profile.

use fsw::Mode;
use report::campaign as report;
use sim_harness::config::FaultConfig;
use sim_harness::faults::FaultKind;
use sim_harness::icd::{Channel, ACTION_DIM};
use sim_harness::sil::executive::Outcome;
use sim_harness::sil::metrics::{
    distance_at, final_approach_s, recovery, restricted_recovery_s, Recovery, FINAL_APPROACH_M,
    NAV_ERROR_FLOOR_M, RECOVERY_COMMAND_EPS,
};
use sim_harness::sil::{
    run_campaign, run_episode, CampaignConfig, CycleRow, EpisodeMetrics, FaultHooks, Method,
    MethodError, SilConfig,
};
use sim_harness::{Env, EnvConfig};

const DT: f32 = 0.05;

fn config(seconds: u32, faults: FaultConfig) -> SilConfig {
    let mut cfg = SilConfig::evaluation(EnvConfig::train());
    cfg.env.max_steps = seconds * 20;
    cfg.env.faults = faults;
    cfg
}

fn blackout_at(onset: f32, duration: f32) -> FaultConfig {
    FaultConfig {
        onset_s: (onset, onset),
        duration_s: (duration, duration),
        kinds: vec![FaultKind::Blackout],
        ..FaultConfig::evaluation()
    }
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("aeronav-sil-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The first mode change into `to` at or after `t`, as (time, previous mode).
fn entry(rows: &[CycleRow], to: Mode, t: f32) -> Option<(f32, Mode)> {
    rows.windows(2)
        .find(|w| w[1].t_s >= t && w[1].mode == to && w[0].mode != to)
        .map(|w| (w[1].t_s, w[0].mode))
}

/// SIL-010: a scripted LiDAR blackout (4 s onset, 3 s long) is detected by the frame-health
/// monitor, the core holds station in SafeHold, returns to Nominal after the blackout, and the
/// recovery time is SPEC §4's: the earliest start, at or after the onset, of a 1 s run in
/// Nominal with the command within ε of the shadow's and the navigation error within its
/// pre-fault 95th percentile. The shadow flies from the onset only.
#[test]
fn sil_010_lidar_blackout_detected_safehold_recovers_to_nominal() {
    let cfg = config(12, blackout_at(4.0, 3.0));
    // The blackout's channel is drawn from the seed: take the first seed whose event hits the LiDAR.
    let mut env = Env::new(cfg.env.clone()).expect("valid config");
    let seed = (0..64u64)
        .find(|&s| env.reset(s).1.faults[0].channels() == vec![Channel::Lidar])
        .expect("a LiDAR blackout among 64 seeds");
    let ep = run_episode(Method::MpcFdir, &cfg, seed).expect("episode flies");
    let rows = &ep.rows;
    assert_eq!(rows.len(), 240, "12 s flown, one row per cycle");

    let nominal_before = rows
        .iter()
        .filter(|r| r.t_s < 4.0 && r.mode == Mode::Nominal)
        .count();
    assert!(
        nominal_before > 40,
        "Nominal before the fault ({nominal_before} cycles)"
    );
    assert!(
        rows.iter().all(|r| r.t_s >= 4.0 || !r.latched),
        "no false alarm before the onset"
    );

    let m = EpisodeMetrics::of(&ep, DT);
    let latency = m.detection_latency_s.expect("blackout detected");
    // A 10 Hz sweep shows the blackout within 0.1 s, then 3 of 5 samples latch.
    assert!(
        (0.0..=0.3).contains(&latency),
        "detection latency {latency} s"
    );
    let latch = rows.iter().find(|r| r.latched).expect("latched row");
    assert!(latch.channel_scores[Channel::Lidar.index()] >= latch.tau);

    let (t_hold, from) = entry(rows, Mode::SafeHold, 4.0).expect("SafeHold entered");
    assert_eq!(from, Mode::Nominal);
    assert!(
        t_hold <= 4.0 + latency + 1e-3,
        "SafeHold on the latch cycle"
    );
    let (t_back, _) = entry(rows, Mode::Nominal, t_hold).expect("back to Nominal");
    // Clear at 7 s, then K = 20 clean samples: not before 8 s, and promptly after.
    assert!((7.9..=9.0).contains(&t_back), "Nominal again at {t_back} s");
    assert!(rows
        .iter()
        .filter(|r| r.t_s > 4.3 && r.t_s < 7.0)
        .all(|r| r.mode != Mode::Nominal));

    // The shadow flies from the onset's cycle on, and not before.
    assert!(rows
        .iter()
        .all(|r| (r.t_s >= 4.0) == r.shadow_command.is_some()));
    // Recovery time against the definition, checked independently of `metrics::recovery`.
    let Some(Recovery::Recovered(rec)) = m.recovery else {
        panic!("not recovered: {:?}", m.recovery)
    };
    let onset_idx = 80; // cycle of t = 4 s
    let mut pre: Vec<f32> = rows[..onset_idx].iter().map(|r| r.nav_error_m).collect();
    pre.sort_by(f32::total_cmp);
    let p95 = pre[(0.95 * pre.len() as f64).ceil() as usize - 1].max(NAV_ERROR_FLOOR_M);
    let good = |r: &CycleRow| {
        let (a, b) = (
            r.command.to_array(),
            r.shadow_command.expect("shadow").to_array(),
        );
        r.mode == Mode::Nominal
            && r.nav_error_m <= p95
            && (0..6).all(|k| (a[k] - b[k]).abs() <= RECOVERY_COMMAND_EPS)
    };
    let first = (onset_idx..rows.len() - 20)
        .find(|&k| rows[k..k + 20].iter().all(good))
        .expect("a 1 s undisturbed run");
    assert!(
        (rec - (first as f32 * DT - 4.0)).abs() < 1e-4,
        "recovery {rec} s vs first run at cycle {first}"
    );
    // SafeHold lasted until ~8 s: the fault disturbed the flight at least that long.
    assert!(
        rec >= t_back - 4.0 - 1e-4,
        "recovery {rec} s before Nominal at {t_back} s"
    );
}

/// SIL-058: the shadow is an exact copy of the stack: with a fault that changes no frame (LiDAR
/// noise of σ 0), its command equals the flown one bit for bit on every cycle from the onset,
/// for the MPC, for a learned policy with its recurrent state and for the fused detector with its
/// frame monitors' history; the fault then recovers at once.
#[test]
fn sil_058_shadow_of_an_empty_fault_flies_bit_for_bit_like_the_stack() {
    use models::config::{AgentConfig, Preset};
    use models::Agent;
    let dir = tmp("weights-058");
    std::fs::create_dir_all(&dir).expect("weights dir");
    Agent::new_inference(&AgentConfig::vanilla_ppo(Preset::Small), 11)
        .expect("agent")
        .save(&Method::PpoCnn.weights_path(&dir))
        .expect("saved");
    // The fused detector: TA-PPO's weights and a calibration deciding on the frame monitors.
    Agent::new_inference(&AgentConfig::ta_ppo(Preset::Small), 12)
        .expect("agent")
        .save(&Method::TaPpo.weights_path(&dir))
        .expect("saved");
    stack::calibration::DetectorCalibration {
        overall: fsw::latch::TauCalibration {
            mu: 1.0,
            sigma: 1.0,
            k: 3.2,
        },
        channel_tau: [0.25, 0.005, 6.0, 50.0],
        n: 3,
        m: 5,
        k_clear: 20,
        decide_on: fsw::latch::DecideOn::Channels,
        deciding_channels: [true, true, true, false],
        held_out_samples: 2,
        provenance: "SIL-058".into(),
    }
    .save(&Method::TaPpoFused.calibration_path(&dir))
    .expect("calibration saved");
    let mut cfg = config(
        6,
        FaultConfig {
            onset_s: (2.0, 2.0),
            duration_s: (3.0, 3.0),
            noise_sigma: (0.0, 0.0),
            kinds: vec![FaultKind::Noise],
            ..FaultConfig::evaluation()
        },
    );
    cfg.stack.weights_dir = dir.clone();
    for method in [Method::Mpc, Method::PpoCnn, Method::TaPpoFused] {
        let ep = run_episode(method, &cfg, 3).expect("flies");
        let shadowed: Vec<_> = ep.rows.iter().filter(|r| r.t_s >= 2.0).collect();
        assert_eq!(shadowed.len(), 80, "{}", method.name());
        for r in &shadowed {
            let (a, b) = (
                r.command.to_array(),
                r.shadow_command.expect("shadow").to_array(),
            );
            assert!(
                a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
                "{} cycle {}: {a:?} vs shadow {b:?}",
                method.name(),
                r.cycle
            );
        }
        let m = EpisodeMetrics::of(&ep, DT);
        assert_eq!(
            m.recovery,
            Some(Recovery::Recovered(0.0)),
            "{}",
            method.name()
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// SIL-011: an injected decision overrun drives Nominal → SafeHold → (after 1 s) MpcFallback;
/// an MPC failure while in MpcFallback drives SafeHold; Nominal returns after the overrun ends.
#[test]
fn sil_011_overrun_escalates_to_mpc_fallback_and_mpc_failure_to_safehold() {
    let mut cfg = config(18, FaultConfig::none());
    cfg.stack.hooks = FaultHooks {
        overrun_s: vec![(3.0, 14.0)],
        mpc_failure_s: vec![(10.0, 10.2)],
        ..FaultHooks::default()
    };
    let ep = run_episode(Method::MpcFdir, &cfg, 5).expect("episode flies");
    let rows = &ep.rows;
    let (t_hold, from) = entry(rows, Mode::SafeHold, 0.0).expect("SafeHold on the overrun");
    assert_eq!(from, Mode::Nominal);
    assert!((t_hold - 3.0).abs() < 1e-3, "SafeHold at {t_hold}");
    let (t_mpc, from) = entry(rows, Mode::MpcFallback, 0.0).expect("MpcFallback");
    assert_eq!(from, Mode::SafeHold);
    // escalate_after_cycles = 20 (1 s) of inference fault.
    assert!((3.9..=4.6).contains(&t_mpc), "MpcFallback at {t_mpc}");
    let during: Vec<_> = rows
        .iter()
        .filter(|r| r.t_s > t_mpc && r.t_s < 10.0)
        .collect();
    assert!(
        during
            .iter()
            .all(|r| r.mode == Mode::MpcFallback && r.source == 3),
        "MPC flies"
    );
    let (t_fail, from) = entry(rows, Mode::SafeHold, t_mpc).expect("SafeHold on MPC failure");
    assert_eq!(from, Mode::MpcFallback);
    assert!((t_fail - 10.0).abs() < 1e-3, "SafeHold at {t_fail}");
    let (t_nom, _) = entry(rows, Mode::Nominal, t_fail).expect("Nominal after the overrun");
    assert!((14.0..=15.5).contains(&t_nom), "Nominal at {t_nom}");
    assert!(
        rows.iter().all(|r| !r.latched),
        "no sensor fault was latched"
    );
}

/// SIL-012: a 50-episode fault campaign covering every member of F (short episodes: 5 s, fault
/// onset 1.5–3 s, 1–2 s long): no NaN or out-of-range command, no panic, no lost telemetry row.
#[test]
fn sil_012_fault_campaign_every_type_no_nan_no_lost_rows() {
    let faults = FaultConfig {
        onset_s: (1.5, 3.0),
        duration_s: (1.0, 2.0),
        ..FaultConfig::evaluation()
    };
    let cfg = CampaignConfig {
        methods: vec![Method::MpcFdir],
        episodes: 50,
        seed: 1000,
        fault_kinds: None,
        sil: config(5, faults),
        weights_dir: tmp("weights-none"),
        parallel: true,
    };
    let result = run_campaign(&cfg, &|_| {}).expect("campaign runs");
    let run = result.methods[0].status.as_ref().expect("mpc-fdir flies");
    assert_eq!(run.episodes.len(), 50);
    for kind in FaultKind::ALL {
        assert!(
            run.episodes.iter().any(|e| e.reset.faults[0].kind == kind),
            "{} not exercised",
            kind.name()
        );
    }
    let mut total = 0;
    for ep in &run.episodes {
        assert!(ep.rows.len() <= 100);
        if ep.outcome == Outcome::Truncated {
            assert_eq!(ep.rows.len(), 100);
        }
        for (i, r) in ep.rows.iter().enumerate() {
            assert_eq!(r.cycle as usize, i, "rows contiguous");
            let a: [f32; ACTION_DIM] = r.command.to_array();
            assert!(a.iter().all(|x| x.is_finite() && x.abs() <= 1.0), "{a:?}");
            assert!(r.score.is_finite() && r.channel_scores.iter().all(|s| s.is_finite()));
        }
        total += ep.rows.len();
    }
    let dir = tmp("campaign");
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let path = dir.join("telemetry.csv");
    report::write_telemetry(&result, &path).expect("telemetry written");
    let text = std::fs::read_to_string(&path).expect("read back");
    let header_cols = text.lines().next().map(|l| l.split(',').count());
    assert_eq!(
        text.lines().count(),
        total + 1,
        "one line per cycle plus the header"
    );
    assert!(text
        .lines()
        .all(|l| Some(l.split(',').count()) == header_cols));

    let _ = std::fs::remove_dir_all(&dir);
}

/// SIL-013: the same campaign run twice gives identical flights, metrics and report files
/// (decision latency, a wall-clock figure, is the only thing allowed to differ).
#[test]
fn sil_013_campaign_twice_identical() {
    let cfg = CampaignConfig {
        methods: vec![Method::Mpc, Method::MpcFdir],
        episodes: 3,
        seed: 77,
        fault_kinds: Some(vec![FaultKind::Multi]),
        sil: config(
            4,
            FaultConfig {
                onset_s: (1.5, 2.5),
                ..FaultConfig::evaluation()
            },
        ),
        weights_dir: tmp("weights-none2"),
        parallel: true,
    };
    let a = run_campaign(&cfg, &|_| {}).expect("first run");
    let b = run_campaign(&cfg, &|_| {}).expect("second run");
    for (ma, mb) in a.methods.iter().zip(&b.methods) {
        let (ra, rb) = (
            ma.status.as_ref().expect("flies"),
            mb.status.as_ref().expect("flies"),
        );
        assert_eq!(ra.metrics, rb.metrics);
        for (ea, eb) in ra.episodes.iter().zip(&rb.episodes) {
            assert!(ea.same_flight(eb), "seed {} differs", ea.seed);
        }
    }
    assert_eq!(report::episodes_csv(&a), report::episodes_csv(&b));
    // Different methods flew differently on the same seeds only where the fault module acted.
    assert_eq!(
        a.methods[0]
            .status
            .as_ref()
            .map(|r| r.episodes[0].seed)
            .ok(),
        Some(77)
    );
}

/// SIL-014: a method without weights is skipped with a typed error naming the expected file and
/// the command that makes it; the campaign still flies the others.
#[test]
fn sil_014_missing_weights_skipped_with_typed_error() {
    let dir = tmp("weights-empty");
    let cfg = CampaignConfig {
        methods: vec![Method::TaPpo, Method::Mpc],
        episodes: 1,
        seed: 3,
        fault_kinds: None,
        sil: config(1, FaultConfig::none()),
        weights_dir: dir.clone(),
        parallel: false,
    };
    let r = run_campaign(&cfg, &|_| {}).expect("campaign runs");
    match &r.methods[0].status {
        Err(MethodError::WeightsMissing {
            method,
            path,
            command,
        }) => {
            assert_eq!(*method, "ta-ppo");
            assert_eq!(std::path::Path::new(path), dir.join("ta-ppo.safetensors"));
            assert!(command.starts_with("aeronav train --method ta-ppo"));
        }
        other => panic!("expected WeightsMissing, got {other:?}"),
    }
    assert!(r.methods[1].status.is_ok());
    let md = report::markdown(&r, 1);
    assert!(md.contains("`ta-ppo` skipped") && md.contains("aeronav train --method ta-ppo"));
    assert!(matches!(
        Method::parse("ta-ppo-nope"),
        Err(MethodError::Unknown(_))
    ));
    for m in Method::ALL {
        assert_eq!(Method::parse(m.name()), Ok(m));
    }
}

fn row(cycle: u32, distance_m: f32) -> CycleRow {
    CycleRow {
        cycle,
        t_s: cycle as f32 * DT,
        mode: Mode::Nominal,
        source: 1,
        score: 0.0,
        channel_scores: [0.0; 4],
        tau: 3.2,
        latched: false,
        command: Default::default(),
        policy_status: 0,
        mpc_status: 0,
        nav_valid: true,
        nav_error_m: 0.0,
        distance_m,
        clearance_m: 6.0,
        fault_active: false,
        faulted: [false; 4],
        obstacles: 0,
        reward: 0.0,
        position_m: [0.0; 3],
        collided: false,
        success: false,
        shadow_command: None,
    }
}

/// SIL-015: recovery time on synthetic telemetry whose ordering is known. A fault at 10 s:
/// a stack whose command leaves its shadow's for 2 s recovers at 2 s, one that stays off for
/// 4 s at 4 s; a fault the controller shrugs off recovers at 0; a false latch (SafeHold) after
/// the onset costs its duration even with the shadow's command; a navigation error above the
/// pre-fault 95th percentile delays it; a stack that never comes back is unrecovered and its
/// restricted time runs to the episode's end; a collision first is reported apart; a fault
/// after the end is not reached; a success while undisturbed recovers at the stretch's start.
#[test]
fn sil_015_recovery_time_definition() {
    use fsw::icd::ActuatorCommand;
    let cmd = ActuatorCommand::from_array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let off =
        ActuatorCommand::from_array([0.3 + 2.0 * RECOVERY_COMMAND_EPS, 0.0, 0.0, 0.0, 0.0, 0.0]);
    // 20 s of flight; `disturb(t)` says whether the flown command is off its shadow's at t.
    let trace = |disturb: &dyn Fn(f32) -> bool| -> Vec<CycleRow> {
        (0..400u32)
            .map(|c| {
                let mut r = row(c, 100.0 - c as f32 * 0.05);
                r.nav_error_m = 0.2 + 0.01 * (c % 5) as f32;
                r.command = cmd;
                if r.t_s >= 10.0 {
                    r.shadow_command = Some(cmd);
                    if disturb(r.t_s) {
                        r.command = off;
                    }
                }
                r
            })
            .collect()
    };
    let rec = |rows: &[CycleRow]| recovery(rows, 10.0, DT);
    let secs = |r: Recovery| match r {
        Recovery::Recovered(t) => t,
        other => panic!("{other:?}"),
    };
    let short = secs(rec(&trace(&|t| t < 12.0)));
    let long = secs(rec(&trace(&|t| t < 14.0)));
    assert!(
        (short - 2.0).abs() < 1e-3 && (long - 4.0).abs() < 1e-3,
        "{short} {long}"
    );
    assert!(short < long, "staying corrupted longer takes longer");
    assert_eq!(
        rec(&trace(&|_| false)),
        Recovery::Recovered(0.0),
        "shrugged off"
    );

    let mut latch = trace(&|_| false);
    for r in latch.iter_mut().filter(|r| (10.5..12.5).contains(&r.t_s)) {
        r.mode = Mode::SafeHold;
    }
    assert!(
        (secs(rec(&latch)) - 2.5).abs() < 1e-3,
        "a false latch costs its SafeHold"
    );

    let mut lost = trace(&|_| false);
    for r in lost.iter_mut().filter(|r| (10.0..13.0).contains(&r.t_s)) {
        r.nav_error_m = 5.0;
    }
    assert!(
        (secs(rec(&lost)) - 3.0).abs() < 1e-3,
        "navigation error above its p95"
    );

    let never = trace(&|_| true);
    assert_eq!(rec(&never), Recovery::Unrecovered);
    let end = never.last().map(|r| r.t_s + DT).unwrap_or_default();
    assert_eq!(
        restricted_recovery_s(Recovery::Unrecovered, &never, 10.0, DT),
        Some(end - 10.0),
        "an unrecovered fault counts to the episode's end"
    );
    let mut crash = trace(&|t| t < 12.0);
    crash[220].collided = true;
    assert_eq!(rec(&crash), Recovery::CollidedFirst);
    assert_eq!(
        recovery(&trace(&|_| false), 30.0, DT),
        Recovery::FaultNotReached
    );

    let mut home = trace(&|t| t < 12.0);
    home.truncate(250); // on the goal at 12.45 s, 0.5 s into the undisturbed stretch
    home.last_mut().expect("rows").success = true;
    assert!(
        (secs(rec(&home)) - 2.0).abs() < 1e-3,
        "success while undisturbed"
    );
    let mut rushed = trace(&|_| true);
    rushed.truncate(250);
    rushed.last_mut().expect("rows").success = true;
    assert_eq!(
        rec(&rushed),
        Recovery::Unrecovered,
        "success while disturbed"
    );
}

/// SIL-019: a success's final approach runs from the first cycle that ends within 5 m of the
/// goal to the episode's last cycle (a trace closing from 10 m at 1 m/s: in at 4.95 s, on the
/// goal at 9.45 s, 4.5 s), none for any other outcome; the distance at a time is that at the
/// end of the last cycle ending by then (8 m at 2 s), the reset distance before the first.
#[test]
fn sil_019_final_approach_and_onset_distance() {
    assert_eq!(FINAL_APPROACH_M, 5.0);
    let mut rows: Vec<CycleRow> = (0..190u32)
        .map(|c| row(c, 10.0 - (c + 1) as f32 * DT))
        .collect();
    if let Some(last) = rows.last_mut() {
        last.success = true;
    }
    match final_approach_s(Outcome::Success, &rows) {
        Some(t) => assert!((t - 4.5).abs() < 1e-3, "{t}"),
        None => panic!("a success has a final approach"),
    }
    for o in [
        Outcome::Collision,
        Outcome::OutOfWorkspace,
        Outcome::Truncated,
    ] {
        assert_eq!(final_approach_s(o, &rows), None, "{o:?}");
    }
    // A success that never came within 5 m (impossible in flight, so no figure rather than 0).
    let far: Vec<CycleRow> = (0..10u32).map(|c| row(c, 50.0)).collect();
    assert_eq!(final_approach_s(Outcome::Success, &far), None);
    assert!((distance_at(10.0, &rows, 2.0, DT) - 8.0).abs() < 1e-4);
    assert_eq!(distance_at(10.0, &rows, 0.01, DT), 10.0);
}

/// SIL-016: the report folder holds the markdown table, the CSVs and both figures as PNG.
#[test]
fn sil_016_report_folder_written() {
    let mut sil = config(2, blackout_at(1.2, 0.5));
    sil.record_figures = true;
    let cfg = CampaignConfig {
        methods: vec![Method::MpcFdir],
        episodes: 1,
        seed: 9,
        fault_kinds: None,
        sil,
        weights_dir: tmp("weights-none3"),
        parallel: false,
    };
    let r = run_campaign(&cfg, &|_| {}).expect("campaign runs");
    let out = tmp("report");
    let files =
        report::write_report(&r, &out, 1, report::TelemetryFormat::Csv).expect("report written");
    for name in [
        "summary.md",
        "summary.csv",
        "episodes.csv",
        "telemetry.csv",
        "trajectory_mpc-fdir.png",
        "anomaly_heatmap_mpc-fdir.png",
    ] {
        let p = out.join(name);
        assert!(files.contains(&p), "{name} listed");
        let bytes = std::fs::read(&p).expect("file exists");
        if name.ends_with(".png") {
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{name} is a PNG");
        } else {
            assert!(bytes.len() > 50, "{name} has content");
        }
    }
    let md = std::fs::read_to_string(out.join("summary.md")).expect("markdown");
    assert!(md.contains("| mpc-fdir |"));
    let _ = std::fs::remove_dir_all(&out);
}

/// SIL-017: a learned policy from `aeronav-models` flies through the SIL when its weights are in
/// the weights folder (an untrained small vanilla-PPO agent here: the wiring, not the skill); an
/// agent with a VAE but no calibration, and weights that do not fit the plant's sensors, are
/// typed errors.
#[test]
fn sil_017_learned_policy_flies_from_weights_folder() {
    use models::config::{AgentConfig, Preset};
    use models::Agent;
    let dir = tmp("weights-learned");
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let ppo = Agent::new_inference(&AgentConfig::vanilla_ppo(Preset::Small), 11).expect("agent");
    ppo.save(&Method::PpoCnn.weights_path(&dir)).expect("saved");
    let ta = Agent::new_inference(&AgentConfig::ta_ppo(Preset::Small), 12).expect("agent");
    ta.save(&Method::TaPpo.weights_path(&dir)).expect("saved");

    let mut cfg = config(2, FaultConfig::none());
    cfg.stack.weights_dir = dir.clone();
    let ep = run_episode(Method::PpoCnn, &cfg, 4).expect("ppo-cnn flies");
    assert_eq!(ep.rows.len(), 40);
    assert!(
        ep.rows.iter().all(|r| r.policy_status == 0),
        "inference Ok every cycle"
    );
    let flown: Vec<_> = ep.rows.iter().filter(|r| r.mode == Mode::Nominal).collect();
    assert!(
        !flown.is_empty() && flown.iter().all(|r| r.source == 1),
        "π_θ flies in Nominal"
    );
    assert!(flown
        .iter()
        .any(|r| r.command.to_array().iter().any(|a| *a != 0.0)));

    match run_episode(Method::TaPpo, &cfg, 4) {
        Err(sim_harness::sil::SilError::Method(MethodError::CalibrationMissing {
            method, ..
        })) => {
            assert_eq!(method, "ta-ppo")
        }
        other => panic!(
            "expected CalibrationMissing, got {:?}",
            other.map(|e| e.rows.len())
        ),
    }
    let mut paper = SilConfig::evaluation(EnvConfig::paper());
    paper.stack.weights_dir = dir.clone();
    match run_episode(Method::PpoCnn, &paper, 4) {
        Err(sim_harness::sil::SilError::Method(MethodError::LoadFailed { reason, .. })) => {
            assert!(reason.contains("--sensors"), "{reason}")
        }
        other => panic!("expected LoadFailed, got {:?}", other.map(|e| e.rows.len())),
    }
    let _ = std::fs::remove_dir_all(&dir);
}
