//! Obstacles for the MPC from the LiDAR sweep (ours): returns within range are grouped by greedy
//! single-pass clustering, and each group becomes the bounding sphere of its points, in `B`.
//! A blacked-out sweep yields no obstacles: the MPC then flies blind, which is the fault's point.

use gnc::mpc::Obstacle;

/// Returns farther than this are ignored, m (the MPC looks 20 m ahead).
pub const PERCEPTION_RANGE_M: f32 = 25.0;
/// A return within this distance of a cluster's box joins it, m.
pub const LINK_M: f32 = 2.0;
/// Largest box diagonal of one cluster, m: the largest fragment's bounding diameter (SPEC §4: 5 m),
/// so chained neighbours become several spheres instead of one that swallows the vehicle.
pub const MAX_CLUSTER_DIAGONAL_M: f32 = 5.0;
/// Added to every cluster's radius, m: the returns cover only the near face of a fragment.
pub const FAR_SIDE_MARGIN_M: f64 = 1.0;
/// Most clusters kept (the nearest), bounding the work per sweep.
pub const MAX_CLUSTERS: usize = 64;

#[derive(Debug, Clone, Copy)]
struct Cluster {
    lo: [f32; 3],
    hi: [f32; 3],
}

impl Cluster {
    fn gap(&self, p: &[f32; 3]) -> f32 {
        let mut s = 0.0;
        for ((lo, hi), x) in self.lo.iter().zip(&self.hi).zip(p) {
            let d = (lo - x).max(x - hi).max(0.0);
            s += d * d;
        }
        s.sqrt()
    }

    fn diagonal_with(&self, p: &[f32; 3]) -> f32 {
        let mut s = 0.0;
        for ((lo, hi), x) in self.lo.iter().zip(&self.hi).zip(p) {
            let d = hi.max(*x) - lo.min(*x);
            s += d * d;
        }
        s.sqrt()
    }

    fn grow(&mut self, p: &[f32; 3]) {
        for ((lo, hi), x) in self.lo.iter_mut().zip(self.hi.iter_mut()).zip(p) {
            *lo = lo.min(*x);
            *hi = hi.max(*x);
        }
    }
}

/// Bounding spheres of the clustered returns (`points` in `B`, metres), nearest first.
/// Non-finite points are skipped. Deterministic: the result depends only on the point order.
pub fn obstacles_from_points(points: &[[f32; 3]]) -> Vec<Obstacle> {
    let mut clusters: Vec<Cluster> = Vec::new();
    for p in points {
        if !p.iter().all(|x| x.is_finite()) {
            continue;
        }
        let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        if r > PERCEPTION_RANGE_M {
            continue;
        }
        match clusters
            .iter_mut()
            .find(|c| c.gap(p) <= LINK_M && c.diagonal_with(p) <= MAX_CLUSTER_DIAGONAL_M)
        {
            Some(c) => c.grow(p),
            None => clusters.push(Cluster { lo: *p, hi: *p }),
        }
    }
    let mut out: Vec<Obstacle> = clusters
        .iter()
        .map(|c| {
            let centre: [f64; 3] = std::array::from_fn(|k| f64::from(0.5 * (c.lo[k] + c.hi[k])));
            let half: [f64; 3] = std::array::from_fn(|k| f64::from(0.5 * (c.hi[k] - c.lo[k])));
            let radius = (half[0] * half[0] + half[1] * half[1] + half[2] * half[2]).sqrt();
            Obstacle {
                centre_body_m: centre,
                radius_m: radius + FAR_SIDE_MARGIN_M,
            }
        })
        .collect();
    let dist = |o: &Obstacle| {
        let c = o.centre_body_m;
        (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt() - o.radius_m
    };
    out.sort_by(|a, b| dist(a).total_cmp(&dist(b)));
    out.truncate(MAX_CLUSTERS);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SIL-002: two separated groups of returns become two spheres containing their points.
    #[test]
    fn sil_002_clusters_become_bounding_spheres() {
        let mut pts = Vec::new();
        for i in 0..10 {
            let t = i as f32 * 0.1;
            pts.push([10.0 + t, 1.0, 0.0]);
            pts.push([0.0, -15.0, t]);
        }
        pts.push([80.0, 0.0, 0.0]); // beyond range
        pts.push([f32::NAN, 0.0, 0.0]);
        let obs = obstacles_from_points(&pts);
        assert_eq!(obs.len(), 2);
        assert!(obs[0].centre_body_m[0] > 9.0, "nearest first");
        for p in pts.iter().filter(|p| p[0].is_finite() && p[0] < 50.0) {
            let inside = obs.iter().any(|o| {
                let d: f64 = (0..3)
                    .map(|k| (f64::from(p[k]) - o.centre_body_m[k]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                d <= o.radius_m + 1e-6
            });
            assert!(inside, "{p:?} outside every sphere");
        }
    }
}
