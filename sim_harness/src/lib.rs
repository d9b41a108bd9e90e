//! Host harness: rapier3d plant, sensors, faults, environment, SIL runner, trainers, metrics and reports (issues 3, 7, 8, 9).
//!
//! Only the crate boundary exists so far; the issue named above fills it. It may use the
//! flight core's interface types (`fsw::icd`) and nothing of the flight core's internals.

pub use fsw::icd;
