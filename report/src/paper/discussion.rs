//! The results page's discussion: comparisons of the numbers in its tables, nothing else.

use std::fmt::Write as _;

use super::*;

pub(crate) fn inside(v: f64, i: Interval) -> bool {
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
        let det: Vec<String> = sim_harness::faults::FaultKind::ALL
            .map(|k| k.name())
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
