//! One method's recovery against another's on the same seeds (ours).
//!
//! Table I's restricted mean recovery of two methods averages over two different sets of
//! faults. This module reads ta-ppo's recovery against every other method's seed by seed, where
//! both methods met the same fault at the same onset (restricted times: an unrecovered episode
//! counts to its end), so that a reader can tell a difference in flying from a difference in
//! which faults were drawn, and how sure the campaign is of it.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use crate::stats::{bootstrap_mean, Interval};
use sim_harness::sil::campaign::CampaignResult;
use sim_harness::sil::metrics::EpisodeMetrics;
use stack::method::Method;

use sim_harness::sil::metrics::Recovery;

use super::{reached, recovered_s};

/// The paired comparison of a reference method's recoveries with another method's.
#[derive(Debug, Clone, PartialEq)]
pub struct PairedRecovery {
    /// Seeds flown by both whose fault fired in both episodes: the pairs below.
    pub both_reached: usize,
    /// Of those, the seeds both recovered before their episode ended.
    pub both_recovered: usize,
    /// The reference's restricted mean recovery over the pairs, s.
    pub reference_mean_s: Option<f64>,
    /// The other method's restricted mean recovery over the pairs, s.
    pub other_mean_s: Option<f64>,
    /// Mean of (reference − other) over the pairs, with its percentile bootstrap interval.
    pub difference_s: Option<Interval>,
    /// Pairs the reference recovered sooner, by more than the tie width.
    pub reference_sooner: usize,
    /// Pairs within the tie width of each other.
    pub ties: usize,
    /// Pairs the reference recovered later, by more than the tie width.
    pub reference_later: usize,
    /// Seeds both reached that only the reference recovered.
    pub reference_only: usize,
    /// Seeds both reached that only the other method recovered.
    pub other_only: usize,
}

/// Pairs `reference` with `other` by seed. Two recoveries within `tie_s` of each other (one
/// decision cycle on the results page: the recovery time's resolution) count as a tie. The
/// pairs keep the reference's episode order, so the bootstrap draws the same resamples for
/// the same data.
pub fn paired_recovery(
    reference: &[EpisodeMetrics],
    other: &[EpisodeMetrics],
    tie_s: f64,
) -> PairedRecovery {
    let by_seed: BTreeMap<u64, &EpisodeMetrics> = other.iter().map(|m| (m.seed, m)).collect();
    let (mut both_reached, mut both_recovered) = (0, 0);
    let mut pairs: Vec<(f64, f64)> = Vec::new();
    let (mut reference_only, mut other_only) = (0, 0);
    for a in reference {
        let Some(b) = by_seed.get(&a.seed) else {
            continue;
        };
        if !(reached(a) && reached(b)) {
            continue;
        }
        both_reached += 1;
        if let (Some(ta), Some(tb)) = (recovered_s(a), recovered_s(b)) {
            pairs.push((ta, tb));
        }
        let recovered = |m: &EpisodeMetrics| matches!(m.recovery, Some(Recovery::Recovered(_)));
        match (recovered(a), recovered(b)) {
            (true, true) => both_recovered += 1,
            (true, false) => reference_only += 1,
            (false, true) => other_only += 1,
            (false, false) => {}
        }
    }
    let n = pairs.len();
    let mean =
        |f: fn(&(f64, f64)) -> f64| (n > 0).then(|| pairs.iter().map(f).sum::<f64>() / n as f64);
    let diffs: Vec<f64> = pairs.iter().map(|(a, b)| a - b).collect();
    PairedRecovery {
        both_reached,
        both_recovered,
        reference_mean_s: mean(|p| p.0),
        other_mean_s: mean(|p| p.1),
        difference_s: bootstrap_mean(&diffs),
        reference_sooner: diffs.iter().filter(|&&d| d < -tie_s).count(),
        ties: diffs.iter().filter(|&&d| d.abs() <= tie_s).count(),
        reference_later: diffs.iter().filter(|&&d| d > tie_s).count(),
        reference_only,
        other_only,
    }
}

/// The results page's table: `reference` paired with every other method that flew, in the
/// campaign's order; ties within one decision cycle (`dt_s`).
pub fn paired_table(result: &CampaignResult, reference: Method, dt_s: f32) -> String {
    let runs: Vec<(Method, &[EpisodeMetrics])> = result
        .methods
        .iter()
        .filter_map(|m| m.status.as_ref().ok().map(|r| (m.method, &r.metrics[..])))
        .collect();
    let name = reference.name();
    let Some(&(_, base)) = runs.iter().find(|(m, _)| *m == reference) else {
        return format!("{name} did not fly in this campaign, so there is nothing to pair.\n");
    };
    let mut s = format!(
        "| method | fault module | faults reached by both (pairs) | recovered by both | {name} mean s | its mean s | {name} − it, mean s [95% CI] | {name} sooner / within a cycle / later | recovered by {name} only / by it only |\n|---|---|---|---|---|---|---|---|---|\n"
    );
    let f = |v: Option<f64>| v.map_or_else(|| "—".to_string(), |x| format!("{x:.2}"));
    for &(method, metrics) in runs.iter().filter(|(m, _)| *m != reference) {
        let p = paired_recovery(base, metrics, f64::from(dt_s));
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} / {} / {} | {} / {} |",
            method.name(),
            if method.has_fault_module() {
                "yes"
            } else {
                "no"
            },
            p.both_reached,
            p.both_recovered,
            f(p.reference_mean_s),
            f(p.other_mean_s),
            p.difference_s.map_or_else(
                || "—".to_string(),
                |i| format!("{:+.2} [{:+.2}, {:+.2}]", i.value, i.lo, i.hi)
            ),
            p.reference_sooner,
            p.ties,
            p.reference_later,
            p.reference_only,
            p.other_only,
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::bootstrap_mean;
    use sim_harness::sil::executive::Outcome;
    use sim_harness::sil::metrics::Recovery;

    /// An episode whose unrecovered fault counts [`CENSORED_S`] to its end.
    fn ep(method: Method, seed: u64, recovery: Option<Recovery>) -> EpisodeMetrics {
        EpisodeMetrics {
            method,
            seed,
            outcome: Outcome::Success,
            fault: recovery.map(|_| "noise"),
            onset_s: recovery.map(|_| 10.0),
            onset_distance_m: None,
            recovery,
            recovery_s: recovery.and_then(|r| match r {
                Recovery::Recovered(t) => Some(t),
                Recovery::Unrecovered | Recovery::CollidedFirst => Some(CENSORED_S),
                Recovery::FaultNotReached => None,
            }),
            detection_latency_s: None,
            back_to_nominal_s: None,
            collision_after_fault: false,
            reward: 0.0,
            cycles: 1,
            mode_cycles: [0; 5],
            final_approach_s: None,
        }
    }

    const CENSORED_S: f32 = 9.0;

    /// RES-007: the paired comparison counts, pairs and differences equal the hand-computed
    /// ones: seeds are matched by number (not position), a seed either method did not reach
    /// is left out, an unrecovered fault pairs with its restricted time (to the episode's end)
    /// and is counted as recovered by the other method only, ties are within the tie width, and
    /// the interval is the bootstrap of the per-seed differences.
    #[test]
    fn res_007_paired_recovery_matches_hand_computed() {
        use Recovery::*;
        let a = [
            ep(Method::TaPpo, 1, Some(Recovered(0.5))),
            ep(Method::TaPpo, 2, Some(Recovered(2.0))),
            ep(Method::TaPpo, 3, Some(Recovered(0.10))),
            ep(Method::TaPpo, 4, Some(CollidedFirst)),
            ep(Method::TaPpo, 5, Some(Recovered(1.0))),
            ep(Method::TaPpo, 6, Some(FaultNotReached)),
            ep(Method::TaPpo, 7, None),
            ep(Method::TaPpo, 8, Some(Recovered(3.0))),
        ];
        // Listed out of order, and seed 9 only here.
        let b = [
            ep(Method::Mpc, 8, Some(Recovered(1.0))),
            ep(Method::Mpc, 5, Some(Unrecovered)),
            ep(Method::Mpc, 4, Some(Recovered(0.2))),
            ep(Method::Mpc, 3, Some(Recovered(0.14))),
            ep(Method::Mpc, 2, Some(Recovered(0.5))),
            ep(Method::Mpc, 1, Some(Recovered(1.5))),
            ep(Method::Mpc, 6, Some(Recovered(0.3))),
            ep(Method::Mpc, 9, Some(Recovered(0.3))),
        ];
        let p = paired_recovery(&a, &b, 0.05);
        // Reached by both, and so paired: 1, 2, 3, 4, 5, 8 (6 not by ta-ppo, 7 has no fault, 9
        // not flown). Differences -1.0, +1.5, -0.04, +8.8, -8.0, +2.0.
        assert_eq!(p.both_reached, 6);
        assert_eq!(p.both_recovered, 4, "1, 2, 3, 8");
        assert_eq!((p.reference_only, p.other_only), (1, 1), "5 and 4");
        assert_eq!((p.reference_sooner, p.ties, p.reference_later), (2, 1, 3));
        let close = |x: f64, y: f64| (x - y).abs() < 1e-6;
        assert!(close(
            p.reference_mean_s.expect("pairs"),
            (0.5 + 2.0 + 0.1 + 9.0 + 1.0 + 3.0) / 6.0
        ));
        assert!(close(
            p.other_mean_s.expect("pairs"),
            (1.5 + 0.5 + 0.14 + 0.2 + 9.0 + 1.0) / 6.0
        ));
        let want = bootstrap_mean(&[
            f64::from(0.5f32) - f64::from(1.5f32),
            f64::from(2.0f32) - f64::from(0.5f32),
            f64::from(0.1f32) - f64::from(0.14f32),
            f64::from(9.0f32) - f64::from(0.2f32),
            f64::from(1.0f32) - f64::from(9.0f32),
            f64::from(3.0f32) - f64::from(1.0f32),
        ]);
        assert_eq!(p.difference_s, want);
        assert!(close(
            p.difference_s.expect("pairs").value,
            (-1.0 + 1.5 - 0.04 + 8.8 - 8.0 + 2.0) / 6.0
        ));

        // A pair with no recovery on either side still pairs its restricted times.
        let none = paired_recovery(&a[3..4], &b[1..2], 0.05);
        assert_eq!(
            (none.both_reached, none.both_recovered),
            (0, 0),
            "seeds 4 and 5"
        );
        let censored = paired_recovery(&a[3..4], &b[2..3], 0.05);
        assert_eq!(censored.both_reached, 1);
        assert_eq!((censored.both_recovered, censored.other_only), (0, 1));
        assert!(close(
            censored.difference_s.expect("a pair").value,
            9.0 - 0.2
        ));
    }
}
