//! # C ABI of the AeroNav flight core
//!
//! `extern "C"` functions over the ICD types of [`fsw::icd`] and one [`fsw::FlightCore`], for a
//! flight executive written in C. The header `fsw/include/aeronav_fsw.h` is generated from this
//! crate (and the ICD) by cbindgen and checked by the `header` test; `docs/capi.md` says how to
//! build the staticlib, link it and call it.
//!
//! | module | job |
//! |---|---|
//! | [`abi`] | the `extern "C"` functions |
//! | [`status`] | the status codes they return |
//! | [`config`] | the flat configuration struct and its validation |
//! | [`event`] | flat event records translated from [`fsw::events::Event`] |
//! | [`cell`] | the one static core behind an in-use flag (`BUSY` instead of aliasing) |
//! | [`raw`] | reading C-filled structs without trusting their `bool` bytes |
//! | `bare` | the staticlib's panic handler and personality stub (feature `panic-handler`) |
//!
//! No heap: the core lives in a `static`. Requirements FSW-080 onwards (`docs/requirements.md`).
#![cfg_attr(not(test), no_std)]
#![deny(missing_docs)]
#![deny(unsafe_op_in_unsafe_fn)]
#![deny(clippy::undocumented_unsafe_blocks)]

pub mod abi;
#[cfg(all(feature = "panic-handler", panic = "abort", not(test)))]
mod bare;
pub mod cell;
pub mod config;
pub mod event;
pub mod raw;
pub mod status;

#[cfg(test)]
mod tests;

pub use abi::ClockFn;
pub use config::FswConfig;
pub use event::{EventId, EventRecord, RejectReason};
pub use status::Status;

/// Ground opcode: no command this cycle (the header's copy of the core's `opcode` module).
pub const AERONAV_OPCODE_NONE: u8 = 0;
/// Ground opcode: inhibit thrusters (→ Passive from any mode).
pub const AERONAV_OPCODE_INHIBIT: u8 = 1;
/// Ground opcode: leave Passive into SafeHold.
pub const AERONAV_OPCODE_RESUME: u8 = 2;
/// Ground opcode: force the mode whose code is in `arg`, subject to its guard.
pub const AERONAV_OPCODE_FORCE_MODE: u8 = 3;
/// Ground opcode: reset the event throttles.
pub const AERONAV_OPCODE_CLEAR_THROTTLES: u8 = 4;
/// Sentinel for "never" in the cycle fields of `TelemetryFrame`.
pub const AERONAV_NO_CYCLE: u32 = 0xFFFF_FFFF;
/// Version of this C ABI: the header's layouts and signatures. Raised whenever a struct's
/// layout, a function's signature or a code's meaning changes, so an executive can refuse a
/// library it was not built against (`aeronav_fsw_abi_version() == AERONAV_FSW_ABI_VERSION`).
pub const AERONAV_FSW_ABI_VERSION: u32 = 1;

// The header carries literals (cbindgen cannot follow paths into another crate's constants);
// these keep them equal to the core's.
const _: () = {
    use fsw::icd::opcode;
    assert!(AERONAV_OPCODE_NONE == opcode::NONE);
    assert!(AERONAV_OPCODE_INHIBIT == opcode::INHIBIT);
    assert!(AERONAV_OPCODE_RESUME == opcode::RESUME);
    assert!(AERONAV_OPCODE_FORCE_MODE == opcode::FORCE_MODE);
    assert!(AERONAV_OPCODE_CLEAR_THROTTLES == opcode::CLEAR_THROTTLES);
    assert!(AERONAV_NO_CYCLE == fsw::icd::NO_CYCLE);
};
