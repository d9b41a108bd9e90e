//! Keep-out constraints: each selected obstacle, inflated by the vehicle's radius and margin,
//! becomes one half-space per horizon step, tangent to the inflated sphere at the point facing
//! the predicted position, applied to the position projected τ_b ahead:
//! `nₖᵀ (pₖ + τ_b vₖ − c) ≥ r_inf` with `nₖ = (p̄ₖ − c) / ‖p̄ₖ − c‖`.

use nalgebra::Vector3;

/// An obstacle as the perception stack reports it: a bounding sphere relative to the vehicle,
/// in the body frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Obstacle {
    /// Centre relative to the vehicle, in `B`, metres.
    pub centre_body_m: [f64; 3],
    /// Radius of the bounding sphere, metres.
    pub radius_m: f64,
}

impl Obstacle {
    /// Finite centre and a finite, non-negative radius.
    pub fn is_valid(&self) -> bool {
        self.centre_body_m.iter().all(|x| x.is_finite())
            && self.radius_m.is_finite()
            && self.radius_m >= 0.0
    }
}

/// The `max` most urgent obstacles whose inflated surface is within `range` of the vehicle,
/// most urgent first (ties broken by index so that the choice is deterministic). Urgency is the
/// smaller of the clearance and the clearance projected τ_b ahead along the velocity `v`: the
/// quantity the keep-out row bounds, so an obstacle the vehicle is closing on is never the one
/// left out of the fixed slots. Returns indices.
pub fn select(
    obstacles: &[Obstacle],
    v: &Vector3<f64>,
    inflation: f64,
    brake_s: f64,
    range: f64,
    max: usize,
) -> Vec<usize> {
    let mut cand: Vec<(f64, usize)> = obstacles
        .iter()
        .enumerate()
        .filter_map(|(i, o)| {
            let c = Vector3::from(o.centre_body_m);
            let dist = c.norm();
            let d = dist - o.radius_m - inflation;
            if d > range {
                return None;
            }
            // Unit vector from the obstacle to the vehicle (any direction if they coincide).
            let n = if dist > 1e-9 { -c / dist } else { Vector3::x() };
            Some((d.min(d + brake_s * n.dot(v)), i))
        })
        .collect();
    cand.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    cand.truncate(max);
    cand.into_iter().map(|(_, i)| i).collect()
}

/// The outward unit normal at predicted point `p_bar` of the sphere centred at `c`; falls back
/// to the direction from `c` to `p0` (the current position), then to body x, when the points
/// coincide, so that it is always a unit vector.
pub fn normal(p_bar: &Vector3<f64>, p0: &Vector3<f64>, c: &Vector3<f64>) -> Vector3<f64> {
    for d in [p_bar - c, p0 - c] {
        let n = d.norm();
        if n > 1e-6 && n.is_finite() {
            return d / n;
        }
    }
    Vector3::x()
}
