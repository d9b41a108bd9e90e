//! The detection benchmark (`aeronav detect-eval`): per fault type the detection rate, the
//! latency median and p90, attribution accuracy and the share of episodes with a latch before the
//! onset; on fault-free flights the false latches per flight-hour and the share of flights with
//! any latch.
//!
//! Detected: the latch set at or after the onset and before the fault's end + 1 s (SPEC §4,
//! `EpisodeMetrics::detection_latency_s`). Attribution: the channel the latch names on the first
//! latched cycle at or after the onset, recomputed from that cycle's scores with the method's own
//! latch configuration; correct when the fault hit that channel.

use std::fmt::Write as _;

use fsw::latch::LatchConfig;
use sim_harness::faults::FaultKind;
use sim_harness::sil::executive::EpisodeResult;
use sim_harness::sil::metrics::{percentile, EpisodeMetrics};
use sim_harness::sil::telemetry::CycleRow;
use stack::Method;

use crate::stats::wilson;

/// Latch events (a cycle latched after one that was not) before `t_s` in `rows`, and the time
/// flown before it, s.
pub fn latches_before(rows: &[CycleRow], t_s: f32, dt: f32) -> (usize, f32) {
    let mut prev = false;
    let (mut events, mut cycles) = (0usize, 0usize);
    for r in rows.iter().filter(|r| r.t_s < t_s) {
        events += usize::from(r.latched && !prev);
        prev = r.latched;
        cycles += 1;
    }
    (events, cycles as f32 * dt)
}

/// One fault type's figures for one method.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultRow {
    /// Fault type name.
    pub kind: &'static str,
    /// Episodes whose fault fired before the episode ended.
    pub reached: usize,
    /// Detection latencies of the detected ones, s, ascending.
    pub latencies_s: Vec<f32>,
    /// Detected faults whose latch named a channel the fault hit.
    pub attributed_correctly: usize,
    /// Episodes with a latch before the onset.
    pub early: usize,
    /// Episodes of this type.
    pub episodes: usize,
}

/// One method's benchmark.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodDetection {
    /// The method.
    pub method: Method,
    /// Per fault type, in Table I's order.
    pub faults: Vec<FaultRow>,
    /// Fault-free flights.
    pub nominal_flights: usize,
    /// Of which latched at least once.
    pub nominal_latched: usize,
    /// Latch events on them.
    pub nominal_events: usize,
    /// Their flight time, s.
    pub nominal_s: f32,
}

impl MethodDetection {
    /// Scores the fault flights and the fault-free flights of `method`; `latch` is the
    /// configuration the method flew with (for attribution).
    pub fn of(
        method: Method,
        latch: &LatchConfig,
        fault_flights: &[EpisodeResult],
        nominal_flights: &[EpisodeResult],
        dt: f32,
    ) -> Self {
        let mut faults: Vec<FaultRow> = FaultKind::ALL
            .into_iter()
            .map(|kind| FaultRow {
                kind: kind.name(),
                reached: 0,
                latencies_s: Vec::new(),
                attributed_correctly: 0,
                early: 0,
                episodes: 0,
            })
            .collect();
        for ep in fault_flights {
            let Some(f) = ep.reset.faults.first() else {
                continue;
            };
            let Some(row) = faults.iter_mut().find(|r| r.kind == f.kind.name()) else {
                continue;
            };
            let m = EpisodeMetrics::of(ep, dt);
            row.episodes += 1;
            row.reached += usize::from(f.onset_s < ep.rows.len() as f32 * dt);
            row.early += usize::from(latches_before(&ep.rows, f.onset_s, dt).0 > 0);
            if let Some(l) = m.detection_latency_s {
                row.latencies_s.push(l);
                let named = ep
                    .rows
                    .iter()
                    .find(|r| r.t_s >= f.onset_s && r.latched)
                    .and_then(|r| {
                        latch.attribute(&fsw::icd::AnomalyScores {
                            overall: r.score,
                            channel: r.channel_scores,
                        })
                    });
                let hit = f.channels();
                row.attributed_correctly += usize::from(named.is_some_and(|c| hit.contains(&c)));
            }
        }
        for r in &mut faults {
            r.latencies_s.sort_by(f32::total_cmp);
        }
        faults.retain(|r| r.episodes > 0);
        let (mut latched, mut events, mut secs) = (0, 0, 0.0f32);
        for ep in nominal_flights {
            let (e, t) = latches_before(&ep.rows, f32::INFINITY, dt);
            latched += usize::from(e > 0);
            events += e;
            secs += t;
        }
        MethodDetection {
            method,
            faults,
            nominal_flights: nominal_flights.len(),
            nominal_latched: latched,
            nominal_events: events,
            nominal_s: secs,
        }
    }
}

fn pct_ci(k: usize, n: usize) -> String {
    wilson(k, n).map_or_else(
        || "—".into(),
        |i| {
            format!(
                "{:.1} [{:.1}, {:.1}]",
                100.0 * i.value,
                100.0 * i.lo,
                100.0 * i.hi
            )
        },
    )
}

/// The benchmark's tables: detection per method and fault type, then the fault-free flights.
pub fn markdown(results: &[MethodDetection]) -> String {
    let mut s = String::from(
        "| method | fault | detected / reached | rate % [95% CI] | latency median / p90 s | attribution correct | episodes with a latch before the onset |\n|---|---|---|---|---|---|---|\n",
    );
    for m in results {
        for r in &m.faults {
            let lat = &r.latencies_s;
            let latency = if lat.is_empty() {
                "—".to_string()
            } else {
                format!("{:.2} / {:.2}", percentile(lat, 0.5), percentile(lat, 0.9))
            };
            let _ = writeln!(
                s,
                "| {} | {} | {} / {} | {} | {latency} | {} / {} | {} / {} |",
                m.method.name(),
                r.kind,
                lat.len(),
                r.reached,
                pct_ci(lat.len(), r.reached),
                r.attributed_correctly,
                lat.len(),
                r.early,
                r.episodes,
            );
        }
    }
    s += "\n| method | fault-free flights | with a latch | % [95% CI] | latch events per flight-hour |\n|---|---|---|---|---|\n";
    for m in results {
        let per_hour = if m.nominal_s > 0.0 {
            format!("{:.2}", m.nominal_events as f32 / (m.nominal_s / 3600.0))
        } else {
            "—".into()
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {per_hour} |",
            m.method.name(),
            m.nominal_flights,
            m.nominal_latched,
            pct_ci(m.nominal_latched, m.nominal_flights),
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim_harness::config::FaultConfig;
    use sim_harness::sil::executive::{run_episode, SilConfig};
    use sim_harness::EnvConfig;

    fn flight(kind: Option<FaultKind>, seed: u64) -> EpisodeResult {
        let mut sil = SilConfig::evaluation(EnvConfig::train());
        sil.env.max_steps = 80;
        sil.env.faults = match kind {
            Some(k) => FaultConfig {
                onset_s: (1.0, 1.0),
                duration_s: (2.0, 2.0),
                kinds: vec![k],
                ..FaultConfig::evaluation()
            },
            None => FaultConfig::none(),
        };
        run_episode(Method::MpcFdir, &sil, seed).expect("mpc-fdir flies")
    }

    /// RES-010: the benchmark counts a detected blackout with its latency and the channel the
    /// latch names, an undetected noise burst as reached and missed, a latch before the onset as
    /// early, and the latch events of fault-free flights per flight-hour.
    #[test]
    fn res_010_detection_benchmark_counts_detections_attribution_and_false_latches() {
        let latch = LatchConfig::default_unit();
        let dt = 0.05;
        let blackout = flight(Some(FaultKind::Blackout), 3);
        let noise = flight(Some(FaultKind::Noise), 4);
        let mut early = flight(Some(FaultKind::Blackout), 5);
        for r in early
            .rows
            .iter_mut()
            .filter(|r| r.t_s >= 0.2 && r.t_s < 0.4)
        {
            r.latched = true;
        }
        let mut nominal = vec![flight(None, 6), flight(None, 7)];
        for r in nominal[1]
            .rows
            .iter_mut()
            .filter(|r| r.t_s >= 2.0 && r.t_s < 2.5)
        {
            r.latched = true;
        }
        let d = MethodDetection::of(
            Method::MpcFdir,
            &latch,
            &[blackout, noise, early],
            &nominal,
            dt,
        );
        let b = d
            .faults
            .iter()
            .find(|r| r.kind == "blackout")
            .expect("blackout row");
        assert_eq!((b.episodes, b.reached, b.latencies_s.len()), (2, 2, 2));
        assert!(b.latencies_s.iter().all(|&l| (0.0..0.5).contains(&l)));
        assert_eq!(
            b.attributed_correctly, 2,
            "the frame-health monitor names the dark channel"
        );
        assert_eq!(b.early, 1);
        let n = d
            .faults
            .iter()
            .find(|r| r.kind == "noise")
            .expect("noise row");
        assert_eq!(
            (n.reached, n.latencies_s.len()),
            (1, 0),
            "noise is invisible to it"
        );
        assert_eq!(
            (d.nominal_flights, d.nominal_latched, d.nominal_events),
            (2, 1, 1)
        );
        assert!((d.nominal_s - 2.0 * 80.0 * dt).abs() < 1e-3);
        let md = markdown(&[d]);
        assert!(md.contains("| mpc-fdir | blackout | 2 / 2 |"), "{md}");
        assert!(md.contains("| mpc-fdir | 2 | 1 |"), "{md}");
    }
}
