//! The GPS-denied navigation filter: an error-state EKF that propagates with the nine-axis IMU
//! (gyro and accelerometer, with gyro-bias states), and updates with the IMU's body-frame
//! reference vector and the goal beacon's range and bearing (SPEC §4).
//!
//! Nominal state: the vehicle's position `p` and velocity `v` relative to the goal in `I`, the
//! attitude `q_ib`, the gyro bias `b_g`. Error state (12): `[δp, δv, δθ, δb_g]` with the attitude
//! error in the body frame, `R_true = Exp(δθ) R_est`.

mod config;
mod filter;
pub mod model;

pub use config::{NavConfig, NavError, MAG_REF_INERTIAL};
pub use filter::{InnovationRatios, NavCounters, NavFilter, NavOutput, StateFlip};
