//! Flat event records for C: [`fsw::events::Event`] translated to an id and a fixed payload
//! (FSW-083).
//!
//! Every field of the record is plain data, so a C reader never needs to know Rust's enum layout.
//! The meaning of `arg` and `value` depends on `id`; see [`EventId`].

use fsw::events::{Event, EventKind, Rejection};
use fsw::icd::opcode;
use fsw::modes::GroundCommand;

/// `arg` value for "no channel" (a latch with no channel above its own threshold).
pub const AERONAV_NO_CHANNEL: u32 = 255;

/// What an event record reports, and how its payload reads.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EventId {
    /// The mode changed. `arg = [from mode, to mode, trigger code]`.
    ModeChanged = 1,
    /// The fault latch set. `arg = [onset cycle, channel code or AERONAV_NO_CHANNEL, 0]`,
    /// `value` = the overall score that set it.
    FaultLatched = 2,
    /// The fault latch cleared. `arg = [cycles it was set, 0, 0]`.
    FaultCleared = 3,
    /// A rate group overran its budget. `arg = [group code, execution µs, budget µs]`.
    CycleSlip = 4,
    /// An input was replaced by its safe value. `arg = [port code, reason code, detail]`:
    /// detail is the unknown wire code for `UNKNOWN_CODE`, and `opcode | arg << 8` of the ground
    /// command for `NOT_HONOURED`.
    InputRejected = 5,
    /// The actuator guard changed the outgoing command. `arg = [non-finite (0/1), clamped (0/1), 0]`.
    CommandSanitized = 6,
    /// Ground reset the event throttles. No payload.
    ThrottlesCleared = 7,
    /// The housekeeping scrub found the core's memory corrupt. `arg = [region code, repaired
    /// (0/1), 0]`; regions: 0 mode table, 1 rate-group table, 2 configuration, 3 its shadow,
    /// 4 its CRC. Not repaired: the learned policy stays grounded (a configuration fault until
    /// the core is initialized again, a table fault until the program is reloaded).
    MemoryUpset = 8,
}

/// Why an input was rejected (`arg[1]` of an `INPUT_REJECTED` record).
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RejectReason {
    /// A float was NaN or infinite.
    NonFinite = 1,
    /// A wire code named no variant.
    UnknownCode = 2,
    /// A well-formed ground command could not be honoured in the current mode.
    NotHonoured = 3,
}

/// One event as C reads it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EventRecord {
    /// GNC cycle the event happened in.
    pub cycle: u32,
    /// An event id code (`AERONAV_EVENT_ID_*`).
    pub id: u32,
    /// Integer payload; meaning per event id, unused entries 0.
    pub arg: [u32; 3],
    /// Float payload; meaning per event id, else 0.
    pub value: f32,
}

/// The wire form (`opcode | arg << 8`) of a decoded ground command.
fn ground_wire(g: GroundCommand) -> u32 {
    let (op, arg) = match g {
        GroundCommand::Inhibit => (opcode::INHIBIT, 0),
        GroundCommand::Resume => (opcode::RESUME, 0),
        GroundCommand::ForceMode(m) => (opcode::FORCE_MODE, m as u8),
        GroundCommand::ClearThrottles => (opcode::CLEAR_THROTTLES, 0),
    };
    u32::from(op) | u32::from(arg) << 8
}

impl From<&Event> for EventRecord {
    fn from(ev: &Event) -> Self {
        let (id, arg, value) = match ev.kind {
            EventKind::ModeChanged(t) => (
                EventId::ModeChanged,
                [t.from as u32, t.to as u32, t.trigger as u32],
                0.0,
            ),
            EventKind::FaultLatched {
                onset_cycle,
                channel,
                score,
            } => (
                EventId::FaultLatched,
                [
                    onset_cycle,
                    channel.map_or(AERONAV_NO_CHANNEL, |c| c as u32),
                    0,
                ],
                score,
            ),
            EventKind::FaultCleared { latched_for } => {
                (EventId::FaultCleared, [latched_for, 0, 0], 0.0)
            }
            EventKind::CycleSlip {
                group,
                exec_us,
                budget_us,
            } => (EventId::CycleSlip, [group as u32, exec_us, budget_us], 0.0),
            EventKind::InputRejected { port, reason } => {
                let (r, detail) = match reason {
                    Rejection::NonFinite => (RejectReason::NonFinite, 0),
                    Rejection::UnknownCode(c) => (RejectReason::UnknownCode, u32::from(c.0)),
                    Rejection::NotHonoured(g) => (RejectReason::NotHonoured, ground_wire(g)),
                };
                (EventId::InputRejected, [port as u32, r as u32, detail], 0.0)
            }
            EventKind::CommandSanitized {
                non_finite,
                clamped,
            } => (
                EventId::CommandSanitized,
                [u32::from(non_finite), u32::from(clamped), 0],
                0.0,
            ),
            EventKind::ThrottlesCleared => (EventId::ThrottlesCleared, [0; 3], 0.0),
            EventKind::MemoryUpset { region, repaired } => (
                EventId::MemoryUpset,
                [region as u32, u32::from(repaired), 0],
                0.0,
            ),
        };
        EventRecord {
            cycle: ev.cycle,
            id: id as u32,
            arg,
            value,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fsw::events::Port;
    use fsw::icd::{Channel, UnknownCode};
    use fsw::integrity::Region;
    use fsw::modes::{Mode, Transition, Trigger};
    use fsw::rate_groups::GroupId;

    fn rec(kind: EventKind) -> EventRecord {
        EventRecord::from(&Event { cycle: 42, kind })
    }

    /// FSW-083: every event kind translates to its id and documented payload.
    #[test]
    fn fsw_083_event_translation() {
        let r = rec(EventKind::ModeChanged(Transition {
            from: Mode::Nominal,
            to: Mode::SafeHold,
            trigger: Trigger::FaultLatched,
        }));
        assert_eq!(
            (r.cycle, r.id, r.arg, r.value),
            (42, 1, [1, 2, Trigger::FaultLatched as u32], 0.0)
        );

        let r = rec(EventKind::FaultLatched {
            onset_cycle: 39,
            channel: Some(Channel::Imu),
            score: 7.5,
        });
        assert_eq!((r.id, r.arg, r.value), (2, [39, 2, 0], 7.5));
        let r = rec(EventKind::FaultLatched {
            onset_cycle: 39,
            channel: None,
            score: f32::INFINITY,
        });
        assert_eq!((r.arg[1], r.value), (AERONAV_NO_CHANNEL, f32::INFINITY));

        let r = rec(EventKind::FaultCleared { latched_for: 17 });
        assert_eq!((r.id, r.arg), (3, [17, 0, 0]));

        let r = rec(EventKind::CycleSlip {
            group: GroupId::Perception,
            exec_us: 30_000,
            budget_us: 20_000,
        });
        assert_eq!((r.id, r.arg), (4, [1, 30_000, 20_000]));

        let r = rec(EventKind::InputRejected {
            port: Port::Mpc,
            reason: Rejection::UnknownCode(UnknownCode(77)),
        });
        assert_eq!((r.id, r.arg), (5, [3, 2, 77]));
        let r = rec(EventKind::InputRejected {
            port: Port::Scores,
            reason: Rejection::NonFinite,
        });
        assert_eq!(r.arg, [0, 1, 0]);
        let r = rec(EventKind::InputRejected {
            port: Port::Ground,
            reason: Rejection::NotHonoured(GroundCommand::ForceMode(Mode::Nominal)),
        });
        assert_eq!(
            r.arg,
            [
                4,
                3,
                u32::from(opcode::FORCE_MODE) | (Mode::Nominal as u32) << 8
            ]
        );

        let r = rec(EventKind::CommandSanitized {
            non_finite: false,
            clamped: true,
        });
        assert_eq!((r.id, r.arg), (6, [0, 1, 0]));

        let r = rec(EventKind::ThrottlesCleared);
        assert_eq!((r.cycle, r.id, r.arg, r.value), (42, 7, [0; 3], 0.0));

        let r = rec(EventKind::MemoryUpset {
            region: Region::ConfigCrc,
            repaired: true,
        });
        assert_eq!((r.id, r.arg), (8, [4, 1, 0]));
    }
}
