//! `docs/results.md`: the paper's Tables I and II, Figs. 1, 3 and 4, per-fault-type
//! figures, collisions near faults and the latency breakdown, regenerated from one evaluation
//! campaign and printed beside the paper's numbers. Every figure in the text is computed here
//! from the campaign's metrics; the discussion only compares those numbers.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use fsw::Mode;

use crate::stats::{bootstrap_mean, wilson, Interval};
use sim_harness::sil::campaign::{CampaignResult, MethodRun};
use sim_harness::sil::error::SilError;
use sim_harness::sil::executive::{EpisodeResult, Outcome};
use sim_harness::sil::metrics::{
    percentile, EpisodeMetrics, Recovery, DETECTION_GRACE_S, FINAL_APPROACH_M,
};
use stack::method::{Method, MethodError};

pub mod paired;

/// The paper's Table I (SPEC §3): method, success %, mean recovery s, timesteps to 800 reward
/// (`None`: not applicable), decision latency ms (Jetson Orin NX).
pub const PAPER_TABLE_I: [(Method, f64, f64, Option<f64>, f64); 4] = [
    (Method::Mpc, 71.4, 5.07, None, 8.7),
    (Method::PpoCnn, 78.1, 3.91, Some(1.73e6), 11.2),
    (Method::SacCnn, 84.7, 2.64, Some(1.51e6), 14.6),
    (Method::TaPpo, 89.2, 1.82, Some(1.24e6), 23.4),
];
/// A Table I row of the paper: success %, recovery s, timesteps to 800, latency ms.
type PaperRowI = (f64, f64, Option<f64>, f64);

/// The paper's Table II (SPEC §3): success % of the full model and its ablations.
pub const PAPER_TABLE_II: [(Method, f64); 5] = [
    (Method::TaPpo, 89.2),
    (Method::TaPpoNoVit, 83.6),
    (Method::TaPpoNoLstm, 86.1),
    (Method::TaPpoNoFdrm, 80.3),
    (Method::TaPpoNoVitNoLstm, 79.4),
];
/// The paper's latency breakdown on a Jetson Orin NX, ms (SPEC §3): ViT, policy, FDRM, total.
pub const PAPER_LATENCY_MS: [(&str, f64); 4] = [
    ("perception (ViT)", 16.1),
    ("policy", 4.8),
    ("detector (FDRM)", 2.5),
    ("total", 23.4),
];
/// The paper's share of the no-fault-module collisions within 2 s of a fault, % (paper §IV).
pub const PAPER_COLLISION_SHARE_NO_FDRM_PCT: f64 = 64.0;
/// The paper's detection latency range, s (SPEC §3).
pub const PAPER_DETECTION_S: (f64, f64) = (0.6, 1.4);
/// Fig. 4's scripted sequence (the paper's §IV-D): LiDAR blackout, IMU bias jump of 0.3 °/s,
/// RGB-D noise with a radiation spike, at these onsets, s.
pub const FIG4_ONSETS_S: [f32; 3] = [20.0, 55.0, 90.0];

/// Where `timesteps_to_800` of a learned method comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum Convergence {
    /// Not a learned method.
    NotApplicable,
    /// No `<method>.manifest.json` beside the weights.
    NoManifest,
    /// The manifest says the moving mean never reached 800.
    NotReached,
    /// Timesteps until the moving mean reached 800.
    Reached(f64),
    /// The manifest is there but unreadable.
    Unreadable(String),
}

/// Reads `timesteps_to_800` from `<weights_dir>/<method>.manifest.json`.
pub fn convergence(method: Method, weights_dir: &Path) -> Convergence {
    if !method.needs_weights() {
        return Convergence::NotApplicable;
    }
    let p = weights_dir.join(format!("{}.manifest.json", method.name()));
    let Ok(text) = fs::read_to_string(&p) else {
        return Convergence::NoManifest;
    };
    match serde_json::from_str::<serde_json::Value>(&text) {
        Ok(v) => match v.get("timesteps_to_800") {
            Some(serde_json::Value::Null) => Convergence::NotReached,
            Some(x) => x.as_f64().map_or_else(
                || Convergence::Unreadable("timesteps_to_800 is not a number".into()),
                Convergence::Reached,
            ),
            None => Convergence::Unreadable("no timesteps_to_800 field".into()),
        },
        Err(e) => Convergence::Unreadable(e.to_string()),
    }
}

/// How and where the numbers were produced.
#[derive(Debug, Clone, Default)]
pub struct Provenance {
    /// CPU, cores, load.
    pub machine: String,
    /// `git rev-parse HEAD` (and whether the tree was dirty).
    pub commit: String,
    /// The commands, one a line.
    pub commands: Vec<String>,
    /// Wall time of the evaluation, s.
    pub wall_s: f64,
    /// Episodes flown in this invocation.
    pub flown: usize,
    /// Episodes read back from the run folder (finished by an earlier invocation).
    pub reused: usize,
    /// UTC date of the run.
    pub date: String,
}

/// Everything `docs/results.md` is written from.
pub struct PaperInputs<'a> {
    /// The evaluation campaign.
    pub result: &'a CampaignResult,
    /// Episodes run at once.
    pub threads: usize,
    /// The Fig. 4 multi-fault episode, and the method that flew it.
    pub fig4: Option<&'a EpisodeResult>,
    /// Weights folder (for the manifests).
    pub weights_dir: &'a Path,
    /// `docs/latency.md`, if present.
    pub latency_md: Option<String>,
    /// `docs/figures/fig3_convergence.png` exists.
    pub fig3_present: bool,
    /// Provenance.
    pub provenance: Provenance,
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

/// Success rate with its Wilson interval.
pub fn success_interval(metrics: &[EpisodeMetrics]) -> Option<Interval> {
    let k = metrics
        .iter()
        .filter(|m| m.outcome == Outcome::Success)
        .count();
    wilson(k, metrics.len())
}

/// The share of recoveries SPEC §4 counts at once, and what it means when there are any.
fn quick_recoveries(quick: usize, n: usize) -> String {
    if quick == 0 {
        format!("None of the {n} recoveries came within 0.5 s of the onset.")
    } else {
        format!(
            "{quick} of {n} recoveries came within 0.5 s of the onset: in those the vehicle kept \
             closing on the goal through the fault, which SPEC §4's definition counts as recovered at once."
        )
    }
}

/// An episode's recovery time, s, if it recovered.
fn recovered_s(m: &EpisodeMetrics) -> Option<f64> {
    match m.recovery {
        Some(Recovery::Recovered(t)) => Some(f64::from(t)),
        _ => None,
    }
}

/// Recovery times of the recovered episodes, s.
pub fn recovery_times(metrics: &[EpisodeMetrics]) -> Vec<f64> {
    metrics.iter().filter_map(recovered_s).collect()
}

fn reached(m: &EpisodeMetrics) -> bool {
    matches!(m.recovery, Some(r) if r != Recovery::FaultNotReached)
}

fn run_of(result: &CampaignResult, method: Method) -> Option<&MethodRun> {
    result
        .methods
        .iter()
        .find(|m| m.method == method)
        .and_then(|m| m.status.as_ref().ok())
}

fn why_not(result: &CampaignResult, method: Method) -> String {
    match result
        .methods
        .iter()
        .find(|m| m.method == method)
        .map(|m| &m.status)
    {
        Some(Err(MethodError::WeightsMissing { command, .. })) => {
            format!("no weights (make with `{command}`)")
        }
        Some(Err(e)) => format!("not flown: {e}"),
        Some(Ok(_)) => String::new(),
        None => "not in this campaign".into(),
    }
}

fn convergence_cell(c: &Convergence) -> String {
    match c {
        Convergence::NotApplicable => "—".into(),
        Convergence::NoManifest => "no manifest".into(),
        Convergence::NotReached => "not reached".into(),
        Convergence::Reached(t) => format!("{:.2}M", t / 1e6),
        Convergence::Unreadable(e) => format!("unreadable manifest ({e})"),
    }
}

/// Table I: one row per method (ours first, then the paper's).
pub fn table_i(inp: &PaperInputs) -> String {
    let mut s = String::from(
        "| method | success % [95% CI] | paper | mean recovery s [95% CI] (recovered/faults) | paper | timesteps to 800 reward | paper | decision latency p50 / p99 ms | paper |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut rows: Vec<(Method, Option<PaperRowI>)> = PAPER_TABLE_I
        .iter()
        .map(|&(m, a, b, c, d)| (m, Some((a, b, c, d))))
        .collect();
    rows.insert(1, (Method::MpcFdir, None));
    for (m, paper) in rows {
        let p = |f: &dyn Fn(PaperRowI) -> String| paper.map_or_else(|| "— (ours)".to_string(), f);
        let conv = convergence_cell(&convergence(m, inp.weights_dir));
        let paper_cells = (
            p(&|r| format!("{:.1}", r.0)),
            p(&|r| format!("{:.2}", r.1)),
            p(&|r| r.2.map_or("—".into(), |t| format!("{:.2}M", t / 1e6))),
            p(&|r| format!("{:.1}", r.3)),
        );
        match run_of(inp.result, m) {
            Some(run) => {
                let rec = recovery_times(&run.metrics);
                let reached = run.metrics.iter().filter(|x| reached(x)).count();
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} ({}/{}) | {} | {} | {} | {:.2} / {:.2} | {} |",
                    m.name(),
                    success_interval(&run.metrics).map_or_else(|| "—".into(), pct),
                    paper_cells.0,
                    bootstrap_mean(&rec).map_or_else(|| "—".into(), secs),
                    rec.len(),
                    reached,
                    paper_cells.1,
                    conv,
                    paper_cells.2,
                    run.summary.latency_p50_ms,
                    run.summary.latency_p99_ms,
                    paper_cells.3
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | | {} | {} | {} | | {} |",
                    m.name(),
                    why_not(inp.result, m),
                    paper_cells.0,
                    paper_cells.1,
                    conv,
                    paper_cells.2,
                    paper_cells.3
                );
            }
        }
    }
    s
}

/// Table II: the ablations' success rates beside the paper's.
pub fn table_ii(inp: &PaperInputs) -> String {
    let mut s = String::from(
        "| variant | success % [95% CI] | paper | Δ vs full, points (ours) | Δ vs full, points (paper) | mean recovery s [95% CI] |\n|---|---|---|---|---|---|\n",
    );
    let full = run_of(inp.result, Method::TaPpo).and_then(|r| success_interval(&r.metrics));
    for &(m, paper) in &PAPER_TABLE_II {
        let d_paper = paper - PAPER_TABLE_II[0].1;
        match run_of(inp.result, m) {
            Some(run) => {
                let i = success_interval(&run.metrics);
                let delta = match (i, full) {
                    (Some(a), Some(f)) if m != Method::TaPpo => {
                        format!("{:+.1}", 100.0 * (a.value - f.value))
                    }
                    _ => "—".into(),
                };
                let _ = writeln!(
                    s,
                    "| {} | {} | {paper:.1} | {delta} | {d_paper:+.1} | {} |",
                    m.name(),
                    i.map_or_else(|| "—".into(), pct),
                    bootstrap_mean(&recovery_times(&run.metrics)).map_or_else(|| "—".into(), secs)
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "| {} | {} | {paper:.1} | | {d_paper:+.1} | |",
                    m.name(),
                    why_not(inp.result, m)
                );
            }
        }
    }
    s
}

/// The episodes of each fault type that has any, in Table I's fault order.
fn by_fault_type(metrics: &[EpisodeMetrics]) -> Vec<(&'static str, Vec<EpisodeMetrics>)> {
    ["blackout", "bias", "noise", "multi"]
        .into_iter()
        .map(|kind| {
            let ms: Vec<EpisodeMetrics> = metrics
                .iter()
                .filter(|x| x.fault == Some(kind))
                .cloned()
                .collect();
            (kind, ms)
        })
        .filter(|(_, ms)| !ms.is_empty())
        .collect()
}

/// Episodes whose fault the fault module detected.
fn detected(ms: &[EpisodeMetrics]) -> usize {
    ms.iter()
        .filter(|x| x.detection_latency_s.is_some())
        .count()
}

/// Per fault type: success and recovery of every method that flew.
pub fn per_fault_table(result: &CampaignResult) -> String {
    let mut s = String::from(
        "| method | fault | episodes | faults reached | success % [95% CI] | mean recovery s [95% CI] (recovered) | unrecovered | collided before recovery | detected |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for m in &result.methods {
        let Ok(run) = &m.status else { continue };
        for (kind, ms) in by_fault_type(&run.metrics) {
            let rec = recovery_times(&ms);
            let count = |r: Recovery| ms.iter().filter(|x| x.recovery == Some(r)).count();
            let reached_n = ms.iter().filter(|x| reached(x)).count();
            let det = if m.method.has_fault_module() {
                format!("{}/{}", detected(&ms), reached_n)
            } else {
                "no fault module".into()
            };
            let _ = writeln!(
                s,
                "| {} | {kind} | {} | {reached_n} | {} | {} ({}) | {} | {} | {det} |",
                m.method.name(),
                ms.len(),
                success_interval(&ms).map_or_else(|| "—".into(), pct),
                bootstrap_mean(&rec).map_or_else(|| "—".into(), secs),
                rec.len(),
                count(Recovery::Unrecovered),
                count(Recovery::CollidedFirst),
            );
        }
    }
    s
}

/// Recovery with the faults of the final approach apart, and how long each method takes over
/// that approach: SPEC §4 asks a recovered vehicle for half its mean pre-fault closing speed,
/// which a braking vehicle does not fly, so such a fault's recovery time is mostly the time
/// left to the goal.
pub fn final_approach_table(result: &CampaignResult) -> String {
    let mut s = format!(
        "| method | successes | {FINAL_APPROACH_M:.0} m to the goal, median s | faults reached | onset within {FINAL_APPROACH_M:.0} m | their mean recovery s (recovered) | the others' mean recovery s (recovered) |\n|---|---|---|---|---|---|---|\n"
    );
    for m in &result.methods {
        let Ok(run) = &m.status else { continue };
        let mut approach: Vec<f32> = run
            .metrics
            .iter()
            .filter_map(|x| x.final_approach_s)
            .collect();
        approach.sort_by(f32::total_cmp);
        let faulted: Vec<&EpisodeMetrics> = run.metrics.iter().filter(|x| reached(x)).collect();
        let (near, far): (Vec<EpisodeMetrics>, Vec<EpisodeMetrics>) = faulted
            .iter()
            .map(|&x| x.clone())
            .partition(|x| x.onset_distance_m.is_some_and(|d| d <= FINAL_APPROACH_M));
        let mean_of = |ms: &[EpisodeMetrics]| {
            let rec = recovery_times(ms);
            if rec.is_empty() {
                "—".to_string()
            } else {
                format!(
                    "{:.2} ({})",
                    rec.iter().sum::<f64>() / rec.len() as f64,
                    rec.len()
                )
            }
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} |",
            m.method.name(),
            approach.len(),
            if approach.is_empty() {
                "—".to_string()
            } else {
                format!("{:.1}", percentile(&approach, 0.5))
            },
            faulted.len(),
            near.len(),
            mean_of(&near),
            mean_of(&far),
        );
    }
    s
}

/// Collisions of a method: (episodes, collisions, of which within 2 s after a fault's onset).
pub fn collisions(run: &MethodRun) -> (usize, usize, usize) {
    let coll = run
        .metrics
        .iter()
        .filter(|m| m.outcome == Outcome::Collision)
        .count();
    let near = run
        .metrics
        .iter()
        .filter(|m| m.outcome == Outcome::Collision && m.collision_after_fault)
        .count();
    (run.metrics.len(), coll, near)
}

fn collision_table(result: &CampaignResult) -> String {
    let mut s = String::from(
        "| method | fault module | episodes | collisions | within 2 s of a fault | share % [95% CI] | collision-near-fault rate % of episodes [95% CI] |\n|---|---|---|---|---|---|---|\n",
    );
    for m in &result.methods {
        let Ok(run) = &m.status else {
            let _ = writeln!(
                s,
                "| {} | {} | {} | | | | |",
                m.method.name(),
                if m.method.has_fault_module() {
                    "yes"
                } else {
                    "no"
                },
                why_not(result, m.method)
            );
            continue;
        };
        let (n, c, near) = collisions(run);
        let _ = writeln!(
            s,
            "| {} | {} | {n} | {c} | {near} | {} | {} |",
            m.method.name(),
            if m.method.has_fault_module() {
                "yes"
            } else {
                "no"
            },
            wilson(near, c).map_or_else(|| "— (no collision)".into(), pct),
            wilson(near, n).map_or_else(|| "—".into(), pct),
        );
    }
    s
}

/// Latency: the bench's table from `docs/latency.md` (between its markers), beside the paper's.
fn latency_section(latency_md: Option<&str>) -> String {
    let mut s = String::new();
    s.push_str("| | perception (ViT) | policy head | detector (FDRM) | total |\n|---|---:|---:|---:|---:|\n");
    let _ = writeln!(
        s,
        "| paper, Jetson Orin NX, ms | {} | {} | {} | {} |\n",
        PAPER_LATENCY_MS[0].1, PAPER_LATENCY_MS[1].1, PAPER_LATENCY_MS[2].1, PAPER_LATENCY_MS[3].1
    );
    let table = latency_md.and_then(|t| {
        let a = t.find("<!-- latency-table:begin -->")?;
        let b = t.find("<!-- latency-table:end -->")?;
        (a < b).then(|| {
            t[a + "<!-- latency-table:begin -->".len()..b]
                .trim()
                .to_string()
        })
    });
    match table {
        Some(t) => {
            s.push_str(
                "Ours, read from `docs/latency.md` (not re-run by `aeronav paper`: the full bench takes \
                 minutes; it was measured by `cargo run -p aeronav-models --release --example latency`, \
                 candle with this project's fused kernels (`models::kernels`) on this CPU; p50 / p99 / max ms per module):\n\n",
            );
            s.push_str(&t);
            s.push('\n');
        }
        None => s.push_str(
            "`docs/latency.md` has no bench table yet: run `cargo run -p aeronav-models --release --example latency`.\n",
        ),
    }
    s
}

/// Per-event detection of a multi-fault episode: (kind, onset, latency to the latch if any,
/// onset to the first Nominal cycle after it).
pub fn event_detections(ep: &EpisodeResult) -> Vec<(&'static str, f32, Option<f32>, Option<f32>)> {
    ep.reset
        .faults
        .iter()
        .map(|e| {
            let deadline = e.clear_s().map_or(f32::INFINITY, |c| c + DETECTION_GRACE_S);
            let latch = ep
                .rows
                .iter()
                .position(|r| r.t_s >= e.onset_s && r.latched && r.t_s <= deadline);
            let det = latch.map(|i| ep.rows[i].t_s - e.onset_s);
            let back = latch.and_then(|i| {
                ep.rows[i..]
                    .iter()
                    .find(|r| r.mode == Mode::Nominal)
                    .map(|r| r.t_s - e.onset_s)
            });
            (e.kind.name(), e.onset_s, det, back)
        })
        .collect()
}

fn inside(v: f64, i: Interval) -> bool {
    v >= i.lo && v <= i.hi
}

/// The discussion: comparisons of the numbers above, nothing else.
pub fn discussion(inp: &PaperInputs) -> String {
    let r = inp.result;
    let mut s = String::new();
    let flew: Vec<&str> = r
        .methods
        .iter()
        .filter(|m| m.status.is_ok())
        .map(|m| m.method.name())
        .collect();
    let not: Vec<&str> = r
        .methods
        .iter()
        .filter(|m| m.status.is_err())
        .map(|m| m.method.name())
        .collect();
    let _ = writeln!(
        s,
        "- **Coverage.** {} of {} methods flew ({}).{}",
        flew.len(),
        r.methods.len(),
        flew.join(", "),
        if !not.is_empty() {
            format!(
                " Not flown: {} (see the tables for why); their paper figures have nothing of ours to compare with.",
                not.join(", ")
            )
        } else {
            String::new()
        }
    );
    for &(m, p_succ, p_rec, _, p_lat) in &PAPER_TABLE_I {
        let Some(run) = run_of(r, m) else { continue };
        if let Some(i) = success_interval(&run.metrics) {
            let rel = if inside(p_succ / 100.0, i) {
                "inside our 95% interval: the two agree at this sample size".to_string()
            } else if p_succ / 100.0 > i.hi {
                format!(
                    "above our interval (ours {:.1} points lower)",
                    p_succ - 100.0 * i.value
                )
            } else {
                format!(
                    "below our interval (ours {:.1} points higher)",
                    100.0 * i.value - p_succ
                )
            };
            let _ = writeln!(
                s,
                "- **{} success.** Ours {} % over {} episodes; the paper's {p_succ:.1} % is {rel}.",
                m.name(),
                pct(i),
                run.metrics.len()
            );
        }
        match bootstrap_mean(&recovery_times(&run.metrics)) {
            Some(i) => {
                let rel = if inside(p_rec, i) {
                    "inside our interval"
                } else if p_rec > i.hi {
                    "above our interval (we recover faster by this definition)"
                } else {
                    "below our interval (we recover slower by this definition)"
                };
                let _ = writeln!(
                    s,
                    "- **{} recovery.** Ours {} s (SPEC §4's definition, ours); the paper's {p_rec:.2} s is {rel}.",
                    m.name(),
                    secs(i)
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "- **{} recovery.** No episode recovered (or none reached its fault), so no mean to compare with the paper's {p_rec:.2} s.",
                    m.name()
                );
            }
        }
        let rec = recovery_times(&run.metrics);
        if !rec.is_empty() {
            let quick = rec.iter().filter(|&&t| t <= 0.5).count();
            let back: Vec<f64> = run
                .metrics
                .iter()
                .filter_map(|x| x.back_to_nominal_s.map(f64::from))
                .collect();
            let _ = writeln!(
                s,
                "- **{} recovery, read with care.** {}{}",
                m.name(),
                quick_recoveries(quick, rec.len()),
                if back.is_empty() {
                    String::new()
                } else {
                    format!(
                        " Onset to the first Nominal cycle after a detection averaged {:.2} s over {} detected faults.",
                        back.iter().sum::<f64>() / back.len() as f64,
                        back.len()
                    )
                }
            );
        }
        let _ = writeln!(
            s,
            "- **{} decision latency.** Ours p50 {:.2} ms, p99 {:.2} ms on this CPU ({} episodes at once); the paper's {p_lat:.1} ms is on a Jetson Orin NX, so the ratio ({:.2}× at p50) compares machines as much as methods.",
            m.name(),
            run.summary.latency_p50_ms,
            run.summary.latency_p99_ms,
            inp.threads,
            run.summary.latency_p50_ms / p_lat
        );
    }
    if let (Some(a), Some(b)) = (run_of(r, Method::Mpc), run_of(r, Method::MpcFdir)) {
        let (ia, ib) = (success_interval(&a.metrics), success_interval(&b.metrics));
        if let (Some(ia), Some(ib)) = (ia, ib) {
            let overlap = ia.lo <= ib.hi && ib.lo <= ia.hi;
            let _ = writeln!(
                s,
                "- **Fault module on the MPC (ours).** mpc-fdir {} % vs mpc {} %: difference {:+.1} points, the intervals {}.",
                pct(ib),
                pct(ia),
                100.0 * (ib.value - ia.value),
                if overlap {
                    "overlap, so this campaign does not separate them"
                } else {
                    "do not overlap"
                }
            );
        }
        let (_, ca, na) = collisions(a);
        let (_, cb, nb) = collisions(b);
        let _ = writeln!(
            s,
            "- **Collisions near faults.** mpc: {na} of {ca} collisions within 2 s of a fault; mpc-fdir: {nb} of {cb}. The paper's {PAPER_COLLISION_SHARE_NO_FDRM_PCT:.0} % is for TA-PPO without its fault module{}.",
            if run_of(r, Method::TaPpoNoFdrm).is_some() {
                ", in the table above"
            } else {
                ", which has no weights here"
            }
        );
        let det: Vec<String> = ["blackout", "bias", "noise", "multi"]
            .iter()
            .map(|k| {
                let ms: Vec<&EpisodeMetrics> = b
                    .metrics
                    .iter()
                    .filter(|m| m.fault == Some(*k) && reached(m))
                    .collect();
                let d = ms
                    .iter()
                    .filter(|m| m.detection_latency_s.is_some())
                    .count();
                format!("{k} {d}/{}", ms.len())
            })
            .collect();
        let _ = writeln!(
            s,
            "- **Detection (mpc-fdir's frame-health monitor, not the paper's VAE).** Detected per fault type: {}. Mean detection latency {} s against the paper's {:.1}–{:.1} s.",
            det.join(", "),
            b.summary
                .mean_detection_s
                .map_or_else(|| "—".into(), |x| format!("{x:.2}")),
            PAPER_DETECTION_S.0,
            PAPER_DETECTION_S.1
        );
    }
    if let Some(ep) = inp.fig4 {
        let ev: Vec<String> = event_detections(ep)
            .iter()
            .map(|(k, o, d, _)| {
                format!(
                    "{k} at {o:.0} s: {}",
                    d.map_or_else(
                        || "not detected".into(),
                        |x| format!("latched after {x:.2} s")
                    )
                )
            })
            .collect();
        let last = ep.rows.last().map_or(0.0, |x| x.t_s);
        let _ = writeln!(
            s,
            "- **Fig. 4 sequence ({}).** {}; the episode ended at {last:.1} s ({}). The paper reports all three detected within {:.1}–{:.1} s.",
            ep.method.name(),
            ev.join("; "),
            ep.outcome.name(),
            PAPER_DETECTION_S.0,
            PAPER_DETECTION_S.1
        );
    }
    let c = &r.config;
    let _ = writeln!(
        s,
        "- **Setup differences that bear on every comparison** (facts of our setup, not measured causes): our plant is our rapier3d \
         simulation with SPEC §4's vehicle, task and fault durations (ours, the paper does not give them), not AeroNav-Sim; \
         sensors at the `{}` preset; {} episodes per method (the paper: 500); the paper's policies trained for 2×10⁶ timesteps on \
         4×A100 (38 h), ours only as far as their manifests say; decision latency here includes the navigation filter, \
         perception, π_safe, the MPC and the flight core, measured on a shared CPU.",
        if c.sil.env.sensors == sim_harness::config::SensorConfig::paper() {
            "paper"
        } else {
            "train"
        },
        c.episodes
    );
    s
}

/// The whole of `docs/results.md`. `fig1` and `fig4` are the figures' paths relative to it.
pub fn render(inp: &PaperInputs, fig1: Option<&str>, fig4: Option<&str>) -> String {
    let c = &inp.result.config;
    let pv = &inp.provenance;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Results: the paper's tables and figures from our runs\n\n\
         Written by `aeronav paper`; do not edit by hand. {} episodes per method on seeds {}..{} \
         (episode i flies seed {} + i, the same for every method), one fault per episode at t ~ U({}, {}) s, \
         faults from {}. Intervals are 95%: Wilson score for rates, percentile bootstrap ({} resamples, fixed \
         seed) for means. The paper's figures are SPEC §3's copy of its Tables I and II.\n",
        c.episodes,
        c.seed,
        c.seed.wrapping_add(c.episodes as u64).wrapping_sub(1),
        c.seed,
        c.sil.env.faults.onset_s.0,
        c.sil.env.faults.onset_s.1,
        c.fault_kinds.as_ref().map_or_else(
            || "all of F (blackout, bias, noise, multi)".to_string(),
            |k| k.iter().map(|k| k.name()).collect::<Vec<_>>().join(", ")
        ),
        crate::stats::BOOTSTRAP_RESAMPLES
    );
    s.push_str("## Table I: methods\n\n");
    s.push_str(&table_i(inp));
    let _ = writeln!(
        s,
        "\nSuccess: within 0.5 m of the goal with no collision. Recovery: SPEC §4 (ours), over the recovered \
         episodes; \"faults\" counts the episodes whose fault fired before the episode ended. Timesteps to 800 reward: \
         the training log's figure in `models/weights/<method>.manifest.json`. Decision latency: wall clock of one \
         decision (sensor frame in → guarded command out), each decision on one thread, {} episodes at once on this \
         CPU. `mpc-fdir` is ours (the MPC with the flight core's FDIR fed by the frame-health monitor), not in the paper.\n",
        inp.threads
    );
    s.push_str("## Table II: ablations\n\n");
    s.push_str(&table_ii(inp));
    s.push_str("\n## Figures\n\n");
    match fig1 {
        Some(p) => {
            let _ = writeln!(
                s,
                "**Fig. 1** (one evaluation episode, top-down: debris, LiDAR rays after the fault, the flight coloured by mode, the fault marker):\n\n![Fig. 1]({p})\n"
            );
        }
        None => s.push_str("**Fig. 1**: no method flew.\n\n"),
    }
    if inp.fig3_present {
        s.push_str("**Fig. 3** (convergence, ±1σ over seeds: the plot `aeronav train plot` draws from training logs; docs/training.md says which runs it shows):\n\n![Fig. 3](figures/fig3_convergence.png)\n\n");
    } else {
        s.push_str("**Fig. 3** (convergence): no plot (`aeronav train plot --logs <folder> --out docs/figures/fig3_convergence.png` draws one).\n\n");
    }
    match (fig4, inp.fig4) {
        (Some(p), Some(ep)) => {
            let on: Vec<String> = ep
                .reset
                .faults
                .iter()
                .map(|f| format!("{:.0}", f.onset_s))
                .collect();
            let _ = writeln!(
                s,
                "**Fig. 4** ({}, scripted multi-fault sequence as the paper's: LiDAR blackout, IMU bias jump of {FIG4_BIAS_DPS} °/s, \
                 RGB-D noise with a radiation spike, at {} s; rows: score/τ per channel and overall, bottom row the mode, \
                 green triangles the switches into SafeHold/MpcFallback, black lines onsets, grey lines clears):\n\n![Fig. 4]({p})\n",
                ep.method.name(),
                on.join(", ")
            );
            s.push_str("| fault | onset s | latched after s | back to Nominal after s |\n|---|---|---|---|\n");
            for (k, o, d, b) in event_detections(ep) {
                let f = |v: Option<f32>| v.map_or_else(|| "—".to_string(), |x| format!("{x:.2}"));
                let _ = writeln!(s, "| {k} | {o:.1} | {} | {} |", f(d), f(b));
            }
            s.push('\n');
        }
        _ => s.push_str("**Fig. 4**: no method with a fault module flew.\n\n"),
    }
    s.push_str("## Per fault type\n\n");
    s.push_str(&per_fault_table(inp.result));
    let _ = write!(
        s,
        "\n## Recovery and the final approach (ours)\n\n{}\nFrom the first cycle within {FINAL_APPROACH_M:.0} m of the goal to the goal, over the successes. \
         A fault whose onset falls that close meets a vehicle that is braking, below the half of its mean pre-fault closing speed that SPEC §4 asks of a recovered one, \
         so its recovery time is mostly the rest of the approach; the last two columns split Table I's mean recovery there.\n",
        final_approach_table(inp.result)
    );
    let _ = write!(
        s,
        "\n## ta-ppo's recovery against each method's, seed by seed (ours)\n\n{}\nTable I's means average over each method's own recovered episodes; here both methods met the same fault at the same onset. \
         Pairs: the seeds both recovered, the interval a percentile bootstrap of the per-seed differences (negative: ta-ppo recovered sooner); \
         an interval that holds 0 is a difference this campaign does not separate.\
         Per-episode figures of every method: [`{EPISODES_CSV}`]({EPISODES_CSV}).\n",
        paired::paired_table(inp.result, Method::TaPpo, inp.result.config.sil.env.dt_s)
    );
    s.push_str("\n## Collisions within 2 s of a fault, with and without a fault module\n\n");
    s.push_str(&collision_table(inp.result));
    let _ = writeln!(
        s,
        "\nShare: of the episodes that ended in a collision, those whose collision came within 2 s after the fault's onset. \
         The paper: {PAPER_COLLISION_SHARE_NO_FDRM_PCT:.0} % of the collisions without the fault module (TA-PPO w/o FDRM) came within 2 s of a fault.\n"
    );
    s.push_str("## Latency breakdown\n\n");
    s.push_str(&latency_section(inp.latency_md.as_deref()));
    s.push_str("\n## Discussion (generated from the numbers above)\n\n");
    s.push_str(&discussion(inp));
    s.push_str("\n## Provenance\n\n");
    let _ = writeln!(
        s,
        "- machine: {}\n- commit: {}\n- date: {}\n- evaluation wall time: {:.1} s ({} episodes flown now, {} read back from the run folder)",
        pv.machine, pv.commit, pv.date, pv.wall_s, pv.flown, pv.reused
    );
    let flying = inp
        .result
        .methods
        .iter()
        .filter(|m| m.status.is_ok())
        .count();
    if pv.flown > 0 && flying > 0 {
        // The wall includes the Fig. 4 episode, so this slightly overestimates.
        let per_episode = pv.wall_s / pv.flown as f64;
        let full = per_episode * (500 * flying) as f64;
        let _ = writeln!(
            s,
            "- full 500-episode run of the {flying} method(s) that fly here, at this run's rate ({per_episode:.2} s of wall \
             time per episode with {} at once): about {:.1} h",
            inp.threads,
            full / 3600.0
        );
    }
    s.push_str("- commands:\n\n```sh\n");
    for cmd in &pv.commands {
        let _ = writeln!(s, "{cmd}");
    }
    s.push_str("```\n");
    s
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> SilError + '_ {
    move |source| SilError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// The episode Fig. 1 shows: the first episode of the first of ta-ppo, mpc-fdir, the rest that
/// flew.
pub fn fig1_episode(result: &CampaignResult) -> Option<&EpisodeResult> {
    let mut order = vec![Method::TaPpo, Method::MpcFdir];
    order.extend(result.methods.iter().map(|m| m.method));
    order
        .into_iter()
        .find_map(|m| run_of(result, m).and_then(|r| r.episodes.first()))
}

/// The per-episode CSV the results page is computed from, relative to the page's folder: a
/// reader can redo any of its figures without flying the campaign again.
pub const EPISODES_CSV: &str = "eval/results-episodes.csv";

/// Writes `md`, the per-episode CSV beside it ([`EPISODES_CSV`]) and the figures under `fig_dir`
/// (`fig1_trajectory.png`, `fig4_multifault_heatmap.png`); returns the files written.
pub fn write_results(
    inp: &PaperInputs,
    md: &Path,
    fig_dir: &Path,
) -> Result<Vec<PathBuf>, SilError> {
    fs::create_dir_all(fig_dir).map_err(io(fig_dir))?;
    let rel = |p: &Path| -> String {
        let base = md.parent().unwrap_or(Path::new(""));
        p.strip_prefix(base).unwrap_or(p).display().to_string()
    };
    let mut files = Vec::new();
    let mut fig1 = None;
    if let Some(ep) = fig1_episode(inp.result) {
        let p = fig_dir.join("fig1_trajectory.png");
        crate::plots::trajectory(ep, &p)?;
        fig1 = Some(rel(&p));
        files.push(p);
    }
    let mut fig4 = None;
    if let Some(ep) = inp.fig4 {
        let p = fig_dir.join("fig4_multifault_heatmap.png");
        crate::plots::heatmap(ep, inp.result.config.sil.env.dt_s, &p)?;
        fig4 = Some(rel(&p));
        files.push(p);
    }
    let base = md.parent().unwrap_or(Path::new(""));
    let csv = base.join(EPISODES_CSV);
    if let Some(parent) = csv.parent() {
        fs::create_dir_all(parent).map_err(io(parent))?;
    }
    fs::write(&csv, crate::campaign::episodes_csv(inp.result)).map_err(io(&csv))?;
    files.push(csv);
    fs::write(md, render(inp, fig1.as_deref(), fig4.as_deref())).map_err(io(md))?;
    files.push(md.to_path_buf());
    Ok(files)
}

/// The field of `<method>.manifest.json` that [`write_manifest_evaluations`] owns; every other
/// field is the training command's.
pub const MANIFEST_EVALUATION: &str = "evaluation";

/// FNV-1a 64 of a file, hex, or `absent`. The same digest as the flight key's weights part; that
/// function is the flight code's and not reused here, because changing it would re-key every
/// stored flight.
pub fn file_digest(path: &Path) -> String {
    fs::read(path).map_or_else(
        |_| "absent".into(),
        |b| format!("{:016x}", sim_harness::sil::spec::fnv1a64(&b)),
    )
}

/// What the campaign measured of one learned method's weights, in the form its manifest carries
/// outcome counts, success with its interval, recovery, detection per fault
/// type, latency, and which flights and files these are: the flight key, and FNV-1a 64 of the
/// weights and of the calibration, so that a reader can tell whether the figures belong to the
/// files beside the manifest. `command` is the command that flew them.
pub fn manifest_evaluation(inp: &PaperInputs, run: &MethodRun, command: &str) -> serde_json::Value {
    let c = &inp.result.config;
    let m = run.summary.method;
    let count = |o: Outcome| run.metrics.iter().filter(|x| x.outcome == o).count();
    let success = success_interval(&run.metrics);
    let rec = bootstrap_mean(&recovery_times(&run.metrics));
    let interval = |i: Option<Interval>, scale: f64| {
        i.map(|i| serde_json::json!([scale * i.lo, scale * i.hi]))
    };
    let per_fault: serde_json::Map<String, serde_json::Value> = by_fault_type(&run.metrics)
        .into_iter()
        .map(|(kind, ms)| {
            let v = serde_json::json!({
                "episodes": ms.len(),
                "successes": ms.iter().filter(|x| x.outcome == Outcome::Success).count(),
                "faults_reached": ms.iter().filter(|x| reached(x)).count(),
                "detected": m.has_fault_module().then(|| detected(&ms)),
            });
            (kind.to_string(), v)
        })
        .collect();
    let w = m.weights_path(inp.weights_dir);
    serde_json::json!({
        "what": format!(
            "aeronav paper: {} episodes on seeds {}..{}, one fault per episode, the SIL flight core \
             (docs/results.md, Table I/II)",
            c.episodes,
            c.seed,
            c.seed.wrapping_add(c.episodes as u64).wrapping_sub(1)
        ),
        "command": command,
        "commit": inp.provenance.commit,
        "machine": inp.provenance.machine,
        "date": inp.provenance.date,
        "flight_key": sim_harness::sil::spec::flight_key(c, m),
        "weights_fnv1a64": file_digest(&w),
        "calibration_fnv1a64": m.has_fault_module().then(|| file_digest(&w.with_extension("calibration.json"))),
        "episodes": run.metrics.len(),
        "first_seed": c.seed,
        "success_pct": success.map(|i| 100.0 * i.value),
        "success_ci95_pct": interval(success, 100.0),
        "collided": count(Outcome::Collision),
        "out_of_workspace": count(Outcome::OutOfWorkspace),
        "truncated": count(Outcome::Truncated),
        "faults_reached": run.summary.faults_reached,
        "recovered": run.summary.recovered,
        "mean_recovery_s": rec.map(|i| i.value),
        "mean_recovery_ci95_s": interval(rec, 1.0),
        "decision_latency_p50_ms": run.summary.latency_p50_ms,
        "decision_latency_p99_ms": run.summary.latency_p99_ms,
        "per_fault": per_fault,
    })
}

/// Writes [`manifest_evaluation`] of every learned method that flew into its
/// `<weights_dir>/<method>.manifest.json` (the [`MANIFEST_EVALUATION`] field, replaced; every
/// other field kept as it was); returns the manifests written. A method without a manifest is
/// left alone: its weights were not written by a training command, so there is nothing to add
/// the figures to. A manifest that is not a JSON object is an error, and nothing is written over
/// it.
pub fn write_manifest_evaluations(
    inp: &PaperInputs,
    command: &str,
) -> Result<Vec<PathBuf>, SilError> {
    let mut written = Vec::new();
    for mr in &inp.result.methods {
        let Ok(run) = &mr.status else { continue };
        if !mr.method.needs_weights() {
            continue;
        }
        let path = manifest_path(inp.weights_dir, mr.method);
        if set_manifest_field(
            &path,
            MANIFEST_EVALUATION,
            manifest_evaluation(inp, run, command),
        )? {
            written.push(path);
        }
    }
    Ok(written)
}

/// `<weights_dir>/<method>.manifest.json`.
pub fn manifest_path(weights_dir: &Path, method: Method) -> PathBuf {
    weights_dir.join(format!("{}.manifest.json", method.name()))
}

/// Sets `field` of the manifest at `path` to `value`, every other field kept; `false` (and
/// nothing written) if there is no manifest. A manifest that is not a JSON object is an error,
/// and nothing is written over it. Written beside and renamed over, so an interrupted write
/// never leaves half a manifest.
pub fn set_manifest_field(
    path: &Path,
    field: &str,
    value: serde_json::Value,
) -> Result<bool, SilError> {
    let text = match fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        Err(e) => return Err(io(path)(e)),
    };
    let bad = |reason: String| SilError::Record {
        path: path.display().to_string(),
        reason,
    };
    let mut doc: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| bad(format!("manifest is not JSON: {e}")))?;
    let obj = doc
        .as_object_mut()
        .ok_or_else(|| bad("manifest is not a JSON object".into()))?;
    obj.insert(field.into(), value);
    let mut out =
        serde_json::to_string_pretty(&doc).map_err(|e| bad(format!("cannot serialize: {e}")))?;
    out.push('\n');
    let tmp = path.with_extension("json.tmp");
    fs::write(&tmp, out).map_err(io(&tmp))?;
    fs::rename(&tmp, path).map_err(io(path))?;
    Ok(true)
}

/// Start and goal of the Fig. 4 scenario, `I`, m: 165 m apart, so that at the MPC's cruise
/// (λ·carrot = 1.5 m/s) the vehicle is still under way at the third fault (ours).
pub const FIG4_START_M: [f32; 3] = [-80.0, -20.0, 0.0];
/// See [`FIG4_START_M`].
pub const FIG4_GOAL_M: [f32; 3] = [80.0, 20.0, 0.0];
/// Length of the transient faults of Fig. 4, s (inside SPEC §4's U(2, 6)).
pub const FIG4_DURATION_S: f32 = 4.0;
/// RGB-D noise σ of Fig. 4's third fault (the middle of the noise range).
pub const FIG4_RGBD_SIGMA: f32 = 0.5;
/// The bias jump of Fig. 4's second fault, °/s (the paper's 0.3 °/s), about the body z axis.
pub const FIG4_BIAS_DPS: f32 = 0.3;

/// The paper's Fig. 4 fault sequence as a schedule, at `onsets_s` ([`FIG4_ONSETS_S`] for the
/// paper's; tests use earlier ones).
pub fn fig4_faults(seed: u64, onsets_s: [f32; 3]) -> Vec<sim_harness::faults::FaultEvent> {
    use fsw::icd::Channel;
    use sim_harness::faults::{FaultComponent, FaultEffect, FaultEvent, FaultKind};
    use sim_harness::sensors::radiation::Dosimeter;
    let [t1, t2, t3] = onsets_s;
    let gain = Dosimeter::fault_gain(&mut sim_harness::rng::SimRng::new(
        seed,
        sim_harness::rng::Stream::FaultSchedule,
    ));
    vec![
        FaultEvent {
            kind: FaultKind::Blackout,
            onset_s: t1,
            components: vec![FaultComponent {
                channel: Channel::Lidar,
                effect: FaultEffect::Blackout,
                clear_s: Some(t1 + FIG4_DURATION_S),
            }],
        },
        FaultEvent {
            kind: FaultKind::Bias,
            onset_s: t2,
            components: vec![FaultComponent {
                channel: Channel::Imu,
                effect: FaultEffect::GyroBias([0.0, 0.0, FIG4_BIAS_DPS.to_radians()]),
                clear_s: None,
            }],
        },
        FaultEvent {
            kind: FaultKind::Multi,
            onset_s: t3,
            components: vec![
                FaultComponent {
                    channel: Channel::Rgbd,
                    effect: FaultEffect::Noise(FIG4_RGBD_SIGMA),
                    clear_s: Some(t3 + FIG4_DURATION_S),
                },
                FaultComponent {
                    channel: Channel::Radiation,
                    effect: FaultEffect::RadiationSpike(gain),
                    clear_s: Some(t3 + FIG4_DURATION_S),
                },
            ],
        },
    ]
}

/// Flies the Fig. 4 scenario: the debris field of `seed` drawn along [`FIG4_START_M`] →
/// [`FIG4_GOAL_M`], the three scripted faults at `onsets_s`, the configuration's episode length.
pub fn fig4_episode(
    method: Method,
    sil: &sim_harness::sil::executive::SilConfig,
    seed: u64,
    onsets_s: [f32; 3],
) -> Result<EpisodeResult, SilError> {
    let mut cfg = sil.clone();
    cfg.record_figures = true;
    let debris = sim_harness::debris::generate(
        &cfg.env.world,
        FIG4_START_M,
        FIG4_GOAL_M,
        &mut sim_harness::rng::SimRng::new(seed, sim_harness::rng::Stream::Debris),
    );
    let scenario = sim_harness::env::Scenario {
        start_m: FIG4_START_M,
        goal_m: FIG4_GOAL_M,
        att_q_bi: None,
        debris,
    };
    let mut env = sim_harness::env::Env::new(cfg.env.clone())?;
    let (mut obs, reset) =
        env.reset_scenario_with_faults(seed, &scenario, fig4_faults(seed, onsets_s))?;
    sim_harness::sil::executive::fly(method, &cfg, &mut env, &mut obs, reset, seed)
}

/// The method Fig. 4 shows: ta-ppo if it flew, else mpc-fdir (both have a fault module).
pub fn fig4_method(result: &CampaignResult) -> Option<Method> {
    [Method::TaPpo, Method::MpcFdir]
        .into_iter()
        .find(|&m| run_of(result, m).is_some())
}

#[cfg(test)]
mod tests {
    use super::quick_recoveries;

    /// RES-005: the "kept closing through the fault" reading is only given for the recoveries
    /// that came at once; with none, the page says so instead.
    #[test]
    fn res_005_quick_recovery_reading_only_when_there_are_quick_ones() {
        let none = quick_recoveries(0, 2);
        assert_eq!(
            none,
            "None of the 2 recoveries came within 0.5 s of the onset."
        );
        let some = quick_recoveries(71, 82);
        assert!(some.starts_with("71 of 82 recoveries came within 0.5 s"));
        assert!(some.contains("kept closing on the goal"));
    }
}
