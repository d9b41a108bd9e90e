//! The ground side of a flight: the plant and the software-in-the-loop executive.
//!
//! The plant (AeroNav-Sim on rapier3d): [`plant`] (free-flyer and debris in zero
//! gravity), [`debris`] (procedural field), [`sensors`] (LiDAR, RGB-D, IMU, dosimeter, beacon),
//! [`faults`] (the fault space F), [`randomization`] (domain randomization and curriculum),
//! [`reward`] (equation (4)), [`env`] and [`vec_env`] (Gymnasium-style API). See `docs/sim.md`.
//!
//! The harness uses the flight core's interface types (`fsw::icd`) and nothing of its internals.

pub use fsw::icd;

pub mod config;
pub mod debris;
pub mod env;
pub mod error;
pub mod faults;
pub mod plant;
pub mod randomization;
pub mod raycast;
pub mod reward;
pub mod rng;
pub mod sensors;
pub mod sil;
pub mod vec_env;

pub use config::{EnvConfig, SensorConfig};
pub use env::{Env, Observation, ResetInfo, Scenario, Step, StepInfo};
pub use error::SimError;
pub use vec_env::VecEnv;
