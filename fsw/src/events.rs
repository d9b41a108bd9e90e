//! Events: what the core reports when something happens, stamped with the GNC cycle, kept in a
//! fixed-capacity ring and logged through defmt (FSW-060..FSW-063).
//!
//! Repeating events (cycle slips, rejected inputs, sanitized commands) pass through a [`Throttle`],
//! as F Prime throttles its warning events: the first few are raised, the rest only counted, until
//! ground resets the throttles.

use heapless::Deque;

use crate::icd::{Channel, UnknownCode};
use crate::integrity::Region;
use crate::modes::{GroundCommand, Transition};
use crate::rate_groups::GroupId;

/// Capacity of the event ring. When full, the oldest event is overwritten and counted as dropped.
pub const EVENT_CAPACITY: usize = 64;

/// Input ports of the core, for rejected-input events.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Port {
    /// `CycleInputs::scores`.
    Scores = 0,
    /// `ControllerOutputs::policy` / `policy_status`.
    Policy = 1,
    /// `ControllerOutputs::safe`.
    Safe = 2,
    /// `ControllerOutputs::mpc` / `mpc_status`.
    Mpc = 3,
    /// `CycleInputs::ground`.
    Ground = 4,
    /// `CycleInputs::nav`.
    Nav = 5,
    /// `CycleInputs::sensors`.
    Sensors = 6,
}

impl Port {
    /// Number of ports.
    pub const COUNT: usize = 7;
}

/// Why an input was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Rejection {
    /// A float was NaN or infinite.
    NonFinite,
    /// A wire code named no variant.
    UnknownCode(UnknownCode),
    /// A well-formed ground command that could not be honoured in this mode.
    NotHonoured(GroundCommand),
}

/// Something that happened, with its data.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum EventKind {
    /// The mode changed.
    ModeChanged(Transition),
    /// The fault latch set.
    FaultLatched {
        /// First above-τ cycle of the excursion.
        onset_cycle: u32,
        /// Attributed channel.
        channel: Option<Channel>,
        /// Score that set the latch.
        score: f32,
    },
    /// The fault latch cleared.
    FaultCleared {
        /// Cycles it was set.
        latched_for: u32,
    },
    /// A rate group overran its budget.
    CycleSlip {
        /// The group.
        group: GroupId,
        /// Its execution time this tick, µs.
        exec_us: u32,
        /// Its budget, µs.
        budget_us: u32,
    },
    /// An input was rejected and replaced by a safe value.
    InputRejected {
        /// The port.
        port: Port,
        /// Why.
        reason: Rejection,
    },
    /// The actuator guard changed the outgoing command.
    CommandSanitized {
        /// A component was NaN or infinite (the whole command was zeroed).
        non_finite: bool,
        /// A component was outside ±1 (clamped).
        clamped: bool,
    },
    /// Ground reset the event throttles.
    ThrottlesCleared,
    /// The housekeeping scrub found a region of the core's memory corrupt (FSW-091..FSW-093).
    MemoryUpset {
        /// The region.
        region: Region,
        /// The other witnesses outvoted it and it was rewritten; false: a lasting memory fault,
        /// the learned policy grounded.
        repaired: bool,
    },
}

/// An event stamped with the GNC cycle it happened in.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Event {
    /// GNC cycle.
    pub cycle: u32,
    /// What happened.
    pub kind: EventKind,
}

/// Lets the first `limit` occurrences through, then counts the rest until reset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Throttle {
    limit: u16,
    raised: u16,
    suppressed: u32,
}

impl Throttle {
    /// A throttle that raises at most `limit` events between resets.
    pub const fn new(limit: u16) -> Self {
        Throttle {
            limit,
            raised: 0,
            suppressed: 0,
        }
    }

    /// Records one occurrence; true if its event should be raised.
    pub fn allow(&mut self) -> bool {
        if self.raised < self.limit {
            self.raised += 1;
            true
        } else {
            self.suppressed = self.suppressed.saturating_add(1);
            false
        }
    }

    /// Occurrences suppressed since the last reset.
    pub const fn suppressed(&self) -> u32 {
        self.suppressed
    }

    /// Lets events through again.
    pub fn reset(&mut self) {
        self.raised = 0;
        self.suppressed = 0;
    }
}

/// The event ring: fixed capacity, oldest overwritten, every event also logged through defmt.
#[derive(Debug, Clone)]
pub struct EventLog {
    ring: Deque<Event, EVENT_CAPACITY>,
    total: u32,
    dropped: u32,
}

impl Default for EventLog {
    fn default() -> Self {
        Self::new()
    }
}

impl EventLog {
    /// An empty log.
    pub const fn new() -> Self {
        EventLog {
            ring: Deque::new(),
            total: 0,
            dropped: 0,
        }
    }

    /// Records an event (and logs it through defmt when that feature is on).
    pub fn raise(&mut self, cycle: u32, kind: EventKind) {
        let ev = Event { cycle, kind };
        crate::log::emit(&ev);
        if self.ring.is_full() {
            self.ring.pop_front();
            self.dropped = self.dropped.saturating_add(1);
        }
        // Invariant: a slot was freed above if the ring was full, so this cannot fail.
        let _ = self.ring.push_back(ev);
        self.total = self.total.saturating_add(1);
    }

    /// Takes the oldest unread event.
    pub fn pop(&mut self) -> Option<Event> {
        self.ring.pop_front()
    }

    /// Unread events, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &Event> {
        self.ring.iter()
    }

    /// Unread events.
    pub fn len(&self) -> usize {
        self.ring.len()
    }

    /// No unread events.
    pub fn is_empty(&self) -> bool {
        self.ring.is_empty()
    }

    /// Events raised since init.
    pub fn total(&self) -> u32 {
        self.total
    }

    /// Events overwritten unread.
    pub fn dropped(&self) -> u32 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// FSW-061: the ring keeps the newest EVENT_CAPACITY events and counts the dropped ones.
    #[test]
    fn fsw_061_ring_overwrites_oldest() {
        let mut log = EventLog::new();
        let n = EVENT_CAPACITY as u32 + 10;
        for c in 0..n {
            log.raise(c, EventKind::ThrottlesCleared);
        }
        assert_eq!(log.len(), EVENT_CAPACITY);
        assert_eq!(log.dropped(), 10);
        assert_eq!(log.total(), n);
        assert_eq!(log.pop().map(|e| e.cycle), Some(10));
    }

    /// FSW-062: a throttle raises `limit` events, then counts, until reset.
    #[test]
    fn fsw_062_throttle() {
        let mut t = Throttle::new(3);
        let raised = (0..10).filter(|_| t.allow()).count();
        assert_eq!(raised, 3);
        assert_eq!(t.suppressed(), 7);
        t.reset();
        assert!(t.allow());
    }
}
