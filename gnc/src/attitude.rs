//! The small-angle attitude error shared by π_safe and the MPC.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Reads an ICD quaternion `[w, x, y, z]`; `None` unless it is finite and within 1e-3 of unit
/// norm (anything else is a corrupted estimate, not an attitude).
pub fn quat_from_icd(q: &[f32; 4]) -> Option<UnitQuaternion<f64>> {
    let q = Quaternion::new(
        f64::from(q[0]),
        f64::from(q[1]),
        f64::from(q[2]),
        f64::from(q[3]),
    );
    let n = q.norm();
    if !n.is_finite() || (n - 1.0).abs() > 1e-3 {
        return None;
    }
    Some(UnitQuaternion::from_quaternion(q))
}

/// The attitude error φ of `q_ib` from the reference `q_ref` in the body frame, signed so that
/// φ̇ = ω (the body rate): `R_ref = Exp(φ) R`, i.e. φ = Log(q_ref ⊗ q_ib⁻¹).
pub fn attitude_error(q_ib: &UnitQuaternion<f64>, q_ref: &UnitQuaternion<f64>) -> Vector3<f64> {
    (q_ref * q_ib.inverse()).scaled_axis()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_grows_with_body_rate() {
        let q_ref = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
        let w = Vector3::new(0.01, -0.02, 0.015);
        // Propagate by the ICD kinematics, dR/dt = −[ω]× R.
        let q = UnitQuaternion::from_scaled_axis(-w * 1.0) * q_ref;
        let phi = attitude_error(&q, &q_ref);
        assert!((phi - w).norm() < 1e-6, "{phi:?}");
        assert!(quat_from_icd(&[1.0, 0.0, 0.0, 0.0]).is_some());
        assert!(quat_from_icd(&[f32::NAN, 0.0, 0.0, 0.0]).is_none());
        assert!(quat_from_icd(&[0.5, 0.0, 0.0, 0.0]).is_none());
    }
}
