//! The flight software of one vehicle: what flies, and nothing else.
//!
//! Each 50 ms cycle [`FlightStack::step`] takes one [`SensorInput`] (the ICD sensor frame plus
//! the LiDAR sweep and RGB-D image) and returns the guarded actuator command:
//!
//! ```text
//! SensorInput ─▶ nav filter (gnc) ─▶ fault module ──────────────┐ scores
//!             ├▶ LiDAR obstacles ─▶ MPC (gnc) ──────────────────┤
//!             ├▶ learned pilot (models: ViT → π_θ, VAE) ────────┤ candidates
//!             └─────────────────── π_safe (gnc) ────────────────┤
//!                                   fsw::FlightCore: latch → modes → guard ─▶ ActuatorCommand
//! ```
//!
//! The crate depends on `fsw`, `gnc` and `models` only: no plant, no plots, no trainer
//! (`tests/dependencies.rs` checks it). The rapier plant, a recorded episode and a flight
//! executive behind the C ABI (`capi/`) all drive this same code.
//!
//! - [`frame`]: the input types; [`config`]: [`StackConfig`], [`SensorPreset`], [`FaultHooks`].
//! - [`method`]: the methods of Tables I/II and what each needs to fly.
//! - [`stack`]: [`FlightStack`]; `groups`: its work in each rate group of the frame (perception,
//!   GNC, housekeeping), which `fsw::FlightCore` runs and times; [`pilot`]: a weights file flying; [`bridge`]: the one
//!   conversion from a frame to a network's input (training uses it too).
//! - [`health`]: the frame-health monitor (`mpc-fdir`'s fault module); [`obstacles`]: LiDAR
//!   returns → keep-out spheres for the MPC; [`calibration`]: the detector's τ file.

pub mod bridge;
pub mod calibration;
pub mod config;
pub mod error;
pub mod frame;
mod groups;
pub mod health;
pub mod manifest;
pub mod method;
pub mod monitors;
pub mod obstacles;
pub mod pilot;
pub mod scrub;
pub mod stack;

pub use config::{
    ExecClock, FaultHooks, PilotRuntime, Precision, SensorPreset, SlowPerception, StackConfig,
    UnknownPreset,
};
pub use error::StackError;
pub use frame::{LidarScan, RgbdImage, SensorInput, VoxelGrid};
pub use method::{Method, MethodError};
pub use stack::{Arming, FlightStack, ScrubEvent, StackInit, StackOutput};
