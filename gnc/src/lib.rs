//! # GNC (`gnc`)
//!
//! The guidance, navigation and control pieces that sit beside the flight core: they read the
//! interface types of [`fsw::icd`] and produce commands for it, and use nothing of its internals.
//!
//! | module | job |
//! |---|---|
//! | [`vehicle`] | the vehicle constants of SPEC §4 (mass, inertia, actuator limits) |
//! | [`allocation`] | thruster allocation and saturation of the normalized command, energy E_t |
//! | [`attitude`] | the small-angle attitude error shared by π_safe and the MPC |
//! | [`nav`] | the GPS-denied navigation EKF: IMU propagation, beacon and reference-vector updates |
//! | [`safe`] | the failsafe π_safe: station keeping and a velocity-nulling variant |
//! | [`mpc`] | the Clarabel MPC (Table I's classical baseline and the MpcFallback mode) |
//! | [`sim`] | host-side support for tests and benchmarks: a deterministic RNG and a 6-DOF plant |
//!
//! Requirements are GNC-xxx in `docs/requirements.md`; the tests that prove them carry the ID in
//! their names. The design is in `docs/gnc.md`.
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod allocation;
pub mod attitude;
pub mod mpc;
pub mod nav;
pub mod safe;
pub mod sim;
pub mod vehicle;

pub use fsw::icd;
