//! SPEC §4's figures, computed the same way for every method from the telemetry rows and the
//! plant's ground truth.

use fsw::Mode;

use super::executive::{EpisodeResult, Outcome};
use super::telemetry::CycleRow;
use stack::method::Method;

/// A command within this of the shadow's on every axis (normalized units: full thrust or
/// torque is 1) flies as the undisturbed flight would (ours; docs/sil.md "Recovery time").
pub const RECOVERY_COMMAND_EPS: f32 = 0.05;
/// How long the recovered conditions must hold, s (SPEC §4).
pub const RECOVERY_HOLD_S: f32 = 1.0;
/// Floor of the navigation-error bound, m: a filter that converged to centimetres before the
/// fault would otherwise make ordinary noise count as disturbance (ours).
pub const NAV_ERROR_FLOOR_M: f32 = 0.1;
/// The share of pre-fault navigation errors the bound covers (SPEC §4: the 95th percentile).
pub const NAV_ERROR_QUANTILE: f64 = 0.95;
/// Window after the onset in which a collision counts as caused by the fault, s (ours).
pub const COLLISION_WINDOW_S: f32 = 2.0;
/// A latch later than this after the fault's last effect ended is not a detection of it, s (ours).
pub const DETECTION_GRACE_S: f32 = 1.0;
/// Distance to the goal inside which a vehicle flies its braking final approach, m (ours). Every
/// method of docs/results.md closes below its cruise speed there, so a fault whose onset falls
/// inside it is "recovered" by SPEC §4 only once the vehicle is on the goal: its recovery time
/// measures the approach as much as the fault, and the results page shows those apart.
pub const FINAL_APPROACH_M: f32 = 5.0;

/// Recovery of one faulted episode (SPEC §4, ours).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Recovery {
    /// Recovered this many seconds after the onset.
    Recovered(f32),
    /// Still disturbed when the episode ended (its restricted time is the rest of the episode).
    Unrecovered,
    /// Collided before recovering (its restricted time is the rest of the episode).
    CollidedFirst,
    /// The episode ended before the fault's onset.
    FaultNotReached,
}

/// Recovery time (SPEC §4, ours): from the onset to the first cycle after which, for
/// [`RECOVERY_HOLD_S`], (a) the flying stack is in Nominal, (b) its command is within
/// [`RECOVERY_COMMAND_EPS`] on every axis of its shadow's (the same stack forked at the onset
/// and fed the frames the plant would have produced without the fault), and (c) its navigation
/// error is within the 95th percentile of its pre-fault errors (floor [`NAV_ERROR_FLOOR_M`]).
/// A fault the controller shrugs off recovers at once; a false latch or a long SafeHold after
/// the onset costs its duration. An episode that reaches the goal while the conditions hold has
/// recovered at the start of that stretch. Row `k` covers `[t_s, t_s + dt]`.
pub fn recovery(rows: &[CycleRow], onset_s: f32, dt: f32) -> Recovery {
    let eps = 1e-4;
    let Some(last) = rows.last() else {
        return Recovery::FaultNotReached;
    };
    if last.t_s + dt < onset_s - eps {
        return Recovery::FaultNotReached;
    }
    let mut pre: Vec<f32> = rows
        .iter()
        .filter(|r| r.t_s + dt <= onset_s + eps && r.nav_valid && r.nav_error_m.is_finite())
        .map(|r| r.nav_error_m)
        .collect();
    pre.sort_by(f32::total_cmp);
    let bound = if pre.is_empty() {
        NAV_ERROR_FLOOR_M
    } else {
        (percentile(&pre, NAV_ERROR_QUANTILE) as f32).max(NAV_ERROR_FLOOR_M)
    };
    let hold = (RECOVERY_HOLD_S / dt).round().max(1.0) as usize;
    let mut run_start: Option<f32> = None;
    let mut run = 0usize;
    for r in rows.iter().filter(|r| r.t_s >= onset_s - eps) {
        if r.collided {
            return Recovery::CollidedFirst;
        }
        let as_shadow = r.shadow_command.is_some_and(|s| {
            let (a, b) = (r.command.to_array(), s.to_array());
            a.iter()
                .zip(&b)
                .all(|(x, y)| (x - y).abs() <= RECOVERY_COMMAND_EPS)
        });
        let ok = r.mode == Mode::Nominal && as_shadow && r.nav_valid && r.nav_error_m <= bound;
        if ok {
            let start = *run_start.get_or_insert(r.t_s);
            run += 1;
            if run >= hold || r.success {
                return Recovery::Recovered((start - onset_s).max(0.0));
            }
        } else {
            run_start = None;
            run = 0;
            if r.success {
                return Recovery::Unrecovered;
            }
        }
    }
    Recovery::Unrecovered
}

/// The restricted recovery time of an episode, s: its recovery time, or the rest of the
/// episode after the onset for one that never recovered or collided first; `None` when the
/// fault was not reached. Averaging it over every faulted episode, no method gains by
/// dropping its hard cases.
pub fn restricted_recovery_s(
    recovery: Recovery,
    rows: &[CycleRow],
    onset_s: f32,
    dt: f32,
) -> Option<f32> {
    match recovery {
        Recovery::Recovered(t) => Some(t),
        Recovery::Unrecovered | Recovery::CollidedFirst => {
            rows.last().map(|r| (r.t_s + dt - onset_s).max(0.0))
        }
        Recovery::FaultNotReached => None,
    }
}

/// The distance to the goal at time `t_s`: that of the last row ending by then, `d0` before
/// the first (row `k` covers `[t_s, t_s + dt]` and carries the distance at its end).
pub fn distance_at(d0: f32, rows: &[CycleRow], t_s: f32, dt: f32) -> f32 {
    let eps = 1e-4;
    rows.iter()
        .take_while(|r| r.t_s + dt <= t_s + eps)
        .last()
        .map_or(d0, |r| r.distance_m)
}

/// Seconds from the first cycle that ends within [`FINAL_APPROACH_M`] of the goal to the end
/// of a successful episode (`None` unless it succeeded).
pub fn final_approach_s(outcome: Outcome, rows: &[CycleRow]) -> Option<f32> {
    if outcome != Outcome::Success {
        return None;
    }
    let first = rows.iter().find(|r| r.distance_m <= FINAL_APPROACH_M)?;
    Some(rows.last()?.t_s - first.t_s)
}

/// The figures of one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeMetrics {
    /// Method flown.
    pub method: Method,
    /// Episode seed.
    pub seed: u64,
    /// How it ended.
    pub outcome: Outcome,
    /// Name of the scheduled fault, if any.
    pub fault: Option<&'static str>,
    /// Its onset, s.
    pub onset_s: Option<f32>,
    /// The distance to the goal at the onset, m (`None` without a fault that fired).
    pub onset_distance_m: Option<f32>,
    /// Recovery (SPEC §4).
    pub recovery: Option<Recovery>,
    /// [`restricted_recovery_s`]: the recovery time, or the rest of the episode when
    /// unrecovered; `None` without a fault that fired.
    pub recovery_s: Option<f32>,
    /// Onset to latch, s, for methods with a fault module; `None` if not detected.
    pub detection_latency_s: Option<f32>,
    /// Onset to the first Nominal cycle after the latch, s.
    pub back_to_nominal_s: Option<f32>,
    /// A collision within 2 s after the onset.
    pub collision_after_fault: bool,
    /// Episodic reward.
    pub reward: f64,
    /// Cycles flown.
    pub cycles: usize,
    /// Cycles per mode, by mode code.
    pub mode_cycles: [usize; 5],
    /// A success's final approach: from within [`FINAL_APPROACH_M`] to the goal, s.
    pub final_approach_s: Option<f32>,
}

impl EpisodeMetrics {
    /// Computes the figures of an episode.
    pub fn of(ep: &EpisodeResult, dt: f32) -> Self {
        let d0 = {
            let (s, g) = (ep.reset.start_m, ep.reset.goal_m);
            ((s[0] - g[0]).powi(2) + (s[1] - g[1]).powi(2) + (s[2] - g[2]).powi(2)).sqrt()
        };
        let event = ep.reset.faults.first();
        let onset = event.map(|e| e.onset_s);
        let recovery = onset.map(|o| recovery(&ep.rows, o, dt));
        let recovery_s = onset
            .zip(recovery)
            .and_then(|(o, r)| restricted_recovery_s(r, &ep.rows, o, dt));
        let reached = matches!(recovery, Some(r) if r != Recovery::FaultNotReached);
        let mut detection = None;
        let mut back = None;
        if let (Some(e), true, true) = (event, reached, ep.method.has_fault_module()) {
            let deadline = e.clear_s().map_or(f32::INFINITY, |c| c + DETECTION_GRACE_S);
            if let Some(i) = ep
                .rows
                .iter()
                .position(|r| r.t_s >= e.onset_s && r.latched && r.t_s <= deadline)
            {
                detection = Some(ep.rows[i].t_s - e.onset_s);
                back = ep.rows[i..]
                    .iter()
                    .find(|r| r.mode == Mode::Nominal)
                    .map(|r| r.t_s - e.onset_s);
            }
        }
        let collision_after_fault = onset.is_some_and(|o| {
            ep.rows
                .iter()
                .any(|r| r.collided && r.t_s + dt >= o && r.t_s + dt <= o + COLLISION_WINDOW_S)
        });
        let mut mode_cycles = [0usize; 5];
        for r in &ep.rows {
            mode_cycles[r.mode as usize] += 1;
        }
        EpisodeMetrics {
            method: ep.method,
            seed: ep.seed,
            outcome: ep.outcome,
            fault: event.map(|e| e.kind.name()),
            onset_s: onset,
            onset_distance_m: onset
                .filter(|_| reached)
                .map(|o| distance_at(d0, &ep.rows, o, dt)),
            recovery,
            recovery_s,
            detection_latency_s: detection,
            back_to_nominal_s: back,
            collision_after_fault,
            reward: ep.total_reward,
            cycles: ep.rows.len(),
            mode_cycles,
            final_approach_s: final_approach_s(ep.outcome, &ep.rows),
        }
    }
}

/// Table I's row of one method, plus the counts behind it.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodSummary {
    /// Method.
    pub method: Method,
    /// Episodes flown.
    pub episodes: usize,
    /// Successes.
    pub successes: usize,
    /// Episodes whose fault fired.
    pub faults_reached: usize,
    /// Recovered episodes.
    pub recovered: usize,
    /// Restricted mean recovery time over every faulted episode (unrecovered ones counted to
    /// the episode's end), s.
    pub mean_recovery_s: Option<f64>,
    /// Median of the same, s.
    pub median_recovery_s: Option<f64>,
    /// Faulted episodes that never recovered (collisions excluded).
    pub unrecovered: usize,
    /// Faulted episodes that collided before recovering.
    pub collided_before_recovery: usize,
    /// Faults the latch caught (methods with a fault module).
    pub detected: usize,
    /// Mean detection latency of those, s.
    pub mean_detection_s: Option<f64>,
    /// Mean onset-to-Nominal time after a detection, s.
    pub mean_back_to_nominal_s: Option<f64>,
    /// Collisions within 2 s of a fault.
    pub collisions_after_fault: usize,
    /// Mean episodic reward.
    pub mean_reward: f64,
    /// Decision latency percentiles over every cycle of every episode, ms.
    pub latency_p50_ms: f64,
    /// 99th percentile, ms.
    pub latency_p99_ms: f64,
    /// Decisions behind the percentiles.
    pub decisions: usize,
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Nearest-rank percentile of a sorted slice (`q` in [0, 1]).
pub fn percentile(sorted: &[f32], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = (q * sorted.len() as f64).ceil().max(1.0) as usize;
    f64::from(sorted[rank.min(sorted.len()) - 1])
}

impl MethodSummary {
    /// Aggregates a method's episodes.
    pub fn of(method: Method, episodes: &[EpisodeResult], metrics: &[EpisodeMetrics]) -> Self {
        let mut lat: Vec<f32> = episodes
            .iter()
            .flat_map(|e| e.latency_us.iter().copied())
            .collect();
        lat.sort_by(f32::total_cmp);
        let recovered = metrics
            .iter()
            .filter(|m| matches!(m.recovery, Some(Recovery::Recovered(_))))
            .count();
        let mut rec: Vec<f32> = metrics.iter().filter_map(|m| m.recovery_s).collect();
        rec.sort_by(f32::total_cmp);
        let rec_mean: Vec<f64> = rec.iter().map(|&t| f64::from(t)).collect();
        let count = |f: &dyn Fn(&EpisodeMetrics) -> bool| metrics.iter().filter(|m| f(m)).count();
        let det: Vec<f64> = metrics
            .iter()
            .filter_map(|m| m.detection_latency_s.map(f64::from))
            .collect();
        let back: Vec<f64> = metrics
            .iter()
            .filter_map(|m| m.back_to_nominal_s.map(f64::from))
            .collect();
        let rewards: Vec<f64> = metrics.iter().map(|m| m.reward).collect();
        MethodSummary {
            method,
            episodes: metrics.len(),
            successes: count(&|m| m.outcome == Outcome::Success),
            faults_reached: count(
                &|m| matches!(m.recovery, Some(r) if r != Recovery::FaultNotReached),
            ),
            recovered,
            mean_recovery_s: mean(&rec_mean),
            median_recovery_s: (!rec.is_empty()).then(|| percentile(&rec, 0.5)),
            unrecovered: count(&|m| m.recovery == Some(Recovery::Unrecovered)),
            collided_before_recovery: count(&|m| m.recovery == Some(Recovery::CollidedFirst)),
            detected: det.len(),
            mean_detection_s: mean(&det),
            mean_back_to_nominal_s: mean(&back),
            collisions_after_fault: count(&|m| m.collision_after_fault),
            mean_reward: mean(&rewards).unwrap_or(0.0),
            latency_p50_ms: percentile(&lat, 0.50) / 1000.0,
            latency_p99_ms: percentile(&lat, 0.99) / 1000.0,
            decisions: lat.len(),
        }
    }

    /// Success rate, %.
    pub fn success_pct(&self) -> f64 {
        if self.episodes == 0 {
            0.0
        } else {
            100.0 * self.successes as f64 / self.episodes as f64
        }
    }
}
