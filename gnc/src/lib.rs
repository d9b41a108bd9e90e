//! GNC: GPS-denied navigation filter, station-keeping failsafe, thruster allocation and the Clarabel MPC (issue 5).
//!
//! Only the crate boundary exists so far; the issue named above fills it. It may use the
//! flight core's interface types (`fsw::icd`) and nothing of the flight core's internals.

pub use fsw::icd;
