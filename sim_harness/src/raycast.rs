//! Exact ray casts against a fragment, cheaper than the general GJK path parry takes for convex
//! polyhedra (which dominated the sensor cost in a profile): a bounding-sphere rejection first,
//! then the half-space (slab) clip of a convex polyhedron against its face planes.

use rapier3d::geometry::{Ray, SharedShape};
use rapier3d::math::{Pose, Vector};

/// A convex polyhedron as the intersection of its face half-spaces `n · x ≤ d` (local frame).
#[derive(Debug, Clone, PartialEq)]
pub struct ConvexPlanes {
    planes: Vec<(Vector, f32)>,
}

impl ConvexPlanes {
    /// The planes of `shape` if it is a convex polyhedron, else `None`.
    ///
    /// One plane per hull triangle, recomputed from the hull's vertices: the polyhedron's merged
    /// faces carry one representative normal, which for nearly coplanar triangles leaves the
    /// plane centimetres off the vertices that GJK (and so the physics) sees.
    pub fn from_shape(shape: &SharedShape) -> Option<Self> {
        let poly = shape.as_convex_polyhedron()?;
        let (pts, tris) = rapier3d::parry::transformation::try_convex_hull(poly.points()).ok()?;
        if pts.is_empty() {
            return None;
        }
        let centroid = pts.iter().copied().fold(Vector::ZERO, |a, p| a + p) / pts.len() as f32;
        let mut planes = Vec::with_capacity(tris.len());
        for t in &tris {
            let [a, b, c] = [
                *pts.get(t[0] as usize)?,
                *pts.get(t[1] as usize)?,
                *pts.get(t[2] as usize)?,
            ];
            let mut n = (b - a).cross(c - a);
            let len = n.length();
            if len < 1e-9 {
                continue; // degenerate sliver: its neighbours bound the solid
            }
            n /= len;
            if n.dot(centroid - a) > 0.0 {
                n = -n;
            }
            planes.push((n, n.dot(a)));
        }
        Some(ConvexPlanes { planes })
    }

    /// First hit of the local ray `o + t·d` (t in [0, max_t]) and the outward normal there; an
    /// origin inside the solid hits at t = 0 with normal −d (as parry's solid casts do).
    pub fn cast_local(&self, o: Vector, d: Vector, max_t: f32) -> Option<(f32, Vector)> {
        let mut t_in = 0.0f32;
        let mut t_out = max_t;
        let mut normal = None;
        for &(n, dd) in &self.planes {
            let denom = n.dot(d);
            let dist = dd - n.dot(o);
            if denom.abs() < 1e-12 {
                if dist < 0.0 {
                    return None;
                }
                continue;
            }
            let t = dist / denom;
            if denom < 0.0 {
                if t > t_in {
                    t_in = t;
                    normal = Some(n);
                }
            } else if t < t_out {
                t_out = t;
            }
            if t_in > t_out {
                return None;
            }
        }
        Some((t_in, normal.unwrap_or(-d)))
    }
}

/// Whether the ray from `o` along unit `d` passes within `r` of `c` ahead of the origin (or
/// starts inside that sphere), up to `max_t`.
pub fn ray_meets_sphere(o: Vector, d: Vector, max_t: f32, c: Vector, r: f32) -> bool {
    let oc = c - o;
    let b = oc.dot(d);
    let c2 = oc.length_squared();
    let r2 = r * r;
    if c2 <= r2 {
        return true;
    }
    if b < 0.0 || b - r > max_t {
        return false;
    }
    c2 - b * b <= r2
}

/// First hit of a world ray on `shape` at `pose`: the polyhedron fast path when `planes` is
/// given, parry's cast otherwise. Returns (time of impact, world normal).
pub fn cast(
    shape: &SharedShape,
    planes: Option<&ConvexPlanes>,
    pose: &Pose,
    radius: f32,
    ray: &Ray,
    max_t: f32,
) -> Option<(f32, Vector)> {
    if !ray_meets_sphere(ray.origin, ray.dir, max_t, pose.translation, radius) {
        return None;
    }
    match planes {
        Some(p) => {
            let o = pose.inverse_transform_point(ray.origin);
            let d = pose.rotation.conjugate() * ray.dir;
            p.cast_local(o, d, max_t)
                .map(|(t, n)| (t, pose.rotation * n))
        }
        None => shape
            .cast_ray_and_get_normal(pose, ray, max_t, true)
            .map(|h| (h.time_of_impact, h.normal)),
    }
}
