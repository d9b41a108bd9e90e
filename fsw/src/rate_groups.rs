//! The rate-group executive: one static table, a 50 ms major frame, deterministic order, time from
//! an injected [`Clock`], and cycle-slip detection after F Prime's ActiveRateGroup
//! (FSW-010..FSW-015).
//!
//! Every 50 ms tick runs the groups that are due, in table order. A group whose execution exceeds
//! its budget has *slipped*: the slip is counted, raises a throttled event, and telemetry carries
//! the slip count and the maximum execution time per group.

use crate::events::{EventKind, EventLog, Throttle};
use crate::icd::{MAJOR_FRAME_US, NUM_RATE_GROUPS};

/// The flight clock, injected so that host tests and SIL can run on simulated time.
pub trait Clock {
    /// Monotonic time, µs.
    fn now_us(&self) -> u64;
}

/// The rate groups. The discriminants index the per-group telemetry arrays (an ICD value, fixed);
/// the order the groups run in within a frame is the table's, `RATE_GROUPS`.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum GroupId {
    /// 20 Hz: π_θ's heads, π_safe, the MPC, FDIR, mode manager, controller selection, actuator
    /// guard.
    Gnc = 0,
    /// 20 Hz: navigation filter, LiDAR obstacles, tokenizers, ViT, detector scores.
    Perception = 1,
    /// 1 Hz: telemetry downlink, health counters.
    Housekeeping = 2,
}

impl GroupId {
    /// Index into per-group arrays.
    pub const fn index(self) -> usize {
        self as usize
    }
}

/// One row of the rate-group table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RateGroupSpec {
    /// Which group.
    pub id: GroupId,
    /// Name for logs and docs.
    pub name: &'static str,
    /// Runs every `divider` major frames.
    pub divider: u32,
    /// On ticks where `tick % divider == offset` (spreads slow groups over the frame sequence).
    pub offset: u32,
    /// Execution budget per run, µs; more is a cycle slip.
    pub budget_us: u32,
}

impl RateGroupSpec {
    /// Rate in Hz.
    pub const fn rate_hz(&self) -> u32 {
        1_000_000 / (MAJOR_FRAME_US * self.divider)
    }

    /// Whether the group runs on `tick`.
    pub const fn is_due(&self, tick: u32) -> bool {
        // A zero divider (only an upset table holds one) runs the group never, not a panic.
        match tick.checked_rem(self.divider) {
            Some(r) => r == self.offset,
            None => false,
        }
    }
}

/// The static rate-group table (FSW-010), in the order the groups run within a frame. Budgets add
/// up to less than the 50 ms frame, so a tick in which no group slips always fits the frame.
///
/// Perception runs at 20 Hz, before GNC in the same frame: every 50 ms decision of the paper's
/// cycle reads a z_perct of this frame's sensors, as the policy was trained (the LiDAR sweeps at
/// 10 Hz; between sweeps its grid tokens are encoded from the held sweep). Housekeeping runs last,
/// in the frame's slack.
pub const RATE_GROUPS: [RateGroupSpec; NUM_RATE_GROUPS] = [
    RateGroupSpec {
        id: GroupId::Perception,
        name: "perception",
        divider: 1,
        offset: 0,
        budget_us: 20_000,
    },
    RateGroupSpec {
        id: GroupId::Gnc,
        name: "gnc",
        divider: 1,
        offset: 0,
        budget_us: 25_000,
    },
    RateGroupSpec {
        id: GroupId::Housekeeping,
        name: "housekeeping",
        divider: 20,
        offset: 1,
        budget_us: 4_000,
    },
];

/// The table the scheduler reads: [`RATE_GROUPS`] as program data, so that the housekeeping scrub
/// checks the very bytes the scheduler runs by (FSW-091).
pub static RATE_GROUP_TABLE: [RateGroupSpec; NUM_RATE_GROUPS] = RATE_GROUPS;

// The table names every group once, perception before GNC (GNC flies what perception produced
// this frame), and fits the frame; checked at compile time.
const _: () = {
    let mut i = 0;
    let mut sum = 0;
    let mut seen = 0u32;
    while i < NUM_RATE_GROUPS {
        let bit = 1u32 << RATE_GROUPS[i].id.index();
        assert!(seen & bit == 0);
        seen |= bit;
        assert!(RATE_GROUPS[i].divider > 0 && RATE_GROUPS[i].offset < RATE_GROUPS[i].divider);
        sum += RATE_GROUPS[i].budget_us;
        i += 1;
    }
    assert!(seen == (1u32 << NUM_RATE_GROUPS) - 1);
    assert!(position(GroupId::Perception) < position(GroupId::Gnc));
    assert!(sum <= MAJOR_FRAME_US);
};

/// Row of `id` in [`RATE_GROUPS`] (every group has one: checked at compile time above).
const fn position(id: GroupId) -> usize {
    let mut i = 0;
    while i < NUM_RATE_GROUPS {
        if RATE_GROUPS[i].id as u8 == id as u8 {
            return i;
        }
        i += 1;
    }
    NUM_RATE_GROUPS
}

/// The table's row of `id`.
pub const fn rate_group(id: GroupId) -> &'static RateGroupSpec {
    // In range: the compile-time check above finds every group in the table.
    &RATE_GROUPS[position(id)]
}

/// Slip events raised per group before the throttle holds them back (F Prime's default is 5).
pub const SLIP_EVENT_THROTTLE: u16 = 5;

/// The work behind the groups: the executive calls `run` for each due group, in table order.
pub trait RateGroupHandler {
    /// Runs `group` for major frame `tick`; events it raises go to `events`.
    fn run(&mut self, group: GroupId, tick: u32, events: &mut EventLog);

    /// `group`'s run this tick went over its budget (called after its slip is counted, before
    /// the next group runs): the later groups of the frame may treat its output as late.
    fn slipped(&mut self, _group: GroupId) {}
}

/// Per-group statistics, as telemetry reports them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GroupStats {
    /// Runs since init.
    pub runs: u32,
    /// Slips since init.
    pub slips: u32,
    /// Execution time of the last run, µs.
    pub last_exec_us: u32,
    /// Maximum execution time since init, µs.
    pub max_exec_us: u32,
}

/// The executive's state.
#[derive(Debug, Clone)]
pub struct Scheduler {
    tick: u32,
    stats: [GroupStats; NUM_RATE_GROUPS],
    throttles: [Throttle; NUM_RATE_GROUPS],
}

impl Default for Scheduler {
    fn default() -> Self {
        Self::new()
    }
}

impl Scheduler {
    /// A scheduler at tick 0.
    pub const fn new() -> Self {
        Scheduler {
            tick: 0,
            stats: [GroupStats {
                runs: 0,
                slips: 0,
                last_exec_us: 0,
                max_exec_us: 0,
            }; NUM_RATE_GROUPS],
            throttles: [Throttle::new(SLIP_EVENT_THROTTLE); NUM_RATE_GROUPS],
        }
    }

    /// The next tick to run.
    pub fn tick(&self) -> u32 {
        self.tick
    }

    /// Statistics per group, in table order.
    pub fn stats(&self) -> &[GroupStats; NUM_RATE_GROUPS] {
        &self.stats
    }

    /// Slip events held back by the throttle, per group.
    pub fn suppressed_slips(&self) -> [u32; NUM_RATE_GROUPS] {
        let mut out = [0; NUM_RATE_GROUPS];
        for (o, t) in out.iter_mut().zip(self.throttles.iter()) {
            *o = t.suppressed();
        }
        out
    }

    /// Lets slip events through again (ground command CLEAR_THROTTLES).
    pub fn reset_throttles(&mut self) {
        for t in self.throttles.iter_mut() {
            t.reset();
        }
    }

    /// Runs one major frame: every due group in table order, timed with `clock`. Slips are stamped
    /// with `cycle` (the GNC cycle counter) in `events`.
    pub fn run_tick<C: Clock, H: RateGroupHandler>(
        &mut self,
        clock: &C,
        handler: &mut H,
        cycle: u32,
        events: &mut EventLog,
    ) {
        let tick = self.tick;
        // Read through black_box, like the mode table: the scrub checks what this loop reads.
        for spec in core::hint::black_box(&RATE_GROUP_TABLE).iter() {
            if !spec.is_due(tick) {
                continue;
            }
            let start = clock.now_us();
            handler.run(spec.id, tick, events);
            let elapsed = clock.now_us().saturating_sub(start);
            let exec_us = u32::try_from(elapsed).unwrap_or(u32::MAX);
            let i = spec.id.index();
            let st = &mut self.stats[i];
            st.runs = st.runs.saturating_add(1);
            st.last_exec_us = exec_us;
            st.max_exec_us = st.max_exec_us.max(exec_us);
            if exec_us > spec.budget_us {
                st.slips = st.slips.saturating_add(1);
                handler.slipped(spec.id);
                if self.throttles[i].allow() {
                    events.raise(
                        cycle,
                        EventKind::CycleSlip {
                            group: spec.id,
                            exec_us,
                            budget_us: spec.budget_us,
                        },
                    );
                }
            }
        }
        self.tick = tick.wrapping_add(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::cell::Cell;

    /// A clock that advances only when a handler burns time.
    struct SimClock(Cell<u64>);
    impl Clock for SimClock {
        fn now_us(&self) -> u64 {
            self.0.get()
        }
    }

    struct Burner<'a> {
        clock: &'a SimClock,
        cost_us: [u64; NUM_RATE_GROUPS],
        order: heapless::Vec<(u32, GroupId), 256>,
        /// (groups run so far, the group that slipped).
        slipped: heapless::Vec<(usize, GroupId), 16>,
    }
    impl RateGroupHandler for Burner<'_> {
        fn run(&mut self, group: GroupId, tick: u32, _events: &mut EventLog) {
            let c = &self.clock.0;
            c.set(c.get() + self.cost_us[group.index()]);
            let _ = self.order.push((tick, group));
        }
        fn slipped(&mut self, group: GroupId) {
            let _ = self.slipped.push((self.order.len(), group));
        }
    }

    /// FSW-010, FSW-011: 20 / 20 / 1 Hz from the table; within a tick perception, then GNC, then
    /// housekeeping.
    #[test]
    fn fsw_010_rates_and_order() {
        assert_eq!(RATE_GROUPS.map(|g| g.rate_hz()), [20, 20, 1]);
        assert_eq!(rate_group(GroupId::Perception).budget_us, 20_000);
        for id in [GroupId::Gnc, GroupId::Perception, GroupId::Housekeeping] {
            assert_eq!(rate_group(id).id, id);
        }
        let clock = SimClock(Cell::new(0));
        let mut h = Burner {
            clock: &clock,
            cost_us: [10, 10, 10],
            order: heapless::Vec::new(),
            slipped: heapless::Vec::new(),
        };
        let mut s = Scheduler::new();
        let mut ev = EventLog::new();
        for t in 0..40 {
            s.run_tick(&clock, &mut h, t, &mut ev);
        }
        let runs = s.stats().map(|g| g.runs);
        assert_eq!(
            runs,
            [40, 40, 2],
            "indexed by GroupId: gnc, perception, housekeeping"
        );
        let on = |tick: u32| -> heapless::Vec<GroupId, 4> {
            h.order
                .iter()
                .filter(|(t, _)| *t == tick)
                .map(|(_, g)| *g)
                .collect()
        };
        assert_eq!(
            &on(1)[..],
            &[GroupId::Perception, GroupId::Gnc, GroupId::Housekeeping]
        );
        assert_eq!(&on(2)[..], &[GroupId::Perception, GroupId::Gnc]);
        assert_eq!(s.stats()[0].slips, 0);
        assert!(h.slipped.is_empty());
        assert!(ev.is_empty());
    }

    /// FSW-012: the handler hears of a slip before the frame's next group runs, so GNC can treat
    /// a late perception's output as late.
    #[test]
    fn fsw_012_slip_reported_before_the_next_group() {
        let clock = SimClock(Cell::new(0));
        let over = u64::from(rate_group(GroupId::Perception).budget_us) + 1;
        let mut h = Burner {
            clock: &clock,
            cost_us: [10, over, 10],
            order: heapless::Vec::new(),
            slipped: heapless::Vec::new(),
        };
        let mut s = Scheduler::new();
        let mut ev = EventLog::new();
        s.run_tick(&clock, &mut h, 0, &mut ev);
        assert_eq!(&h.slipped[..], &[(1, GroupId::Perception)]);
        assert_eq!(s.stats()[GroupId::Perception.index()].slips, 1);
        assert_eq!(s.stats()[GroupId::Gnc.index()].slips, 0);
    }

    /// FSW-012, FSW-013: a forced overrun is counted, raises an event, shows in max exec time, and
    /// the throttle holds back events past its limit until reset.
    #[test]
    fn fsw_012_forced_overrun_slips_and_throttles() {
        let clock = SimClock(Cell::new(0));
        let mut h = Burner {
            clock: &clock,
            cost_us: [30_000, 100, 100],
            order: heapless::Vec::new(),
            slipped: heapless::Vec::new(),
        };
        let mut s = Scheduler::new();
        let mut ev = EventLog::new();
        for t in 0..12 {
            s.run_tick(&clock, &mut h, t, &mut ev);
        }
        let gnc = s.stats()[GroupId::Gnc.index()];
        assert_eq!(gnc.slips, 12);
        assert_eq!(gnc.max_exec_us, 30_000);
        assert_eq!(s.stats()[GroupId::Perception.index()].slips, 0);
        let slip_events = ev
            .iter()
            .filter(|e| {
                matches!(
                    e.kind,
                    EventKind::CycleSlip {
                        group: GroupId::Gnc,
                        ..
                    }
                )
            })
            .count();
        assert_eq!(slip_events, SLIP_EVENT_THROTTLE as usize);
        assert_eq!(s.suppressed_slips()[0], 12 - u32::from(SLIP_EVENT_THROTTLE));

        s.reset_throttles();
        s.run_tick(&clock, &mut h, 12, &mut ev);
        let slip_events = ev
            .iter()
            .filter(|e| matches!(e.kind, EventKind::CycleSlip { .. }))
            .count();
        assert_eq!(slip_events, SLIP_EVENT_THROTTLE as usize + 1);
    }

    /// FSW-012: a run exactly at budget is not a slip; one microsecond over is.
    #[test]
    fn fsw_012_budget_boundary() {
        let clock = SimClock(Cell::new(0));
        let budget = u64::from(rate_group(GroupId::Gnc).budget_us);
        let mut h = Burner {
            clock: &clock,
            cost_us: [budget, 0, 0],
            order: heapless::Vec::new(),
            slipped: heapless::Vec::new(),
        };
        let mut s = Scheduler::new();
        let mut ev = EventLog::new();
        s.run_tick(&clock, &mut h, 0, &mut ev);
        assert_eq!(s.stats()[0].slips, 0);
        h.cost_us[0] = budget + 1;
        s.run_tick(&clock, &mut h, 1, &mut ev);
        assert_eq!(s.stats()[0].slips, 1);
    }
}
