//! Property tests of the mode logic over random input sequences (FSW-020..FSW-029, FSW-050).
//!
//! Each case draws a core configuration and a sequence of cycle inputs built from *segments*
//! (runs of clean or anomalous scores, healthy or failing inference and MPC), with ground commands
//! and NaN/infinite values sprinkled in, then drives a `FlightCore` through it and checks the
//! properties below on every cycle. A failing case shrinks to a short list of segments printed as
//! one line each.
//!
//! The allowed transitions are read from `docs/modes.md`, not from the code, so that the property
//! "only table transitions" checks the implementation against the documented table.

use std::cell::Cell;
use std::collections::HashSet;
use std::fmt;

use fsw::icd::{
    opcode, ActuatorCommand, CommandSource, CycleInputs, CycleOutputs, GroundCommandWire,
    InferenceStatus, MpcStatus, TelemetryFrame,
};
use fsw::latch::{LatchConfig, TauCalibration};
use fsw::modes::{ModeConfig, TRANSITIONS};
use fsw::rate_groups::Clock;
use fsw::{CoreConfig, FlightCore, Mode};
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use proptest::test_runner::FileFailurePersistence;

/// Cases per property; CI runs at least 10,000 (override with PROPTEST_CASES).
fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10_000)
}

struct SimClock(Cell<u64>);
impl Clock for SimClock {
    fn now_us(&self) -> u64 {
        let t = self.0.get();
        self.0.set(t + 1_000);
        t
    }
}

/// The anomaly score of a segment's samples, relative to τ.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Score {
    Clean,
    Above,
    NaN,
    Inf,
}

/// A run of cycles with the same character.
#[derive(Clone)]
struct Segment {
    len: u8,
    score: Score,
    /// Scores arrive every cycle, or every other cycle (perception at 10 Hz).
    every_other: bool,
    policy_status: u8,
    policy: [f32; 6],
    mpc_status: u8,
    mpc: [f32; 6],
    safe: [f32; 6],
    /// A ground command on the segment's first cycle.
    ground: (u8, u8),
}

impl fmt::Debug for Segment {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = match self.score {
            Score::Clean => "clean",
            Score::Above => "ABOVE",
            Score::NaN => "NaN",
            Score::Inf => "inf",
        };
        write!(
            f,
            "{}x score={s}{} policy={}:{:?} mpc={}:{:?} safe={:?} ground={:?}",
            self.len,
            if self.every_other { "/2" } else { "" },
            self.policy_status,
            self.policy,
            self.mpc_status,
            self.mpc,
            self.safe,
            self.ground
        )
    }
}

fn component() -> impl Strategy<Value = f32> {
    prop_oneof![
        8 => -1.0f32..1.0,
        2 => -5.0f32..5.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
    ]
}

fn action() -> impl Strategy<Value = [f32; 6]> {
    prop_oneof![
        4 => (-1.0f32..1.0).prop_map(|x| [x, -x, x / 2.0, 0.0, x, -x / 3.0]),
        1 => prop::array::uniform6(component()),
    ]
}

fn ground() -> impl Strategy<Value = (u8, u8)> {
    prop_oneof![
        20 => Just((opcode::NONE, 0)),
        2 => Just((opcode::INHIBIT, 0)),
        3 => Just((opcode::RESUME, 0)),
        4 => (0u8..6).prop_map(|m| (opcode::FORCE_MODE, m)),
        1 => Just((opcode::CLEAR_THROTTLES, 0)),
        1 => (5u8..=255).prop_map(|op| (op, 0)),
    ]
}

fn segment() -> impl Strategy<Value = Segment> {
    (
        1u8..40,
        prop_oneof![6 => Just(Score::Clean), 4 => Just(Score::Above), 1 => Just(Score::NaN), 1 => Just(Score::Inf)],
        any::<bool>(),
        prop_oneof![8 => Just(0u8), 2 => Just(1u8), 2 => Just(2u8), 1 => 3u8..=255],
        action(),
        prop_oneof![6 => Just(0u8), 4 => 1u8..5, 1 => 5u8..=255],
        action(),
        action(),
        ground(),
    )
        .prop_map(
            |(len, score, every_other, policy_status, policy, mpc_status, mpc, safe, ground)| {
                Segment {
                    len,
                    score,
                    every_other,
                    policy_status,
                    policy,
                    mpc_status,
                    mpc,
                    safe,
                    ground,
                }
            },
        )
}

/// A random valid configuration, timing kept short so that escalation and lockout happen often.
fn config() -> impl Strategy<Value = CoreConfig> {
    (
        1u8..=5,
        0u8..=4,
        1u32..=8,
        0u32..=6,
        0u32..=8,
        1u32..=20,
        0u32..=30,
    )
        .prop_map(|(n, extra_m, k, boot, dwell, escalate, lockout)| {
            let m = n + extra_m;
            let cal = TauCalibration {
                mu: 1.0,
                sigma: 0.5,
                k: 3.2,
            };
            // Invariant: 1 <= n <= m <= 9 and k >= 1 satisfy LatchConfig::new.
            let latch = LatchConfig::new(cal, [2.6; 4], n, m, k).expect("valid by construction");
            CoreConfig {
                latch,
                modes: ModeConfig {
                    boot_cycles: boot,
                    min_dwell_cycles: dwell,
                    escalate_after_cycles: escalate,
                    mpc_lockout_cycles: lockout,
                },
            }
        })
}

/// Expands segments into per-cycle inputs.
fn expand(cfg: &CoreConfig, segs: &[Segment]) -> Vec<CycleInputs> {
    let tau = cfg.latch.tau();
    let mut out = Vec::new();
    for seg in segs {
        for i in 0..seg.len {
            let cycle = out.len() as u64;
            let overall = match seg.score {
                Score::Clean => tau * 0.5,
                Score::Above => tau * 2.0,
                Score::NaN => f32::NAN,
                Score::Inf => f32::INFINITY,
            };
            let mut inp = CycleInputs {
                time_us: cycle * 50_000,
                scores_fresh: !seg.every_other || i % 2 == 0,
                ..CycleInputs::default()
            };
            inp.scores.overall = overall;
            inp.scores.channel = [overall, tau * 0.1, overall * 0.5, 0.0];
            inp.controllers.policy_status = seg.policy_status;
            inp.controllers.policy = ActuatorCommand::from_array(seg.policy);
            inp.controllers.mpc_status = seg.mpc_status;
            inp.controllers.mpc = ActuatorCommand::from_array(seg.mpc);
            inp.controllers.safe = ActuatorCommand::from_array(seg.safe);
            if i == 0 {
                inp.ground = GroundCommandWire {
                    opcode: seg.ground.0,
                    arg: seg.ground.1,
                };
            }
            out.push(inp);
        }
    }
    out
}

fn run(cfg: CoreConfig, inputs: &[CycleInputs]) -> (Vec<CycleOutputs>, Vec<TelemetryFrame>) {
    let clock = SimClock(Cell::new(0));
    let mut core = FlightCore::new(cfg);
    let mut outs = Vec::with_capacity(inputs.len());
    let mut tlm = Vec::with_capacity(inputs.len());
    for inp in inputs {
        outs.push(core.step(&clock, inp, &mut ()));
        tlm.push(
            *core
                .latest_telemetry()
                .expect("a frame is written every step"),
        );
        assert_eq!(Mode::try_from(outs.last().unwrap().mode), Ok(core.mode()));
    }
    (outs, tlm)
}

/// The transition table as `docs/modes.md` documents it: rows `| from | trigger | to |`.
fn documented_edges() -> HashSet<(String, String, String)> {
    let text = include_str!("../../docs/modes.md");
    let mut edges = HashSet::new();
    let mut in_table = false;
    for line in text.lines() {
        let cells: Vec<&str> = line
            .trim()
            .trim_matches('|')
            .split('|')
            .map(str::trim)
            .collect();
        if cells.len() == 4 && cells[0] == "priority" {
            in_table = true;
            continue;
        }
        if !in_table {
            continue;
        }
        if !line.trim_start().starts_with('|') {
            break;
        }
        if cells.len() == 4 && cells[0].parse::<u32>().is_ok() {
            edges.insert((
                cells[1].to_owned(),
                cells[2].to_owned(),
                cells[3].to_owned(),
            ));
        }
    }
    edges
}

fn mode(code: u8) -> Mode {
    Mode::try_from(code).expect("the core only reports valid mode codes")
}

/// FSW-029: the documented table and the code's table are the same rows.
#[test]
fn fsw_029_docs_table_matches_code() {
    let docs = documented_edges();
    let code: HashSet<(String, String, String)> = TRANSITIONS
        .iter()
        .map(|r| {
            (
                r.from.name().to_owned(),
                format!("{:?}", r.trigger),
                r.to.name().to_owned(),
            )
        })
        .collect();
    assert_eq!(
        docs, code,
        "docs/modes.md and fsw::modes::TRANSITIONS disagree"
    );
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: cases(),
        max_shrink_iters: 20_000,
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct(
            "tests/mode_properties.proptest-regressions",
        ))),
        ..ProptestConfig::default()
    })]

    /// FSW-020, FSW-021, FSW-023..FSW-028, FSW-050: the mode invariants on every cycle.
    #[test]
    fn fsw_020_mode_invariants(cfg in config(), segs in prop::collection::vec(segment(), 1..14)) {
        let inputs = expand(&cfg, &segs);
        let (outs, tlm) = run(cfg, &inputs);
        let edges: HashSet<(Mode, Mode)> = documented_edges()
            .into_iter()
            .map(|(f, _, t)| {
                let by_name = |n: &str| *Mode::ALL.iter().find(|m| m.name() == n).expect("mode name");
                (by_name(&f), by_name(&t))
            })
            .collect();
        let tau = cfg.latch.tau();
        let k = cfg.latch.k_clear() as usize;
        let mut fresh_scores: Vec<f32> = Vec::new();
        let mut prev = Mode::Boot;
        let mut entered = 0usize;
        for (c, (out, inp)) in outs.iter().zip(&inputs).enumerate() {
            if inp.scores_fresh {
                fresh_scores.push(inp.scores.overall);
            }
            let now = mode(out.mode);
            let ground_op = inp.ground.opcode;
            let ground_mode_cmd = ground_op == opcode::INHIBIT || ground_op == opcode::FORCE_MODE
                || ground_op == opcode::RESUME;

            // FSW-050: the command leaving the core is finite and saturated, in every mode.
            for x in out.command.to_array() {
                prop_assert!(x.is_finite() && (-1.0..=1.0).contains(&x), "cycle {c}: command {x}");
            }
            // FSW-051: Boot and Passive fly nothing.
            if matches!(now, Mode::Boot | Mode::Passive) {
                prop_assert_eq!(out.command, ActuatorCommand::ZERO, "cycle {}: thrust in {:?}", c, now);
            }
            // FSW-024: Nominal is never active while the latch is set.
            if now == Mode::Nominal {
                prop_assert!(!out.fault_latched, "cycle {c}: Nominal with latch set");
                prop_assert_eq!(out.source, CommandSource::Policy as u8);
            }
            if now != prev {
                // FSW-021: only table transitions.
                prop_assert!(edges.contains(&(prev, now)), "cycle {c}: {prev:?} -> {now:?} not in the table");
                prop_assert!(out.mode_changed);
                // FSW-025: SafeHold lasts its minimum dwell unless ground ends it.
                if prev == Mode::SafeHold && !ground_mode_cmd {
                    let dwell = c - entered;
                    prop_assert!(dwell >= cfg.modes.min_dwell_cycles as usize,
                        "cycle {c}: SafeHold left after {dwell} cycles");
                }
                // FSW-026: Passive is left only by ground command.
                if prev == Mode::Passive {
                    prop_assert!(ground_op == opcode::RESUME || ground_op == opcode::FORCE_MODE,
                        "cycle {c}: left Passive without ground command (opcode {ground_op})");
                }
                // FSW-027: Nominal is entered only after K clean samples.
                if now == Mode::Nominal {
                    prop_assert!(fresh_scores.len() >= k, "cycle {c}: Nominal after {} samples", fresh_scores.len());
                    let last_k = &fresh_scores[fresh_scores.len() - k..];
                    prop_assert!(last_k.iter().all(|s| *s <= tau),
                        "cycle {c}: Nominal entered with dirty samples {last_k:?}");
                }
                entered = c;
            } else {
                prop_assert!(!out.mode_changed);
            }
            // FSW-060: telemetry reports the decision it accompanies.
            prop_assert_eq!(tlm[c].mode, out.mode);
            prop_assert_eq!(tlm[c].command, out.command);
            prev = now;
        }
    }

    /// FSW-002: identical input sequences give identical output sequences, bit for bit.
    #[test]
    fn fsw_002_deterministic(cfg in config(), segs in prop::collection::vec(segment(), 1..10)) {
        let inputs = expand(&cfg, &segs);
        let (a, ta) = run(cfg, &inputs);
        let (b, tb) = run(cfg, &inputs);
        let bits = |o: &[CycleOutputs]| -> Vec<(u8, u8, [u32; 6])> {
            o.iter().map(|x| (x.mode, x.source, x.command.to_array().map(f32::to_bits))).collect()
        };
        prop_assert_eq!(bits(&a), bits(&b));
        // Telemetry holds NaN scores, which `==` never equates: compare the printed frames, whose
        // float formatting round-trips every non-NaN value exactly.
        prop_assert_eq!(format!("{ta:?}"), format!("{tb:?}"));
    }
}

/// FSW-028: MpcFallback is reached from a long latch, and left for SafeHold when the MPC fails;
/// a directed sequence, so that the property runs above are known to exercise these edges.
#[test]
fn fsw_028_escalation_sequence() {
    let cfg = CoreConfig {
        latch: LatchConfig::default_unit(),
        modes: ModeConfig {
            // At least K (20) so the latch has its K clean samples when Boot ends.
            boot_cycles: 20,
            min_dwell_cycles: 3,
            escalate_after_cycles: 10,
            mpc_lockout_cycles: 50,
        },
    };
    let seg = |len, score, mpc_status| Segment {
        len,
        score,
        every_other: false,
        policy_status: InferenceStatus::Ok as u8,
        policy: [0.5; 6],
        mpc_status,
        mpc: [0.25; 6],
        safe: [0.0, 0.0, 0.0, 0.1, 0.1, 0.1],
        ground: (opcode::NONE, 0),
    };
    let solved = MpcStatus::Solved as u8;
    let segs = [
        seg(30, Score::Clean, solved),
        seg(20, Score::Above, solved),
        seg(1, Score::Above, MpcStatus::OutOfTime as u8),
        seg(5, Score::Above, solved),
    ];
    let inputs = expand(&cfg, &segs);
    let (outs, _) = run(cfg, &inputs);
    let mut timeline: Vec<Mode> = Vec::new();
    for o in &outs {
        let m = mode(o.mode);
        if timeline.last() != Some(&m) {
            timeline.push(m);
        }
    }
    assert_eq!(
        timeline,
        [
            Mode::Boot,
            Mode::Nominal,
            Mode::SafeHold,
            Mode::MpcFallback,
            Mode::SafeHold
        ]
    );
    // The MPC's command was flown in MpcFallback, π_safe's in SafeHold.
    let mpc_cycle = outs
        .iter()
        .find(|o| o.mode == Mode::MpcFallback as u8)
        .unwrap();
    assert_eq!(mpc_cycle.command.to_array(), [0.25; 6]);
    assert_eq!(mpc_cycle.source, CommandSource::Mpc as u8);
}

/// FSW-021: the generator above reaches every row of the table, so the properties are checked on
/// every edge and not only on the easy ones.
#[test]
fn fsw_021_generator_covers_every_row() {
    use fsw::events::EventKind;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

    let mut runner = TestRunner::new_with_rng(
        Config::default(),
        TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]),
    );
    let strategy = (config(), prop::collection::vec(segment(), 1..14));
    let mut seen = HashSet::new();
    for _ in 0..3_000 {
        let (cfg, segs) = strategy
            .new_tree(&mut runner)
            .expect("strategy has no filters")
            .current();
        let clock = SimClock(Cell::new(0));
        let mut core = FlightCore::new(cfg);
        for inp in expand(&cfg, &segs) {
            core.step(&clock, &inp, &mut ());
            while let Some(ev) = core.pop_event() {
                if let EventKind::ModeChanged(t) = ev.kind {
                    seen.insert((t.from, t.trigger, t.to));
                }
            }
        }
    }
    let missing: Vec<_> = TRANSITIONS
        .iter()
        .filter(|r| !seen.contains(&(r.from, r.trigger, r.to)))
        .collect();
    assert!(missing.is_empty(), "rows never exercised: {missing:?}");
}
