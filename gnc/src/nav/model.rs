//! Measurement models of the navigation filter and their Jacobians with respect to the
//! error state `δx = [δp, δv, δθ, δb_g]` (see `docs/gnc.md` for the conventions).

use nalgebra::{Matrix3, SMatrix, Vector3};

/// Dimension of the error state.
pub const N_X: usize = 12;
/// Offsets of the error-state blocks.
pub const IP: usize = 0;
/// Offset of δv.
pub const IV: usize = 3;
/// Offset of δθ (body-frame attitude error, `R_true = Exp(δθ) R_est`).
pub const ITH: usize = 6;
/// Offset of δb_g.
pub const IB: usize = 9;

/// Cross-product matrix `[v]×`, so that `[v]× w = v × w`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Range, azimuth and elevation of a body-frame vector `g` (the ICD's `BeaconFix` angles).
pub fn range_bearing(g: &Vector3<f64>) -> Vector3<f64> {
    let rho = libm::hypot(g.x, g.y);
    Vector3::new(g.norm(), libm::atan2(g.y, g.x), libm::atan2(g.z, rho))
}

/// The inverse of [`range_bearing`]: the body-frame vector of a fix.
pub fn from_range_bearing(r: f64, az: f64, el: f64) -> Vector3<f64> {
    let (se, ce) = (libm::sin(el), libm::cos(el));
    let (sa, ca) = (libm::sin(az), libm::cos(az));
    Vector3::new(r * ce * ca, r * ce * sa, r * se)
}

/// Jacobian of [`from_range_bearing`] with respect to (r, az, el).
pub fn from_range_bearing_jacobian(r: f64, az: f64, el: f64) -> Matrix3<f64> {
    let (se, ce) = (libm::sin(el), libm::cos(el));
    let (sa, ca) = (libm::sin(az), libm::cos(az));
    Matrix3::new(
        ce * ca,
        -r * ce * sa,
        -r * se * ca,
        ce * sa,
        r * ce * ca,
        -r * se * sa,
        se,
        0.0,
        r * ce,
    )
}

/// Jacobian of [`range_bearing`] with respect to `g`; `None` where it is singular (the vector
/// is too short, or points along body z so that azimuth is undefined).
pub fn range_bearing_jacobian(g: &Vector3<f64>) -> Option<Matrix3<f64>> {
    let r2 = g.norm_squared();
    let rho2 = g.x * g.x + g.y * g.y;
    if r2 < 1e-6 || rho2 < 1e-6 * r2 {
        return None;
    }
    let r = libm::sqrt(r2);
    let rho = libm::sqrt(rho2);
    Some(Matrix3::new(
        g.x / r,
        g.y / r,
        g.z / r,
        -g.y / rho2,
        g.x / rho2,
        0.0,
        -g.x * g.z / (r2 * rho),
        -g.y * g.z / (r2 * rho),
        rho / r2,
    ))
}

/// Wraps an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let two_pi = 2.0 * core::f64::consts::PI;
    let w = a - two_pi * libm::floor((a + core::f64::consts::PI) / two_pi);
    if w <= -core::f64::consts::PI {
        w + two_pi
    } else {
        w
    }
}

/// Beacon measurement Jacobian `H` (3 × 12) at the predicted body-frame goal vector `g` and the
/// estimated rotation `r_bi` (I to B): `g = R (−p)`, so `∂g/∂δp = −R` and `∂g/∂δθ = −[g]×`.
pub fn beacon_h(g: &Vector3<f64>, r_bi: &Matrix3<f64>) -> Option<SMatrix<f64, 3, N_X>> {
    let hg = range_bearing_jacobian(g)?;
    let mut h = SMatrix::<f64, 3, N_X>::zeros();
    h.fixed_view_mut::<3, 3>(0, IP).copy_from(&(hg * -r_bi));
    h.fixed_view_mut::<3, 3>(0, ITH).copy_from(&(hg * -skew(g)));
    Some(h)
}

/// Reference-vector measurement Jacobian (3 × 12) at the predicted body-frame vector `m`.
pub fn mag_h(m: &Vector3<f64>) -> SMatrix<f64, 3, N_X> {
    let mut h = SMatrix::<f64, 3, N_X>::zeros();
    h.fixed_view_mut::<3, 3>(0, ITH).copy_from(&-skew(m));
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_bearing_round_trip_and_jacobian_match_differences() {
        let g = Vector3::new(30.0, -12.0, 7.0);
        let z = range_bearing(&g);
        assert!((from_range_bearing(z.x, z.y, z.z) - g).norm() < 1e-9);
        let j = range_bearing_jacobian(&g).expect("g is far from the singular set");
        for k in 0..3 {
            let mut d = Vector3::zeros();
            d[k] = 1e-6;
            let num = (range_bearing(&(g + d)) - range_bearing(&(g - d))) / 2e-6;
            assert!((num - j.column(k)).norm() < 1e-6);
        }
        assert!(range_bearing_jacobian(&Vector3::new(0.0, 0.0, 3.0)).is_none());
        assert!((wrap_pi(3.0 * core::f64::consts::PI) - core::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-15);
    }
}
