//! Procedural debris field (SPEC §3–4): 15–80 convex fragments, half of them within 15 m of the
//! start–goal segment, drifting ≤ 0.2 m/s and tumbling ≤ 10 °/s, with randomized shape, size,
//! density and albedo. Generation is a pure function of the configuration and a generator, so the
//! field can be checked without building a physics world.

use crate::config::WorldConfig;
use crate::rng::SimRng;

/// Shape of one fragment, in its own frame.
#[derive(Debug, Clone, PartialEq)]
pub enum DebrisShape {
    /// Sphere of this radius, metres.
    Ball(f32),
    /// Box of these half-extents, metres.
    Cuboid([f32; 3]),
    /// Convex hull of these points (body frame), metres.
    Hull(Vec<[f32; 3]>),
}

impl DebrisShape {
    /// Radius of a sphere about the body origin that contains the shape.
    pub fn bounding_radius(&self) -> f32 {
        match self {
            DebrisShape::Ball(r) => *r,
            DebrisShape::Cuboid(h) => (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt(),
            DebrisShape::Hull(pts) => pts
                .iter()
                .map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt())
                .fold(0.0, f32::max),
        }
    }
}

/// One fragment, ready to be inserted into the physics world.
#[derive(Debug, Clone, PartialEq)]
pub struct DebrisSpec {
    /// Shape.
    pub shape: DebrisShape,
    /// Position of the body origin in `I`, metres.
    pub position: [f32; 3],
    /// Initial orientation as a rotation vector (axis × angle), radians.
    pub rotation: [f32; 3],
    /// Drift velocity, m/s.
    pub linvel: [f32; 3],
    /// Tumble rate, rad/s.
    pub angvel: [f32; 3],
    /// Density, kg/m³.
    pub density: f32,
    /// Diffuse reflectance per RGB channel.
    pub albedo: [f32; 3],
    /// Specular reflectance (glint strength).
    pub specular: f32,
    /// Placed near the start–goal segment.
    pub near_segment: bool,
}

fn v3(a: [f64; 3]) -> [f32; 3] {
    [a[0] as f32, a[1] as f32, a[2] as f32]
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// Distance from `p` to the segment `a`–`b`.
pub fn distance_to_segment(p: [f32; 3], a: [f32; 3], b: [f32; 3]) -> f32 {
    let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let ap = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2];
    let t = if l2 > 0.0 {
        ((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist(p, [a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]])
}

fn sample_shape(cfg: &WorldConfig, rng: &mut SimRng) -> DebrisShape {
    let size = rng.uniform(cfg.debris_size_m.0 as f64, cfg.debris_size_m.1 as f64) as f32;
    let r = 0.5 * size;
    match rng.int_inclusive(0, 2) {
        0 => DebrisShape::Ball(r),
        1 => {
            // Longest half-extent fixed so the bounding diameter equals `size`.
            let a = rng.uniform(0.2, 1.0) as f32;
            let b = rng.uniform(0.2, 1.0) as f32;
            let n = (1.0 + a * a + b * b).sqrt();
            DebrisShape::Cuboid([r / n, r * a / n, r * b / n])
        }
        _ => {
            let n = rng.int_inclusive(8, 16) as usize;
            let mut pts = Vec::with_capacity(n);
            for _ in 0..n {
                let d = rng.unit_vector();
                let k = r as f64 * rng.uniform(0.5, 1.0);
                pts.push(v3([d[0] * k, d[1] * k, d[2] * k]));
            }
            DebrisShape::Hull(pts)
        }
    }
}

/// Draws the debris field for an episode from `start` to `goal`.
///
/// Fragments are placed by rejection: a candidate is dropped if its bounding sphere comes within
/// `start_clearance_m` of the start, `goal_clearance_m` of the goal, or touches another fragment.
/// After a bounded number of tries a fragment is skipped rather than looping forever, so a crowded
/// configuration yields fewer fragments instead of hanging.
pub fn generate(
    cfg: &WorldConfig,
    start: [f32; 3],
    goal: [f32; 3],
    rng: &mut SimRng,
) -> Vec<DebrisSpec> {
    const MAX_TRIES: usize = 200;
    let count = rng.int_inclusive(cfg.debris_count.0 as u64, cfg.debris_count.1 as u64) as usize;
    let near = (count as f32 * cfg.near_segment_fraction).round() as usize;
    let h = cfg.half_extent_m as f64;
    let mut out: Vec<DebrisSpec> = Vec::with_capacity(count);
    for i in 0..count {
        let near_segment = i < near;
        let shape = sample_shape(cfg, rng);
        let rb = shape.bounding_radius();
        let mut placed = None;
        for _ in 0..MAX_TRIES {
            let p = if near_segment {
                let t = rng.unit();
                let off = rng.in_ball(cfg.near_segment_radius_m as f64);
                let on = [
                    start[0] as f64 + t * (goal[0] - start[0]) as f64,
                    start[1] as f64 + t * (goal[1] - start[1]) as f64,
                    start[2] as f64 + t * (goal[2] - start[2]) as f64,
                ];
                v3([on[0] + off[0], on[1] + off[1], on[2] + off[2]])
            } else {
                v3([rng.uniform(-h, h), rng.uniform(-h, h), rng.uniform(-h, h)])
            };
            let clear_start = dist(p, start) > rb + cfg.start_clearance_m;
            let clear_goal = dist(p, goal) > rb + cfg.goal_clearance_m;
            let clear_others = out
                .iter()
                .all(|o| dist(p, o.position) > rb + o.shape.bounding_radius() + 0.5);
            if clear_start && clear_goal && clear_others {
                placed = Some(p);
                break;
            }
        }
        let Some(position) = placed else { continue };
        let rot = rng.in_ball(core::f64::consts::PI);
        let linvel = rng.in_ball(cfg.debris_max_drift_mps as f64);
        let angvel = rng.in_ball((cfg.debris_max_tumble_dps as f64).to_radians());
        let density = rng.uniform(
            cfg.debris_density_kgm3.0 as f64,
            cfg.debris_density_kgm3.1 as f64,
        ) as f32;
        let base = rng.uniform(cfg.debris_albedo.0 as f64, cfg.debris_albedo.1 as f64) as f32;
        // A slight tint per channel (metal, MLI gold foil, paint), kept within the albedo range.
        let mut albedo = [base; 3];
        for a in albedo.iter_mut() {
            *a = (*a * rng.uniform(0.85, 1.15) as f32).clamp(0.0, 1.0);
        }
        let specular = rng.uniform(0.0, 1.0) as f32;
        out.push(DebrisSpec {
            shape,
            position,
            rotation: v3(rot),
            linvel: v3(linvel),
            angvel: v3(angvel),
            density,
            albedo,
            specular,
            near_segment,
        });
    }
    out
}
