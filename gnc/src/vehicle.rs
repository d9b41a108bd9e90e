//! The vehicle of SPEC §4 (ours): the numbers every controller and model in this crate shares.

use fsw::icd::{MAX_FORCE_N, MAX_TORQUE_NM};

/// Vehicle mass, kg.
pub const MASS_KG: f64 = 50.0;
/// Principal moment of inertia about each body axis, kg·m² (nominal; the plant randomizes ±10%).
pub const INERTIA_KGM2: f64 = 8.0;
/// Force at a normalized command of 1, newtons (the ICD's limit).
pub const F_MAX_N: f64 = MAX_FORCE_N as f64;
/// Torque at a normalized command of 1, newton-metres (the ICD's limit).
pub const TAU_MAX_NM: f64 = MAX_TORQUE_NM as f64;
/// Linear acceleration per unit normalized force command, m/s².
pub const ACCEL_PER_UNIT: f64 = F_MAX_N / MASS_KG;
/// Angular acceleration per unit normalized torque command, rad/s² (nominal inertia).
pub const ALPHA_PER_UNIT: f64 = TAU_MAX_NM / INERTIA_KGM2;
/// Decision period of the GNC rate group, seconds (SPEC §3: 50 ms).
pub const DT_S: f64 = 1.0 / fsw::icd::GNC_RATE_HZ as f64;
