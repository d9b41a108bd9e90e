//! Real-time SIL runs: the executive paced at one 50 ms frame per 50 ms of wall time, the flight
//! core timing its rate groups by the wall clock (`stack::ExecClock::Wall`), and what each group
//! took against its budget in the one rate-group table (`fsw::rate_groups::RATE_GROUPS`).

use std::time::{Duration, Instant};

use fsw::icd::{MAJOR_FRAME_US, NUM_RATE_GROUPS};
use fsw::rate_groups::{GroupStats, RATE_GROUPS};

use super::metrics::percentile;

/// What one real-time episode's rate groups took.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BudgetLog {
    /// Execution time of every run, µs, per group (indexed by `GroupId`).
    pub exec_us: [Vec<u32>; NUM_RATE_GROUPS],
    /// Slips the core counted, per group (its telemetry's count at the episode's end).
    pub slips: [u32; NUM_RATE_GROUPS],
    /// Frames flown.
    pub frames: u32,
    /// Frames in which every group that ran stayed within its budget.
    pub frames_met: u32,
    /// Frames that started after their slot: the previous frame's flight software, plant step
    /// and shadow stack together ran past 50 ms, so the host did not keep real time.
    pub frames_late: u32,
}

/// Paces the executive and logs each frame's group times.
#[derive(Debug)]
pub struct Pacer {
    start: Instant,
    prev: [GroupStats; NUM_RATE_GROUPS],
    log: BudgetLog,
}

impl Pacer {
    /// A pacer whose frame 0 starts now.
    pub fn start() -> Self {
        Pacer {
            start: Instant::now(),
            prev: [GroupStats::default(); NUM_RATE_GROUPS],
            log: BudgetLog::default(),
        }
    }

    /// Waits for frame `cycle`'s slot; a frame whose slot has already passed starts at once and
    /// is counted late.
    pub fn wait_for(&mut self, cycle: u32) {
        let slot = self.start + Duration::from_micros(u64::from(cycle) * u64::from(MAJOR_FRAME_US));
        let now = Instant::now();
        if now < slot {
            std::thread::sleep(slot - now);
        } else if cycle > 0 && now - slot > Duration::from_micros(u64::from(MAJOR_FRAME_US) / 50) {
            // More than 1 ms behind its slot (sleep's own jitter is well under that).
            self.log.frames_late += 1;
        }
    }

    /// Logs the frame just flown from the core's scheduler statistics: each group whose run
    /// count moved ran this frame, for its `last_exec_us`.
    pub fn frame_done(&mut self, stats: &[GroupStats; NUM_RATE_GROUPS]) {
        let mut met = true;
        for spec in RATE_GROUPS {
            let i = spec.id.index();
            if stats[i].runs != self.prev[i].runs {
                self.log.exec_us[i].push(stats[i].last_exec_us);
                met &= stats[i].last_exec_us <= spec.budget_us;
            }
            self.log.slips[i] = stats[i].slips;
        }
        self.prev = *stats;
        self.log.frames += 1;
        self.log.frames_met += u32::from(met);
    }

    /// The log of the frames flown.
    pub fn finish(self) -> BudgetLog {
        self.log
    }
}

/// One group's times over a set of real-time episodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroupBudget {
    /// The group's table name.
    pub name: &'static str,
    /// Its budget, µs.
    pub budget_us: u32,
    /// Runs.
    pub runs: usize,
    /// Median, 99th percentile and maximum execution time, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Maximum, µs.
    pub max_us: u32,
    /// Runs over budget (slips).
    pub slips: u32,
}

/// The latency budget report's figures over `logs`: per group in table order, and the frames.
#[derive(Debug, Clone, PartialEq)]
pub struct BudgetSummary {
    /// Per group, in table order.
    pub groups: Vec<GroupBudget>,
    /// Frames flown.
    pub frames: u32,
    /// Frames in which every group met its budget.
    pub frames_met: u32,
    /// Frames that started late (the host did not keep real time).
    pub frames_late: u32,
}

impl BudgetSummary {
    /// Sums `logs` (`None` if there are none).
    pub fn of<'a>(logs: impl IntoIterator<Item = &'a BudgetLog>) -> Option<Self> {
        let logs: Vec<&BudgetLog> = logs.into_iter().collect();
        if logs.is_empty() {
            return None;
        }
        let groups = RATE_GROUPS
            .iter()
            .map(|spec| {
                let i = spec.id.index();
                let mut t: Vec<f32> = logs
                    .iter()
                    .flat_map(|l| l.exec_us[i].iter().map(|&x| x as f32))
                    .collect();
                t.sort_by(f32::total_cmp);
                GroupBudget {
                    name: spec.name,
                    budget_us: spec.budget_us,
                    runs: t.len(),
                    p50_us: percentile(&t, 0.5),
                    p99_us: percentile(&t, 0.99),
                    max_us: logs
                        .iter()
                        .flat_map(|l| l.exec_us[i].iter().copied())
                        .max()
                        .unwrap_or(0),
                    slips: logs.iter().map(|l| l.slips[i]).sum(),
                }
            })
            .collect();
        Some(BudgetSummary {
            groups,
            frames: logs.iter().map(|l| l.frames).sum(),
            frames_met: logs.iter().map(|l| l.frames_met).sum(),
            frames_late: logs.iter().map(|l| l.frames_late).sum(),
        })
    }
}
