//! The results page's tables: Table I and II, per fault type, final approach, collisions near a
//! fault, and the latency breakdown.

use std::fmt::Write as _;

use super::*;

pub(crate) fn convergence_cell(c: &Convergence) -> String {
    match c {
        Convergence::NotApplicable => "—".into(),
        Convergence::NoManifest => "no manifest".into(),
        Convergence::ImitationStart => "imitation start".into(),
        Convergence::NotReached => "not reached".into(),
        Convergence::Reached(t) => format!("{:.2}M", t / 1e6),
        Convergence::Unreadable(e) => format!("unreadable manifest ({e})"),
    }
}

/// Table I: one row per method (ours first, then the paper's).
pub fn table_i(inp: &PaperInputs) -> String {
    let mut s = String::from(
        "| method | success % [95% CI] | paper | restricted mean recovery s [95% CI] (recovered/faults; median) | paper | timesteps to 800 reward | paper | decision latency p50 / p99 ms | paper |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut rows: Vec<(Method, Option<PaperRowI>)> = PAPER_TABLE_I
        .iter()
        .map(|&(m, a, b, c, d)| (m, Some((a, b, c, d))))
        .collect();
    rows.insert(1, (Method::MpcFdir, None));
    if let Some(i) = rows.iter().position(|(m, _)| *m == Method::TaPpo) {
        rows.insert(i + 1, (Method::TaPpoFused, None));
    }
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
                    "| {} | {} | {} | {} ({}/{}; {}) | {} | {} | {} | {:.2} / {:.2} | {} |",
                    m.name(),
                    success_interval(&run.metrics).map_or_else(|| "—".into(), pct),
                    paper_cells.0,
                    bootstrap_mean(&rec).map_or_else(|| "—".into(), secs),
                    recovered_count(&run.metrics),
                    reached,
                    run.summary
                        .median_recovery_s
                        .map_or_else(|| "—".into(), |m| format!("{m:.2}")),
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
pub(crate) fn by_fault_type(
    metrics: &[EpisodeMetrics],
) -> Vec<(&'static str, Vec<EpisodeMetrics>)> {
    sim_harness::faults::FaultKind::ALL
        .map(|k| k.name())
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
pub(crate) fn detected(ms: &[EpisodeMetrics]) -> usize {
    ms.iter()
        .filter(|x| x.detection_latency_s.is_some())
        .count()
}

/// Faulted episodes that recovered before their end.
pub(crate) fn recovered_count(metrics: &[EpisodeMetrics]) -> usize {
    metrics
        .iter()
        .filter(|x| matches!(x.recovery, Some(Recovery::Recovered(_))))
        .count()
}

/// Per fault type: success and recovery of every method that flew.
pub fn per_fault_table(result: &CampaignResult) -> String {
    let mut s = String::from(
        "| method | fault | episodes | faults reached | success % [95% CI] | restricted mean recovery s [95% CI] (recovered) | unrecovered | collided before recovery | detected |\n|---|---|---|---|---|---|---|---|---|\n",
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
                recovered_count(&ms),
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
        "| method | successes | {FINAL_APPROACH_M:.0} m to the goal, median s | faults reached | onset within {FINAL_APPROACH_M:.0} m | their restricted mean recovery s (faults) | the others' restricted mean recovery s (faults) |\n|---|---|---|---|---|---|---|\n"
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

pub(crate) fn collision_table(result: &CampaignResult) -> String {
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

/// Radiation upsets: the `seu` campaign's table from `docs/reliability.md` (between its markers).
pub(crate) fn upset_section(reliability_md: Option<&str>) -> String {
    const RUN: &str = "cargo run -p aeronav-sim --release --example seu";
    match reliability_md.and_then(|t| models::doc_table::marked(t, "seu-table")) {
        Some(t) => format!(
            "The SIL's `seu` fault (ours; the paper names radiation as its premise but reports no upset \
             campaign): one bit flipped during flight in the flight software's memory, the same seeds in \
             every arm. Read from `docs/reliability.md`, where the arms and the scrubs are described \
             (not re-run by `aeronav paper`: it flies its own campaign, `{RUN}`).\n\n{t}\n"
        ),
        None => format!("`docs/reliability.md` has no upset table yet: run `{RUN}`.\n"),
    }
}

/// Latency: the bench's table from `docs/latency.md` (between its markers), beside the paper's.
pub(crate) fn latency_section(latency_md: Option<&str>) -> String {
    let mut s = String::new();
    s.push_str("| | perception (ViT) | policy head | detector (FDRM) | total |\n|---|---:|---:|---:|---:|\n");
    let _ = writeln!(
        s,
        "| paper, Jetson Orin NX, ms | {} | {} | {} | {} |\n",
        PAPER_LATENCY_MS[0].1, PAPER_LATENCY_MS[1].1, PAPER_LATENCY_MS[2].1, PAPER_LATENCY_MS[3].1
    );
    match latency_md.and_then(|t| models::doc_table::marked(t, "latency-table")) {
        Some(t) => {
            s.push_str(
                "Ours, read from `docs/latency.md` (not re-run by `aeronav paper`: the full bench takes \
                 minutes; it was measured by `cargo run -p aeronav-models --release --example latency`, \
                 candle with this project's fused kernels (`models::kernels`) on this CPU; p50 / p99 / max ms per module):\n\n",
            );
            s.push_str(t);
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
