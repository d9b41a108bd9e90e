//! Host-side support for this crate's tests and benchmarks: a deterministic random-number
//! generator and a simple 6-DOF rigid-body plant. The rapier plant of `sim_harness` is the real
//! one; this is what lets `gnc` be tested on its own.

pub mod plant;
pub mod rng;

pub use plant::RigidBodyPlant;
pub use rng::Rng;
