//! # AeroNav flight core (`fsw`)
//!
//! The part of AeroNav that would fly: a `no_std`, allocation-free core that a flight executive
//! links from Rust or through the C ABI (`fsw/capi`). It decides, every 50 ms, which controller's
//! command leaves the vehicle and makes sure that command is safe.
//!
//! | module | job |
//! |---|---|
//! | [`icd`] | every type that crosses the boundary (`#[repr(C)]`, units and frames documented) |
//! | [`integrity`] | CRCs of the tables and the configuration, the housekeeping scrub's checks |
//! | [`rate_groups`] | the static rate-group table and the executive with cycle-slip detection |
//! | [`modes`] | the modes, the one transition table, the pure mode step |
//! | [`latch`] | the fault latch: τ = μ + k·σ, N-of-M to latch, K clean to clear |
//! | [`ports`] | validation of every input on entry |
//! | [`guard`] | the actuator guard: finite, saturated commands only |
//! | [`fdir`] | the whole per-cycle decision as one pure function |
//! | [`events`] | events, throttles and the event ring |
//! | [`executive`] | [`executive::FlightCore`]: scheduler + FDIR + rings, the thing you link |
//! | [`log`] | defmt logging of events (feature `defmt`) |
//!
//! Requirements are in `docs/requirements.md` (FSW-xxx); the tests that prove them carry the ID in
//! their names.
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod events;
pub mod executive;
pub mod fdir;
pub mod guard;
pub mod icd;
pub mod integrity;
pub mod latch;
pub mod log;
pub mod modes;
pub mod ports;
pub mod rate_groups;

pub use executive::FlightCore;
pub use fdir::{fdir_step, CoreConfig, FdirState};
pub use modes::Mode;
