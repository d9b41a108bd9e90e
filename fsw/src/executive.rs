//! The flight core as a flight executive links it: [`FlightCore`] owns the rate-group scheduler,
//! the FDIR state, the event ring and the telemetry ring, all sized at compile time.
//!
//! Each call of [`FlightCore::step`] is one 50 ms major frame. The groups run the executive's own
//! work through [`GroupWork`] (the ViT, the detector and the controllers live outside the core, in
//! `models` and `gnc`): perception first, then GNC, whose work completes the cycle's inputs before
//! [`fdir_step`](crate::fdir::fdir_step) decides on them, then housekeeping. A perception run over
//! its budget makes the frame's policy decision late: FDIR reads it as
//! [`InferenceStatus::Overrun`] (FSW-016). Ports: [`CycleInputs`] in; [`CycleOutputs`],
//! [`TelemetryFrame`]s and [`Event`]s out.

use heapless::HistoryBuf;

use crate::events::{Event, EventKind, EventLog, Port, Throttle};
use crate::fdir::{fdir_step, CoreConfig, FdirDecision, FdirState};
use crate::icd::{
    Channel, CommandSource, CycleInputs, CycleOutputs, InferenceStatus, TelemetryFrame, NO_CYCLE,
    NUM_RATE_GROUPS,
};
use crate::integrity::{self, ConfigStore, Region, ScrubFinding};
use crate::modes::{Mode, MODE_TABLE};
use crate::rate_groups::{Clock, GroupId, RateGroupHandler, Scheduler, RATE_GROUP_TABLE};

/// Telemetry frames kept (the newest; one per GNC cycle, so 3.2 s at 20 Hz).
pub const TELEMETRY_CAPACITY: usize = 64;
/// Events raised per port (and for sanitized commands) before the throttle holds them back.
pub const INPUT_EVENT_THROTTLE: u16 = 5;

/// Work the executive runs in the rate groups, each timed against its budget.
pub trait GroupWork {
    /// Perception group (20 Hz): navigation filter, tokenizers, ViT, detector.
    fn perception(&mut self, _tick: u32, _events: &mut EventLog) {}
    /// GNC group (20 Hz), before FDIR: completes `inputs` (the navigation estimate, the scores,
    /// the candidate commands) from what perception produced this frame.
    fn gnc(&mut self, _tick: u32, _inputs: &mut CycleInputs, _events: &mut EventLog) {}
    /// Housekeeping group (1 Hz), after the core's own scrub: downlink, health.
    fn housekeeping(&mut self, _tick: u32, _events: &mut EventLog) {}
}

/// No extra work: the caller computed everything before `step` (the C ABI's case).
impl GroupWork for () {}

/// The flight core.
#[derive(Debug, Clone)]
pub struct FlightCore {
    memory: ConfigStore,
    /// The first memory fault the scrub could not repair; while set, the policy's inference
    /// reads as unavailable (FSW-093).
    memory_fault: Option<Region>,
    /// Regions whose lasting fault has been raised (bit `Region as u8`), so each is raised once.
    faults_raised: u8,
    upsets_repaired: u32,
    fdir: FdirState,
    scheduler: Scheduler,
    events: EventLog,
    telemetry: HistoryBuf<TelemetryFrame, TELEMETRY_CAPACITY>,
    cycle: u32,
    last: CycleOutputs,
    /// π_θ's status as FDIR read it in the last cycle.
    policy_status: u8,
    inputs_rejected: u32,
    commands_sanitized: u32,
    port_throttles: [Throttle; Port::COUNT],
    sanitize_throttle: Throttle,
}

impl FlightCore {
    /// A core at power-on (mode Boot, cycle 0).
    pub fn new(cfg: CoreConfig) -> Self {
        FlightCore {
            memory: ConfigStore::new(cfg),
            memory_fault: None,
            faults_raised: 0,
            upsets_repaired: 0,
            fdir: FdirState::boot(0),
            scheduler: Scheduler::new(),
            events: EventLog::new(),
            telemetry: HistoryBuf::new(),
            cycle: 0,
            last: CycleOutputs::default(),
            policy_status: InferenceStatus::Unavailable as u8,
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
            memory: &mut self.memory,
            memory_fault: &mut self.memory_fault,
            faults_raised: &mut self.faults_raised,
            upsets_repaired: &mut self.upsets_repaired,
            state: &self.fdir,
            inputs,
            cycle,
            work,
            perception_late: false,
            policy_status: InferenceStatus::Unavailable as u8,
            decision: None,
        };
        self.scheduler
            .run_tick(clock, &mut tick, cycle, &mut self.events);
        let decision = tick.decision.take();
        self.policy_status = tick.policy_status;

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
            tau: self.memory.active().latch.tau(),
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

    /// π_θ's `InferenceStatus` code as FDIR read it in the last cycle: the caller's, unless the
    /// core made it Unavailable (a memory fault) or Overrun (a late perception, FSW-016).
    pub fn policy_status(&self) -> u8 {
        self.policy_status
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
        self.memory.active()
    }

    /// The first memory fault the housekeeping scrub could not repair, if any (FSW-093). A
    /// configuration fault lasts until the executive builds a new core from a good
    /// configuration, a program-table fault until the program image is reloaded.
    pub fn memory_fault(&self) -> Option<Region> {
        self.memory_fault
    }

    /// Upsets the scrub has repaired since power-on.
    pub fn upsets_repaired(&self) -> u32 {
        self.upsets_repaired
    }

    /// Flips one bit of a RAM region, as a radiation upset would: fault injection for tests and
    /// the SIL's `seu` fault (see [`ConfigStore::flip_bit`]). True if what is stored changed;
    /// false for an ignored bit or a program table, which safe code cannot write.
    pub fn inject_upset(&mut self, region: Region, word: usize, bit: u32) -> bool {
        self.memory.flip_bit(region, word, bit)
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
    memory: &'a mut ConfigStore,
    memory_fault: &'a mut Option<Region>,
    faults_raised: &'a mut u8,
    upsets_repaired: &'a mut u32,
    state: &'a FdirState,
    inputs: &'a CycleInputs,
    cycle: u32,
    work: &'a mut W,
    /// Perception went over its budget this frame.
    perception_late: bool,
    /// π_θ's status as FDIR read it.
    policy_status: u8,
    decision: Option<FdirDecision>,
}

impl<W> Tick<'_, W> {
    /// The housekeeping scrub (FSW-091..FSW-093): both program tables against their compile-time
    /// CRCs, then the configuration's three witnesses. Bounded: fixed-size data, no loop over
    /// anything the inputs size.
    fn scrub(&mut self, events: &mut EventLog) {
        let findings = [
            integrity::check_mode_table(core::hint::black_box(&MODE_TABLE)),
            integrity::check_rate_table(core::hint::black_box(&RATE_GROUP_TABLE)),
            self.memory.scrub(),
        ];
        for finding in findings {
            match finding {
                ScrubFinding::Clean => {}
                ScrubFinding::Repaired(region) => {
                    *self.upsets_repaired = self.upsets_repaired.saturating_add(1);
                    events.raise(
                        self.cycle,
                        EventKind::MemoryUpset {
                            region,
                            repaired: true,
                        },
                    );
                }
                // A lasting fault is raised once per region, when it is first found.
                ScrubFinding::Fault(region) => {
                    self.memory_fault.get_or_insert(region);
                    let bit = 1u8 << (region as u8);
                    if *self.faults_raised & bit == 0 {
                        *self.faults_raised |= bit;
                        events.raise(
                            self.cycle,
                            EventKind::MemoryUpset {
                                region,
                                repaired: false,
                            },
                        );
                    }
                }
            }
        }
    }
}

impl<W: GroupWork> RateGroupHandler for Tick<'_, W> {
    fn run(&mut self, group: GroupId, tick: u32, events: &mut EventLog) {
        match group {
            GroupId::Gnc => {
                let mut inputs = *self.inputs;
                self.work.gnc(tick, &mut inputs, events);
                let status = &mut inputs.controllers.policy_status;
                if self.memory_fault.is_some() {
                    // The trust assessment's own memory is bad: ground the learned policy, as the
                    // mode table does for any inference fault (FSW-093).
                    *status = InferenceStatus::Unavailable as u8;
                } else if self.perception_late && *status == InferenceStatus::Ok as u8 {
                    // A decision on features that came after their deadline is not flown as
                    // fresh: the mode table's InferenceFault row takes it (FSW-016).
                    *status = InferenceStatus::Overrun as u8;
                }
                self.policy_status = *status;
                let cfg = self.memory.active();
                self.decision = Some(fdir_step(cfg, self.state, self.cycle, &inputs));
            }
            GroupId::Perception => self.work.perception(tick, events),
            GroupId::Housekeeping => {
                self.scrub(events);
                self.work.housekeeping(tick, events);
            }
        }
    }

    fn slipped(&mut self, group: GroupId) {
        self.perception_late |= group == GroupId::Perception;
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

    fn healthy(cycle: u32, overall: f32) -> CycleInputs {
        let mut i = CycleInputs {
            time_us: u64::from(cycle) * 50_000,
            scores_fresh: true,
            ..CycleInputs::default()
        };
        i.scores.overall = overall;
        i.controllers.policy_status = InferenceStatus::Ok as u8;
        i.controllers.policy =
            crate::icd::ActuatorCommand::from_array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]);
        i.controllers.mpc_status = crate::icd::MpcStatus::Solved as u8;
        i.nav.valid = true;
        i.nav.att_q_ib = [1.0, 0.0, 0.0, 0.0];
        i
    }

    fn upsets(core: &FlightCore) -> heapless::Vec<(u32, Region, bool), 8> {
        core.events()
            .iter()
            .filter_map(|e| match e.kind {
                EventKind::MemoryUpset { region, repaired } => Some((e.cycle, region, repaired)),
                _ => None,
            })
            .collect()
    }

    /// FSW-092, FSW-093: an upset of the configuration in force (τ's exponent, so the latch would
    /// judge by a threshold of ~10¹⁹) is repaired by the next housekeeping tick's scrub, with one
    /// event; the core then holds the configuration it was given and flies on in Nominal.
    #[test]
    fn fsw_093_config_upset_repaired_at_next_housekeeping_tick() {
        let clock = Ticking(Cell::new(0));
        let cfg = CoreConfig::default();
        let mut core = FlightCore::new(cfg);
        for c in 0..30 {
            core.step(&clock, &healthy(c, 0.0), &mut ());
        }
        assert_eq!(core.mode(), Mode::Nominal);
        assert!(core.inject_upset(Region::Config, 0, 29));
        assert!(core.config().latch.tau() > 1e19);
        // Housekeeping runs on ticks 1, 21, 41, ... (the table's divider 20, offset 1).
        for c in 30..41 {
            core.step(&clock, &healthy(c, 0.0), &mut ());
            assert!(core.config().latch.tau() > 1e19, "repaired early at {c}");
        }
        core.step(&clock, &healthy(41, 0.0), &mut ());
        assert_eq!(*core.config(), cfg);
        assert_eq!(upsets(&core).as_slice(), &[(41, Region::Config, true)]);
        assert_eq!((core.upsets_repaired(), core.memory_fault()), (1, None));
        assert_eq!(core.mode(), Mode::Nominal);
    }

    /// FSW-093: a memory fault the scrub cannot repair (two witnesses upset) is raised once and
    /// grounds the learned policy for good: Nominal → SafeHold (InferenceFault) → MpcFallback,
    /// never Nominal again, however healthy the inputs.
    #[test]
    fn fsw_093_unrepairable_fault_grounds_the_policy() {
        let clock = Ticking(Cell::new(0));
        let mut core = FlightCore::new(CoreConfig::default());
        for c in 0..30 {
            core.step(&clock, &healthy(c, 0.0), &mut ());
        }
        core.inject_upset(Region::Config, 7, 2);
        core.inject_upset(Region::ConfigShadow, 8, 0);
        let mut modes = heapless::Vec::<Mode, 8>::new();
        for c in 30..400 {
            let out = core.step(&clock, &healthy(c, 0.0), &mut ());
            if modes.last() != Some(&core.mode()) {
                let _ = modes.push(core.mode());
            }
            if c > 41 {
                assert_ne!(
                    out.source,
                    CommandSource::Policy as u8,
                    "policy flew at {c}"
                );
            }
        }
        assert_eq!(
            modes.as_slice(),
            &[Mode::Nominal, Mode::SafeHold, Mode::MpcFallback]
        );
        assert_eq!(upsets(&core).as_slice(), &[(41, Region::Config, false)]);
        assert_eq!(core.memory_fault(), Some(Region::Config));
    }

    /// FSW-094: the core flies on whatever one upset leaves in its configuration (every bit of
    /// every word, from configurations with N = 1, 2 and 3 and K = 1 and 20, so that N and K of
    /// 0, M out of range, τ NaN or negative are all reached) without a panic, and every command
    /// it sends is finite and within ±1 until and after the scrub repairs it.
    #[test]
    fn fsw_094_any_config_upset_flies_safely() {
        let clock = Ticking(Cell::new(0));
        let unit = crate::latch::TauCalibration {
            mu: 0.0,
            sigma: 1.0,
            k: 3.2,
        };
        let configs = [(1, 1, 1), (2, 3, 20), (3, 5, 20)].map(|(n, m, k)| CoreConfig {
            latch: match crate::latch::LatchConfig::new(unit, [3.2; 4], n, m, k) {
                Ok(l) => l,
                Err(e) => panic!("{e:?}"),
            },
            ..CoreConfig::default()
        });
        for cfg in configs {
            for word in 0..crate::fdir::CONFIG_WORDS {
                for bit in 0..32 {
                    let mut core = FlightCore::new(cfg);
                    for c in 0..25 {
                        core.step(&clock, &healthy(c, 0.0), &mut ());
                    }
                    core.inject_upset(Region::Config, word, bit);
                    for c in 25..70 {
                        // Scores that cross τ and fall back, so the latch's whole logic runs.
                        let score = if (30..36).contains(&c) { 9.0 } else { 0.0 };
                        let out = core.step(&clock, &healthy(c, score), &mut ());
                        assert!(
                            out.command
                                .to_array()
                                .iter()
                                .all(|x| x.is_finite() && x.abs() <= 1.0),
                            "word {word} bit {bit}"
                        );
                    }
                    assert_eq!(*core.config(), cfg, "word {word} bit {bit}");
                    assert_eq!(core.memory_fault(), None);
                }
            }
        }
    }

    /// Perception work that burns `cost_us` of the clock on the cycles in `slow`, and GNC work
    /// that flies `policy` as π_θ's command.
    struct SlowPerception<'a> {
        clock: &'a Cell<u64>,
        slow: core::ops::Range<u32>,
        cost_us: u64,
    }
    impl GroupWork for SlowPerception<'_> {
        fn perception(&mut self, tick: u32, _events: &mut EventLog) {
            if self.slow.contains(&tick) {
                self.clock.set(self.clock.get() + self.cost_us);
            }
        }
        fn gnc(&mut self, _tick: u32, inputs: &mut CycleInputs, _events: &mut EventLog) {
            inputs.controllers.policy_status = InferenceStatus::Ok as u8;
        }
    }
    struct Held<'a>(&'a Cell<u64>);
    impl Clock for Held<'_> {
        fn now_us(&self) -> u64 {
            self.0.get()
        }
    }

    /// FSW-016: perception over its budget makes that frame's decision late: FDIR reads it as
    /// Overrun, so the mode table leaves Nominal (InferenceFault → SafeHold); the slips are
    /// counted and raised; a perception within budget changes nothing.
    #[test]
    fn fsw_016_late_perception_is_an_inference_overrun() {
        let clock = Cell::new(0);
        let budget = u64::from(crate::rate_groups::rate_group(GroupId::Perception).budget_us);
        for (cost_us, late) in [(budget, false), (budget + 1, true)] {
            let mut core = FlightCore::new(CoreConfig::default());
            let mut work = SlowPerception {
                clock: &clock,
                slow: 30..33,
                cost_us,
            };
            let mut modes = heapless::Vec::<Mode, 8>::new();
            for c in 0..40 {
                let mut inputs = healthy(c, 0.0);
                inputs.controllers.policy_status = InferenceStatus::Unavailable as u8;
                core.step(&Held(&clock), &inputs, &mut work);
                if modes.last() != Some(&core.mode()) {
                    let _ = modes.push(core.mode());
                }
            }
            if late {
                assert_eq!(
                    core.policy_status(),
                    InferenceStatus::Ok as u8,
                    "on time again"
                );
            }
            let slips = core.scheduler().stats()[GroupId::Perception.index()].slips;
            let slip_events = core
                .events()
                .iter()
                .filter(|e| {
                    matches!(
                        e.kind,
                        EventKind::CycleSlip {
                            group: GroupId::Perception,
                            ..
                        }
                    )
                })
                .count();
            if late {
                assert_eq!((slips, slip_events), (3, 3));
                assert_eq!(
                    modes.as_slice(),
                    &[Mode::Boot, Mode::Nominal, Mode::SafeHold]
                );
            } else {
                // The GNC work's status (Ok) replaced the caller's (Unavailable).
                assert_eq!((slips, slip_events), (0, 0));
                assert_eq!(modes.as_slice(), &[Mode::Boot, Mode::Nominal]);
            }
        }
    }
}
