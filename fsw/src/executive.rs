//! The flight core as a flight executive links it: [`FlightCore`] owns the rate-group scheduler,
//! the FDIR state, the event ring and the telemetry ring, all sized at compile time.
//!
//! Each call of [`FlightCore::step`] is one 50 ms major frame. The GNC group runs
//! [`fdir_step`](crate::fdir::fdir_step) on the cycle's inputs; the perception and housekeeping
//! groups run the executive's own work through [`GroupWork`] (the ViT and the detector live outside
//! the core, in `models`). Ports: [`CycleInputs`] in; [`CycleOutputs`], [`TelemetryFrame`]s and
//! [`Event`]s out.

use heapless::HistoryBuf;

use crate::events::{Event, EventKind, EventLog, Port, Throttle};
use crate::fdir::{fdir_step, CoreConfig, FdirDecision, FdirState};
use crate::icd::{
    Channel, CommandSource, CycleInputs, CycleOutputs, TelemetryFrame, NO_CYCLE, NUM_RATE_GROUPS,
};
use crate::modes::Mode;
use crate::rate_groups::{Clock, GroupId, RateGroupHandler, Scheduler};

/// Telemetry frames kept (the newest; one per GNC cycle, so 3.2 s at 20 Hz).
pub const TELEMETRY_CAPACITY: usize = 64;
/// Events raised per port (and for sanitized commands) before the throttle holds them back.
pub const INPUT_EVENT_THROTTLE: u16 = 5;

/// Work the executive runs in the perception and housekeeping groups.
pub trait GroupWork {
    /// Perception group (10 Hz): tokenizers, ViT, detector.
    fn perception(&mut self, _tick: u32, _events: &mut EventLog) {}
    /// Housekeeping group (1 Hz): downlink, health.
    fn housekeeping(&mut self, _tick: u32, _events: &mut EventLog) {}
}

/// No extra work: the caller computed everything before `step` (the C ABI's case).
impl GroupWork for () {}

/// The flight core.
#[derive(Debug, Clone)]
pub struct FlightCore {
    cfg: CoreConfig,
    fdir: FdirState,
    scheduler: Scheduler,
    events: EventLog,
    telemetry: HistoryBuf<TelemetryFrame, TELEMETRY_CAPACITY>,
    cycle: u32,
    last: CycleOutputs,
    inputs_rejected: u32,
    commands_sanitized: u32,
    port_throttles: [Throttle; Port::COUNT],
    sanitize_throttle: Throttle,
}

impl FlightCore {
    /// A core at power-on (mode Boot, cycle 0).
    pub fn new(cfg: CoreConfig) -> Self {
        FlightCore {
            cfg,
            fdir: FdirState::boot(0),
            scheduler: Scheduler::new(),
            events: EventLog::new(),
            telemetry: HistoryBuf::new(),
            cycle: 0,
            last: CycleOutputs::default(),
            inputs_rejected: 0,
            commands_sanitized: 0,
            port_throttles: [Throttle::new(INPUT_EVENT_THROTTLE); Port::COUNT],
            sanitize_throttle: Throttle::new(INPUT_EVENT_THROTTLE),
        }
    }

    /// Runs one major frame and returns the GNC decision.
    pub fn step<C: Clock, W: GroupWork>(
        &mut self,
        clock: &C,
        inputs: &CycleInputs,
        work: &mut W,
    ) -> CycleOutputs {
        let cycle = self.cycle;
        let mut tick = Tick {
            cfg: &self.cfg,
            state: &self.fdir,
            inputs,
            cycle,
            work,
            decision: None,
        };
        self.scheduler
            .run_tick(clock, &mut tick, cycle, &mut self.events);
        let decision = tick.decision.take();

        let outputs = match decision {
            Some(d) => self.commit(d),
            // Unreachable with the static table (GNC runs every tick); fail safe regardless.
            None => CycleOutputs {
                cycle,
                mode: self.fdir.mode.mode as u8,
                source: CommandSource::Zero as u8,
                ..CycleOutputs::default()
            },
        };
        self.last = outputs;
        self.telemetry.write(self.frame(inputs.time_us));
        self.cycle = cycle.wrapping_add(1);
        outputs
    }

    /// Stores a decision and raises its events through the throttles.
    fn commit(&mut self, d: FdirDecision) -> CycleOutputs {
        let cycle = d.outputs.cycle;
        if d.clear_throttles {
            self.scheduler.reset_throttles();
            for t in self.port_throttles.iter_mut() {
                t.reset();
            }
            self.sanitize_throttle.reset();
        }
        for kind in d.events {
            let allow = match kind {
                EventKind::InputRejected { port, .. } => {
                    self.inputs_rejected = self.inputs_rejected.saturating_add(1);
                    self.port_throttles[port as usize].allow()
                }
                EventKind::CommandSanitized { .. } => {
                    self.commands_sanitized = self.commands_sanitized.saturating_add(1);
                    self.sanitize_throttle.allow()
                }
                _ => true,
            };
            if allow {
                self.events.raise(cycle, kind);
            }
        }
        self.fdir = d.state;
        d.outputs
    }

    fn frame(&self, time_us: u64) -> TelemetryFrame {
        let l = &self.fdir.latch;
        let stats = self.scheduler.stats();
        let mut slips = [0; NUM_RATE_GROUPS];
        let mut max_exec_us = [0; NUM_RATE_GROUPS];
        for (i, s) in stats.iter().enumerate() {
            slips[i] = s.slips;
            max_exec_us[i] = s.max_exec_us;
        }
        TelemetryFrame {
            cycle: self.last.cycle,
            time_us,
            mode: self.last.mode,
            source: self.last.source,
            command: self.last.command,
            scores: l.last_scores,
            tau: self.cfg.latch.tau(),
            fault_latched: l.is_latched(),
            attributed_channel: l.attribution.map_or(255, |c: Channel| c as u8),
            fault_onset_cycle: l.onset_cycle.unwrap_or(NO_CYCLE),
            fault_latch_cycle: l.latch_cycle.unwrap_or(NO_CYCLE),
            fault_clear_cycle: l.clear_cycle.unwrap_or(NO_CYCLE),
            slips,
            max_exec_us,
            inputs_rejected: self.inputs_rejected,
            commands_sanitized: self.commands_sanitized,
            events_total: self.events.total(),
            events_dropped: self.events.dropped(),
        }
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.fdir.mode.mode
    }

    /// The next GNC cycle to run.
    pub fn cycle(&self) -> u32 {
        self.cycle
    }

    /// The configuration in force.
    pub fn config(&self) -> &CoreConfig {
        &self.cfg
    }

    /// The FDIR state (latch and mode manager).
    pub fn fdir_state(&self) -> &FdirState {
        &self.fdir
    }

    /// The scheduler's statistics.
    pub fn scheduler(&self) -> &Scheduler {
        &self.scheduler
    }

    /// The newest telemetry frame.
    pub fn latest_telemetry(&self) -> Option<&TelemetryFrame> {
        self.telemetry.recent()
    }

    /// Retained telemetry frames, oldest first.
    pub fn telemetry(&self) -> impl Iterator<Item = &TelemetryFrame> {
        self.telemetry.oldest_ordered()
    }

    /// Takes the oldest unread event.
    pub fn pop_event(&mut self) -> Option<Event> {
        self.events.pop()
    }

    /// Unread events, oldest first.
    pub fn events(&self) -> &EventLog {
        &self.events
    }
}

/// The scheduler's view of one major frame.
struct Tick<'a, W> {
    cfg: &'a CoreConfig,
    state: &'a FdirState,
    inputs: &'a CycleInputs,
    cycle: u32,
    work: &'a mut W,
    decision: Option<FdirDecision>,
}

impl<W: GroupWork> RateGroupHandler for Tick<'_, W> {
    fn run(&mut self, group: GroupId, tick: u32, events: &mut EventLog) {
        match group {
            GroupId::Gnc => {
                self.decision = Some(fdir_step(self.cfg, self.state, self.cycle, self.inputs));
            }
            GroupId::Perception => self.work.perception(tick, events),
            GroupId::Housekeeping => self.work.housekeeping(tick, events),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::events::Rejection;
    use core::cell::Cell;

    struct Ticking(Cell<u64>);
    impl Clock for Ticking {
        fn now_us(&self) -> u64 {
            let t = self.0.get();
            self.0.set(t + 10);
            t
        }
    }

    /// FSW-060: one telemetry frame per cycle, the newest TELEMETRY_CAPACITY kept, in order.
    #[test]
    fn fsw_060_telemetry_ring() {
        let clock = Ticking(Cell::new(0));
        let mut core = FlightCore::new(CoreConfig::default());
        let n = TELEMETRY_CAPACITY as u32 + 36;
        for c in 0..n {
            let inputs = CycleInputs {
                time_us: u64::from(c) * 50_000,
                ..CycleInputs::default()
            };
            core.step(&clock, &inputs, &mut ());
        }
        let cycles: heapless::Vec<u32, TELEMETRY_CAPACITY> =
            core.telemetry().map(|f| f.cycle).collect();
        assert_eq!(cycles.len(), TELEMETRY_CAPACITY);
        assert_eq!(cycles[0], 36);
        assert_eq!(cycles[TELEMETRY_CAPACITY - 1], n - 1);
        let last = core.latest_telemetry().copied().unwrap_or_default();
        assert_eq!(last.time_us, u64::from(n - 1) * 50_000);
        // The clock advances 10 µs per read: each group run takes 10 µs.
        assert_eq!(last.max_exec_us, [10, 10, 10]);
    }

    /// FSW-041, FSW-062: a port that keeps sending bad values raises INPUT_EVENT_THROTTLE events,
    /// then only counts, until ground clears the throttles.
    #[test]
    fn fsw_062_rejected_inputs_are_throttled() {
        let clock = Ticking(Cell::new(0));
        let mut core = FlightCore::new(CoreConfig::default());
        let mut bad = CycleInputs::default();
        bad.controllers.safe.force[0] = f32::NAN;
        for _ in 0..20 {
            core.step(&clock, &bad, &mut ());
        }
        let rejected = |core: &FlightCore| {
            core.events()
                .iter()
                .filter(|e| {
                    matches!(
                        e.kind,
                        EventKind::InputRejected {
                            port: Port::Safe,
                            reason: Rejection::NonFinite
                        }
                    )
                })
                .count()
        };
        assert_eq!(rejected(&core), usize::from(INPUT_EVENT_THROTTLE));
        assert_eq!(core.latest_telemetry().map(|f| f.inputs_rejected), Some(20));

        let mut clear = bad;
        clear.ground.opcode = crate::icd::opcode::CLEAR_THROTTLES;
        core.step(&clock, &clear, &mut ());
        core.step(&clock, &bad, &mut ());
        assert_eq!(rejected(&core), usize::from(INPUT_EVENT_THROTTLE) + 2);
    }
}
