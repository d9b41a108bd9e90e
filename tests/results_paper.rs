//! `aeronav paper` and docs/results.md: RES-001 onwards. Tiny campaigns (2–4 episodes
//! of 3–10 s, faults early) so the suite stays fast.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use report::paper::{self, paired, PaperInputs, Provenance};
use report::stats::{bootstrap_mean, bootstrap_mean_with, wilson, Interval};
use sim_harness::sil::campaign::run_campaign_part;
use sim_harness::sil::metrics::{percentile, recovery, restricted_recovery_s, Recovery};
use sim_harness::sil::spec::CampaignSpec;
use sim_harness::sil::{record, Method};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aeronav-paper-{}-{name}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    d
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

/// RES-001: Wilson score intervals equal hand-computed values (z = 1.96):
/// 8/10 → [0.4902, 0.9433], 0/10 → [0, 0.2775], 10/10 → [0.7225, 1], 1/2 → [0.0945, 0.9055].
#[test]
fn res_001_wilson_interval_matches_hand_computed() {
    for (k, n, lo, hi) in [
        (8, 10, 0.490_162, 0.943_318),
        (0, 10, 0.0, 0.277_533),
        (10, 10, 0.722_467, 1.0),
        (1, 2, 0.094_531, 0.905_469),
        (45, 50, 0.786_398, 0.956_524),
    ] {
        let i = wilson(k, n).expect("n > 0");
        assert!(close(i.value, k as f64 / n as f64, 1e-12));
        assert!(
            close(i.lo, lo, 1e-6) && close(i.hi, hi, 1e-6),
            "{k}/{n}: {i:?}"
        );
    }
    assert_eq!(wilson(0, 0), None);
    assert_eq!(wilson(3, 2), None);
}

/// RES-002: the percentile bootstrap of a mean, against values computed by hand: one value gives
/// a point; for {0, 1} the resampled means are 0, ½, 1 with probabilities ¼, ½, ¼, so the 2.5%
/// and 97.5% points are 0 and 1; for {0, 1, 2, 3, 10} the interval matches the exact bootstrap
/// distribution (all 5⁵ resamples enumerated) to within one atom (0.2) at each end. A fixed seed
/// gives the same interval every time.
#[test]
fn res_002_bootstrap_interval_matches_hand_computed() {
    assert_eq!(
        bootstrap_mean(&[3.5]),
        Some(Interval {
            value: 3.5,
            lo: 3.5,
            hi: 3.5
        })
    );
    assert_eq!(
        bootstrap_mean(&[0.0, 1.0]),
        Some(Interval {
            value: 0.5,
            lo: 0.0,
            hi: 1.0
        })
    );
    assert_eq!(bootstrap_mean(&[]), None);
    let xs = [0.0, 1.0, 2.0, 3.0, 10.0];
    let mut exact = Vec::with_capacity(3125);
    for a in 0..5usize.pow(5) {
        let mut code = a;
        let mut sum = 0.0;
        for _ in 0..5 {
            sum += xs[code % 5];
            code /= 5;
        }
        exact.push(sum / 5.0);
    }
    exact.sort_by(f64::total_cmp);
    let q = |p: f64| exact[((p * 3125.0).ceil() as usize).max(1) - 1];
    let i = bootstrap_mean(&xs).expect("data");
    assert!(close(i.value, 3.2, 1e-12));
    assert!(close(i.lo, q(0.025), 0.2 + 1e-9), "{i:?} vs {}", q(0.025));
    assert!(close(i.hi, q(0.975), 0.2 + 1e-9), "{i:?} vs {}", q(0.975));
    assert_eq!(bootstrap_mean(&xs), Some(i), "fixed seed");
    assert_ne!(
        bootstrap_mean_with(&xs, 2000, 1),
        bootstrap_mean_with(&xs, 2000, 2),
        "the seed is used"
    );
}

fn tiny_spec() -> CampaignSpec {
    CampaignSpec {
        methods: vec!["mpc".into(), "mpc-fdir".into(), "ta-ppo".into()],
        max_steps: Some(60),
        fault_onset_s: Some((0.5, 1.5)),
        fault_duration_s: Some((0.5, 1.0)),
        ..CampaignSpec::new(2, 21)
    }
}

/// One episode as read from its telemetry CSV and record JSON by the test itself.
struct Flown {
    success: bool,
    collided: bool,
    collision_near_fault: bool,
    recovery: Option<Recovery>,
    /// The restricted recovery time: to the episode's end when unrecovered.
    recovery_s: Option<f32>,
    /// Distance to the goal at the end of the last cycle ending by the onset.
    onset_distance_m: Option<f32>,
    /// A success's seconds from the first cycle within 5 m of the goal to its last.
    final_approach_s: Option<f32>,
    fault: Option<String>,
    latency: Vec<f32>,
}

fn from_disk(dir: &Path, seed: u64) -> Flown {
    let csv = fs::read_to_string(dir.join(format!("{seed}.csv"))).expect("telemetry");
    let rows: Vec<_> = csv
        .lines()
        .skip(1)
        .map(|l| record::parse_row(l).expect("row").2)
        .collect();
    let json: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(dir.join(format!("{seed}.json"))).expect("json"))
            .expect("valid json");
    let reset = &json["reset"];
    let v3 =
        |v: &serde_json::Value| -> [f64; 3] { [0, 1, 2].map(|i| v[i].as_f64().expect("number")) };
    let (s, g) = (v3(&reset["start_m"]), v3(&reset["goal_m"]));
    let d0 = ((s[0] - g[0]).powi(2) + (s[1] - g[1]).powi(2) + (s[2] - g[2]).powi(2)).sqrt() as f32;
    let event = reset["faults"].get(0);
    let onset = event.map(|e| e["onset_s"].as_f64().expect("onset") as f32);
    let collided = rows.iter().any(|r| r.collided);
    let success = rows.last().is_some_and(|r| r.success);
    Flown {
        success,
        onset_distance_m: onset.map(|o| {
            rows.iter()
                .take_while(|r| r.t_s + 0.05 <= o + 1e-4)
                .last()
                .map_or(d0, |r| r.distance_m)
        }),
        final_approach_s: rows
            .iter()
            .find(|r| r.distance_m <= 5.0)
            .filter(|_| success)
            .and_then(|first| Some(rows.last()?.t_s - first.t_s)),
        collided,
        collision_near_fault: onset.is_some_and(|o| {
            rows.iter()
                .any(|r| r.collided && r.t_s + 0.05 >= o && r.t_s + 0.05 <= o + 2.0)
        }),
        recovery: onset.map(|o| recovery(&rows, o, 0.05)),
        recovery_s: onset
            .and_then(|o| restricted_recovery_s(recovery(&rows, o, 0.05), &rows, o, 0.05)),
        fault: event.map(|e| e["kind"].as_str().expect("kind").to_string()),
        latency: json["latency_us"]
            .as_array()
            .expect("latencies")
            .iter()
            .map(|x| x.as_f64().expect("number") as f32)
            .collect(),
    }
}

fn pct(i: Interval) -> String {
    format!(
        "{:.1} [{:.1}, {:.1}]",
        100.0 * i.value,
        100.0 * i.lo,
        100.0 * i.hi
    )
}

fn secs(i: Interval) -> String {
    format!("{:.2} [{:.2}, {:.2}]", i.value, i.lo, i.hi)
}

fn row_of<'a>(md: &'a str, section: &str, first_cells: &str) -> &'a str {
    let start = md
        .find(section)
        .unwrap_or_else(|| panic!("section {section}"));
    md[start..]
        .lines()
        .find(|l| l.starts_with(first_cells))
        .unwrap_or_else(|| panic!("row {first_cells} in {section}"))
}

/// RES-003: the report generator on a tiny campaign (2 episodes; mpc and mpc-fdir fly, ta-ppo
/// has no weights) writes docs/results.md with every table and section and both figures as PNG,
/// and the tables' numbers equal the metrics recomputed here from the telemetry files on disk
/// (success and its Wilson interval, recovery and its bootstrap interval, collisions within 2 s of
/// a fault, per-fault-type rows, latency percentiles).
#[test]
fn res_003_results_page_tables_equal_metrics_recomputed_from_telemetry() {
    let work = tmp("work");
    let weights = tmp("weights");
    let spec = tiny_spec();
    let cfg = spec.config(&weights, true).expect("spec");
    let store = work.join("episodes");
    let result = run_campaign_part(&cfg, 0..2, Some(&store), &|_| {}).expect("campaign");
    let fig4 = paper::fig4_episode(Method::MpcFdir, &cfg.effective_sil(), 21, [0.5, 1.2, 2.0])
        .expect("fig 4 flies");
    assert_eq!(fig4.reset.faults.len(), 3, "three scripted faults");
    // The scripted schedule reaches the plant: the LiDAR is dark from 0.5 s for the 4 s blackout.
    let lidar_dark: Vec<bool> = fig4.rows.iter().map(|r| r.faulted[0]).collect();
    assert!(!lidar_dark[..9].iter().any(|&d| d) && lidar_dark[10..].iter().all(|&d| d));
    let inputs = PaperInputs {
        result: &result,
        threads: 2,
        fig4: Some(&fig4),
        weights_dir: &weights,
        latency_md: Some(
            "x\n<!-- latency-table:begin -->\n| small | 1 | 9 | 0.4 / 4.5 / 4.9 |\n<!-- latency-table:end -->\n"
                .into(),
        ),
        reliability_md: Some(
            "y\n<!-- seu-table:begin -->\n| no upset | 83 |\n<!-- seu-table:end -->\nz\n".into(),
        ),
        fig3_present: false,
        provenance: Provenance {
            machine: "test".into(),
            commit: "abc".into(),
            commands: vec!["aeronav paper".into()],
            ..Provenance::default()
        },
    };
    let out = tmp("out");
    let md_path = out.join("results.md");
    let files = paper::write_results(&inputs, &md_path, &out.join("figures")).expect("written");
    for name in [
        "figures/fig1_trajectory.png",
        "figures/fig4_multifault_heatmap.png",
    ] {
        let p = out.join(name);
        assert!(files.contains(&p), "{name} listed");
        let b = fs::read(&p).expect("figure");
        assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "{name} is a PNG");
    }
    let md = fs::read_to_string(&md_path).expect("results.md");
    for section in [
        "## Table I",
        "## Table II",
        "![Fig. 1](figures/fig1_trajectory.png)",
        "**Fig. 3** (convergence): no plot",
        "![Fig. 4](figures/fig4_multifault_heatmap.png)",
        "## Per fault type",
        "## Recovery and the final approach (ours)",
        "## ta-ppo's recovery against each method's, seed by seed (ours)",
        "ta-ppo did not fly in this campaign, so there is nothing to pair.",
        "[`eval/results-episodes.csv`](eval/results-episodes.csv)",
        "## Collisions within 2 s of a fault",
        "## Latency breakdown",
        "| small | 1 | 9 | 0.4 / 4.5 / 4.9 |",
        "| paper, Jetson Orin NX, ms | 16.1 | 4.8 | 2.5 | 23.4 |",
        "## Radiation upsets (ours)",
        "| no upset | 83 |",
        "## What each learned row is",
        "## Detection (methods with a fault module)",
        "Seeds: the page's base is fixed",
        "## Discussion",
        "## Provenance",
        "- commit: abc",
    ] {
        assert!(md.contains(section), "missing {section}");
    }
    // The detection table has mpc-fdir's rows (a fault module), none of mpc's.
    assert!(row_of(&md, "## Detection", "| mpc-fdir |").contains(" / "));
    assert!(!md
        .split("## Detection")
        .nth(1)
        .and_then(|t| t.split("\n## ").next())
        .is_some_and(|t| t.contains("| mpc |")));
    assert!(row_of(&md, "## Table I", "| ta-ppo |")
        .contains("no weights (make with `aeronav train --method ta-ppo"));
    assert!(row_of(&md, "## Table II", "| ta-ppo-no-vit |").contains("| 83.6 |"));
    // The discussion names the methods that did not fly (and only then says so).
    let coverage = row_of(&md, "## Discussion", "- **Coverage.**");
    assert!(
        coverage.contains(" Not flown: ") && coverage.contains("ta-ppo"),
        "{coverage}"
    );
    assert!(row_of(&md, "## Table I", "| mpc |").contains("| 71.4 |"));

    // The per-episode CSV beside the page: one row per episode of each method that flew.
    let csv_path = out.join("eval/results-episodes.csv");
    assert!(files.contains(&csv_path), "the episodes CSV is listed");
    let csv = fs::read_to_string(&csv_path).expect("episodes CSV");
    let header: Vec<&str> = csv.lines().next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let csv_rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(csv_rows.len(), 4, "2 episodes of mpc and of mpc-fdir");
    let mut recovered_by: HashMap<(String, u64), Option<f32>> = HashMap::new();

    for (method, paper_cells) in [("mpc", "| 71.4 |"), ("mpc-fdir", "| — (ours) |")] {
        let dir = store.join(method);
        let eps: Vec<Flown> = (21..23).map(|s| from_disk(&dir, s)).collect();
        for (seed, e) in (21u64..).zip(&eps) {
            let row = csv_rows
                .iter()
                .find(|r| r[0] == method && r[col("seed")] == seed.to_string())
                .unwrap_or_else(|| panic!("{method} {seed} in the CSV"));
            // The CSV writes an f32's shortest decimal, which reads back as the same f32.
            let want = match e.recovery {
                Some(Recovery::Recovered(t)) => Some(t),
                _ => None,
            };
            let got = row[col("recovery_s")].parse::<f32>().ok();
            assert_eq!(got, e.recovery_s, "{method} {seed} recovery_s (restricted)");
            let reached = matches!(e.recovery, Some(r) if r != Recovery::FaultNotReached);
            let d = row[col("onset_distance_m")].parse::<f32>().ok();
            let want_d = e.onset_distance_m.filter(|_| reached);
            assert_eq!(d, want_d, "{method} {seed} onset_distance_m");
            if reached {
                recovered_by.insert((method.to_string(), seed), want);
            }
        }
        let n = eps.len();
        let succ = eps.iter().filter(|e| e.success).count();
        let rec: Vec<f64> = eps
            .iter()
            .filter_map(|e| e.recovery_s.map(f64::from))
            .collect();
        let recovered = eps
            .iter()
            .filter(|e| matches!(e.recovery, Some(Recovery::Recovered(_))))
            .count();
        let mut sorted: Vec<f32> = eps.iter().filter_map(|e| e.recovery_s).collect();
        sorted.sort_by(f32::total_cmp);
        let median = if sorted.is_empty() {
            "—".to_string()
        } else {
            format!("{:.2}", percentile(&sorted, 0.5))
        };
        let reached = eps
            .iter()
            .filter(|e| matches!(e.recovery, Some(r) if r != Recovery::FaultNotReached))
            .count();
        let mut lat: Vec<f32> = eps.iter().flat_map(|e| e.latency.iter().copied()).collect();
        lat.sort_by(f32::total_cmp);
        let row = row_of(&md, "## Table I", &format!("| {method} |"));
        let want = format!(
            "| {method} | {} {paper_cells} {} ({recovered}/{reached}; {median}) |",
            pct(wilson(succ, n).expect("episodes")),
            bootstrap_mean(&rec).map_or("—".into(), secs),
        );
        assert!(row.starts_with(&want), "{row}\nwant {want}");
        let lat_cell = format!(
            "| {:.2} / {:.2} |",
            percentile(&lat, 0.5) / 1000.0,
            percentile(&lat, 0.99) / 1000.0
        );
        assert!(row.contains(&lat_cell), "{row} lacks {lat_cell}");

        // The final-approach row: successes, their median approach, and the faults split by
        // the distance at the onset (the tiny campaign's faults fire ~100 m out).
        let mut approach: Vec<f32> = eps.iter().filter_map(|e| e.final_approach_s).collect();
        approach.sort_by(f32::total_cmp);
        let fired = |e: &&Flown| matches!(e.recovery, Some(r) if r != Recovery::FaultNotReached);
        let near = eps
            .iter()
            .filter(fired)
            .filter(|e| e.onset_distance_m.is_some_and(|d| d <= 5.0))
            .count();
        let arow = row_of(
            &md,
            "## Recovery and the final approach",
            &format!("| {method} |"),
        );
        let want = format!(
            "| {method} | {} | {} | {reached} | {near} |",
            approach.len(),
            if approach.is_empty() {
                "—".to_string()
            } else {
                format!("{:.1}", percentile(&approach, 0.5))
            }
        );
        assert!(arow.starts_with(&want), "{arow}\nwant {want}");

        let coll = eps.iter().filter(|e| e.collided).count();
        let near = eps
            .iter()
            .filter(|e| e.collided && e.collision_near_fault)
            .count();
        let crow = row_of(&md, "## Collisions", &format!("| {method} |"));
        assert!(
            crow.contains(&format!("| {n} | {coll} | {near} |")),
            "{crow}"
        );

        let mut by_kind: HashMap<String, Vec<&Flown>> = HashMap::new();
        for e in &eps {
            by_kind
                .entry(e.fault.clone().expect("a fault each"))
                .or_default()
                .push(e);
        }
        for (kind, es) in by_kind {
            let k = es.iter().filter(|e| e.success).count();
            let frow = row_of(&md, "## Per fault type", &format!("| {method} | {kind} |"));
            assert!(
                frow.contains(&format!("| {} |", pct(wilson(k, es.len()).expect("n")))),
                "{frow}"
            );
        }
    }
    // The paired table, with mpc as the reference (ta-ppo has no weights here): its mpc-fdir
    // row counts the seeds both reached and both recovered as read from the telemetry.
    let both_reached = (21u64..23)
        .filter(|&seed| {
            ["mpc", "mpc-fdir"]
                .iter()
                .all(|m| recovered_by.contains_key(&(m.to_string(), seed)))
        })
        .collect::<Vec<_>>();
    let both_recovered = both_reached
        .iter()
        .filter(|&&seed| {
            ["mpc", "mpc-fdir"]
                .iter()
                .all(|m| recovered_by[&(m.to_string(), seed)].is_some())
        })
        .count();
    let table = paired::paired_table(&result, Method::Mpc, 0.05);
    let want = format!(
        "| mpc-fdir | yes | {} | {both_recovered} |",
        both_reached.len()
    );
    assert!(
        table.lines().any(|l| l.starts_with(&want)),
        "{table}\nwant {want}"
    );
    assert!(
        !table.contains("| mpc | no |"),
        "the reference is not paired with itself"
    );
    let _ = fs::remove_dir_all(&work);
    let _ = fs::remove_dir_all(&out);
}

fn paper_cmd(work: &Path, out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_aeronav"));
    c.args([
        "paper",
        "--episodes",
        "4",
        "--methods",
        "mpc",
        "--seed",
        "3",
    ])
    .args(["--max-steps", "160"])
    .arg("--work")
    .arg(work)
    .arg("--out")
    .arg(out.join("results.md"))
    .arg("--figures")
    .arg(out.join("figures"))
    .arg("--weights")
    .arg(out.join("no-weights"));
    c
}

/// Everything of results.md that does not depend on the wall clock: the sections up to the
/// latency breakdown, with Table I's measured latency cell blanked.
fn deterministic_part(md: &str) -> String {
    let end = md.find("## Latency breakdown").expect("latency section");
    md[..end]
        .lines()
        .map(|l| {
            if l.starts_with("| mpc |") {
                let mut c: Vec<&str> = l.split('|').collect();
                let n = c.len();
                c[n - 3] = " * ";
                c.join("|")
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn jsons(dir: &Path) -> usize {
    fs::read_dir(dir).map_or(0, |d| {
        d.filter_map(Result::ok)
            .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
            .count()
    })
}

/// RES-004: `aeronav paper` killed mid-campaign and started again with the same run folder
/// finishes into the same results as a straight run: the episodes finished before the kill are
/// read back (the page says how many), the rest are flown, and every flight equals the straight
/// run's.
#[test]
fn res_004_killed_then_restarted_paper_run_equals_a_straight_run() {
    let (w1, o1) = (tmp("straight-work"), tmp("straight-out"));
    let st = paper_cmd(&w1, &o1).output().expect("runs");
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );

    let (w2, o2) = (tmp("killed-work"), tmp("killed-out"));
    let mut child = paper_cmd(&w2, &o2).spawn().expect("spawns");
    let eps = w2.join("episodes/mpc");
    let t0 = Instant::now();
    while jsons(&eps) == 0 && t0.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill().expect("killed");
    let _ = child.wait();
    let done = jsons(&eps);
    assert!((1..4).contains(&done), "killed after {done} of 4 episodes");
    assert!(
        !o2.join("results.md").exists(),
        "killed before writing the page"
    );

    let again = paper_cmd(&w2, &o2).output().expect("restarts");
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    let (a, b) = (
        fs::read_to_string(o1.join("results.md")).expect("straight page"),
        fs::read_to_string(o2.join("results.md")).expect("restarted page"),
    );
    assert_eq!(deterministic_part(&a), deterministic_part(&b));
    assert!(
        b.contains(&format!(
            "{} episodes flown now, {done} read back",
            4 - done
        )),
        "provenance counts the resumed episodes"
    );
    for seed in 3..7u64 {
        let x = record::read(&w1.join("episodes/mpc"), seed)
            .expect("read")
            .expect("straight");
        let y = record::read(&eps, seed).expect("read").expect("resumed");
        assert!(x.episode.same_flight(&y.episode), "seed {seed}");
    }
    for d in [w1, o1, w2, o2] {
        let _ = fs::remove_dir_all(d);
    }
}

/// RES-006: `aeronav paper --write-manifests` puts what the campaign measured of a learned
/// method into its manifest's `evaluation` field: the outcome counts and success rate equal the
/// campaign's metrics, the digests name the files that flew, every training field is kept, a
/// method without a manifest is left alone, a second write gives the same bytes, and a manifest
/// that is not a JSON object is refused and left as it was.
#[test]
fn res_006_manifest_evaluation_is_the_campaigns_figures_of_those_files() {
    use sim_harness::sil::executive::Outcome;
    let weights = tmp("manifest-weights");
    fs::create_dir_all(&weights).expect("dir");
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/weights");
    for f in [
        "ta-ppo.safetensors",
        "ta-ppo.calibration.json",
        "ta-ppo.manifest.json",
    ] {
        fs::copy(shipped.join(f), weights.join(f)).expect("copy the shipped files");
    }
    let manifest = weights.join("ta-ppo.manifest.json");
    let mut before: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(&manifest).expect("read")).expect("json");
    // The shipped manifest may carry an evaluation already: the one written here replaces it.
    before
        .as_object_mut()
        .expect("object")
        .remove(paper::MANIFEST_EVALUATION);
    let spec = CampaignSpec {
        methods: vec!["mpc".into(), "ta-ppo".into()],
        ..tiny_spec()
    };
    let cfg = spec.config(&weights, true).expect("spec");
    let result = run_campaign_part(&cfg, 0..2, None, &|_| {}).expect("campaign");
    let inputs = PaperInputs {
        result: &result,
        threads: 1,
        fig4: None,
        weights_dir: &weights,
        latency_md: None,
        reliability_md: None,
        fig3_present: false,
        provenance: Provenance {
            machine: "test".into(),
            commit: "abc".into(),
            date: "today".into(),
            ..Provenance::default()
        },
    };
    let invocation = serde_json::json!({ "subcommand": "paper", "config": { "x": true } });
    let written = paper::write_manifest_evaluations(&inputs, &invocation).expect("written");
    assert_eq!(written, vec![manifest.clone()], "mpc has no manifest");
    let bytes = fs::read(&manifest).expect("read");
    let after: serde_json::Value = serde_json::from_slice(&bytes).expect("json");

    let run = result
        .methods
        .iter()
        .find(|m| m.method == Method::TaPpo)
        .and_then(|m| m.status.as_ref().ok())
        .expect("ta-ppo flew");
    let n = |o: Outcome| run.metrics.iter().filter(|x| x.outcome == o).count();
    let ev = &after[paper::MANIFEST_EVALUATION];
    assert_eq!(ev["episodes"], 2);
    assert_eq!(ev["first_seed"], 21);
    assert_eq!(ev["run"], invocation);
    assert_eq!(ev["commit"], "abc");
    assert_eq!(ev["collided"], n(Outcome::Collision));
    assert_eq!(ev["truncated"], n(Outcome::Truncated));
    assert_eq!(ev["out_of_workspace"], n(Outcome::OutOfWorkspace));
    let pct = ev["success_pct"].as_f64().expect("a rate");
    assert!(close(pct, 50.0 * n(Outcome::Success) as f64, 1e-9), "{pct}");
    let per_fault: u64 = ev["per_fault"]
        .as_object()
        .expect("per fault")
        .values()
        .map(|v| v["episodes"].as_u64().expect("count"))
        .sum();
    assert_eq!(per_fault, 2, "every episode has one fault");
    let fnv = |f: &str| {
        let b = fs::read(weights.join(f)).expect("file");
        format!("{:016x}", sim_harness::sil::spec::fnv1a64(&b))
    };
    assert_eq!(ev["weights_fnv1a64"], fnv("ta-ppo.safetensors"));
    assert_eq!(ev["calibration_fnv1a64"], fnv("ta-ppo.calibration.json"));
    assert_eq!(
        ev["flight_key"],
        sim_harness::sil::spec::flight_key(&cfg, Method::TaPpo)
    );
    let mut kept = after.clone();
    kept.as_object_mut()
        .expect("object")
        .remove(paper::MANIFEST_EVALUATION);
    assert_eq!(kept, before, "the training fields are kept");

    paper::write_manifest_evaluations(&inputs, &invocation).expect("again");
    assert_eq!(
        fs::read(&manifest).expect("read"),
        bytes,
        "replaced, not appended"
    );

    fs::write(&manifest, "[1, 2]").expect("write");
    assert!(paper::write_manifest_evaluations(&inputs, &invocation).is_err());
    assert_eq!(fs::read_to_string(&manifest).expect("read"), "[1, 2]");
    fs::remove_dir_all(&weights).ok();
}
