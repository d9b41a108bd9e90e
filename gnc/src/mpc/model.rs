//! The linearized 6-DOF prediction model, discretized exactly under a zero-order hold.
//!
//! State `x = [p, v, φ, ω]` (12): position relative to the goal and velocity in the body frame
//! frozen at the start of the horizon, small-angle attitude error φ (φ̇ = ω) and body rate.
//! Input `u = [f, τ]` (6), normalized to [−1, 1]. Translation and rotation decouple once the
//! attitude is small: p̈ = (F_max / m) f, ω̇ = (τ_max / J) τ.

use crate::vehicle::{ACCEL_PER_UNIT, ALPHA_PER_UNIT};
use nalgebra::SMatrix;

/// State dimension.
pub const NX: usize = 12;
/// Input dimension.
pub const NU: usize = 6;

/// `x⁺ = A x + B u` for step `dt`.
pub fn discrete_model(dt: f64) -> (SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>) {
    let mut a = SMatrix::<f64, NX, NX>::identity();
    let mut b = SMatrix::<f64, NX, NU>::zeros();
    for i in 0..3 {
        a[(i, 3 + i)] = dt;
        a[(6 + i, 9 + i)] = dt;
        b[(i, i)] = 0.5 * dt * dt * ACCEL_PER_UNIT;
        b[(3 + i, i)] = dt * ACCEL_PER_UNIT;
        b[(6 + i, 3 + i)] = 0.5 * dt * dt * ALPHA_PER_UNIT;
        b[(9 + i, 3 + i)] = dt * ALPHA_PER_UNIT;
    }
    (a, b)
}
