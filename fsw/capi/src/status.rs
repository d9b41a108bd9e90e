//! Status codes every C ABI function returns (FSW-081).
//!
//! Negative codes are errors (nothing was changed); zero is success; positive codes are normal
//! "nothing to give" outcomes of the reading functions. `aeronav_fsw_mode` shares the convention:
//! a mode code (0..4) or a negative status.

/// Result of a C ABI call.
#[repr(i32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Status {
    /// Done.
    Ok = 0,
    /// A required pointer argument was null.
    NullPointer = -1,
    /// The core has not been initialized (`aeronav_fsw_init` has not succeeded yet).
    NotInitialized = -2,
    /// The configuration failed validation; the core in place (if any) is unchanged.
    BadConfig = -3,
    /// Another call into the core is in progress (re-entry from the clock callback, or a second
    /// thread): this call did nothing.
    Busy = -4,
    /// `aeronav_fsw_pop_event`: no unread event.
    NoEvent = 1,
    /// `aeronav_fsw_telemetry`: no cycle has run since init, so there is no frame yet.
    NoTelemetry = 2,
}

#[cfg(test)]
impl Status {
    pub(crate) const ALL: [Status; 7] = [
        Status::Ok,
        Status::NullPointer,
        Status::NotInitialized,
        Status::BadConfig,
        Status::Busy,
        Status::NoEvent,
        Status::NoTelemetry,
    ];
}

impl Status {
    /// The error codes are the negative ones.
    pub const fn is_error(self) -> bool {
        (self as i32) < 0
    }
}
