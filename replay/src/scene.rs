//! The 3-D scene's messages: frames, debris shapes, goal and beacon, trajectory and commanded
//! force, in Foxglove's JSON forms. Frames: `world` is the plant's inertial frame `I`, `vehicle`
//! the body frame `B`, `debris/<i>` fragment `i`'s body frame.

use nalgebra::{UnitQuaternion, Vector3};
use rapier3d::math::Pose;
use serde_json::{json, Value};
use sim_harness::plant::{DebrisBody, DebrisView};

/// The inertial frame.
pub const WORLD: &str = "world";
/// The vehicle's body frame.
pub const VEHICLE: &str = "vehicle";

/// Fragment `index`'s body frame.
pub fn debris_frame(index: usize) -> String {
    format!("debris/{index}")
}

/// Foxglove's `time` of a flight-clock instant.
pub fn stamp(time_ns: u64) -> Value {
    json!({ "sec": time_ns / 1_000_000_000, "nsec": time_ns % 1_000_000_000 })
}

/// `x` to `1 / per_unit`: a viewer needs no finer, and the short decimals keep the transforms
/// (most of the file) a third of their full-precision length. Dividing the rounded integer
/// gives the double nearest the decimal, so it prints as that decimal.
fn rounded(x: f64, per_unit: f64) -> f64 {
    (x * per_unit).round() / per_unit
}

/// Positions to 0.1 mm.
fn vec3(v: [f64; 3]) -> Value {
    json!({ "x": rounded(v[0], 1e4), "y": rounded(v[1], 1e4), "z": rounded(v[2], 1e4) })
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Value {
    json!({ "r": rounded(r, 1e3), "g": rounded(g, 1e3), "b": rounded(b, 1e3), "a": a })
}

fn pose_json(position: [f64; 3], q: UnitQuaternion<f64>) -> Value {
    json!({ "position": vec3(position), "orientation": quat_json(q) })
}

fn quat_json(q: UnitQuaternion<f64>) -> Value {
    // Components to 10⁻⁶ (an attitude error under 10⁻⁵ rad).
    let c = |x: f64| rounded(x, 1e6);
    json!({ "x": c(q.i), "y": c(q.j), "z": c(q.k), "w": c(q.w) })
}

fn identity() -> Value {
    pose_json([0.0; 3], UnitQuaternion::identity())
}

/// A rapier pose (body to world) as a translation and a rotation.
fn parts(p: &Pose) -> ([f64; 3], UnitQuaternion<f64>) {
    let t = p.translation;
    let r = p.rotation;
    let q = nalgebra::Quaternion::new(
        f64::from(r.w),
        f64::from(r.x),
        f64::from(r.y),
        f64::from(r.z),
    );
    (
        [f64::from(t.x), f64::from(t.y), f64::from(t.z)],
        UnitQuaternion::from_quaternion(q),
    )
}

/// One `foxglove.FrameTransform`: `child` posed in `world` by `pose`.
pub fn transform(time_ns: u64, child: &str, pose: &Pose) -> Value {
    let (t, q) = parts(pose);
    json!({
        "timestamp": stamp(time_ns),
        "parent_frame_id": WORLD,
        "child_frame_id": child,
        "translation": vec3(t),
        "rotation": quat_json(q),
    })
}

/// A scene entity that stays until replaced (`lifetime` 0), in `frame`.
fn entity(time_ns: u64, id: &str, frame: &str, shapes: Value) -> Value {
    let mut e = json!({
        "timestamp": stamp(time_ns),
        "frame_id": frame,
        "id": id,
        "lifetime": { "sec": 0, "nsec": 0 },
        // Drawn where its frame is at each instant, so a tumbling fragment tumbles.
        "frame_locked": true,
        "spheres": [], "cubes": [], "arrows": [], "lines": [], "triangles": [],
    });
    if let (Value::Object(e), Value::Object(s)) = (&mut e, shapes) {
        e.extend(s);
    }
    e
}

/// Each fragment's true shape in its own frame: a sphere, a box or the convex hull's triangles,
/// grey with the fragment's albedo.
pub fn debris_entities(time_ns: u64, debris: &[DebrisBody], views: &[DebrisView]) -> Vec<Value> {
    views
        .iter()
        .filter_map(|v| {
            let d = debris.get(v.index)?;
            let [r, g, b] = d.albedo.map(f64::from);
            let color = rgba(r, g, b, 0.9);
            let shape = &d.shape;
            let shapes = if let Some(ball) = shape.as_ball() {
                let s = 2.0 * f64::from(ball.radius);
                json!({ "spheres": [{ "pose": identity(), "size": vec3([s; 3]), "color": color }] })
            } else if let Some(cuboid) = shape.as_cuboid() {
                let h = cuboid.half_extents;
                let size = [2.0 * f64::from(h.x), 2.0 * f64::from(h.y), 2.0 * f64::from(h.z)];
                json!({ "cubes": [{ "pose": identity(), "size": vec3(size), "color": color }] })
            } else if let Some(hull) = shape.as_convex_polyhedron() {
                let (vertices, faces) = hull.to_trimesh();
                // A triangle list: three points a triangle, without an index buffer.
                let points: Vec<Value> = faces
                    .iter()
                    .flat_map(|f| f.iter().map(|&k| vertices[k as usize]))
                    .map(|p| vec3([f64::from(p.x), f64::from(p.y), f64::from(p.z)]))
                    .collect();
                json!({ "triangles": [{ "pose": identity(), "points": points, "color": color, "indices": [] }] })
            } else {
                // Any other shape as its bounding sphere.
                let s = 2.0 * f64::from(v.radius);
                json!({ "spheres": [{ "pose": identity(), "size": vec3([s; 3]), "color": color }] })
            };
            let frame = debris_frame(v.index);
            Some(entity(time_ns, &frame, &frame, shapes))
        })
        .collect()
}

/// The goal (a translucent sphere of the success radius) and its beacon (a small cube).
pub fn goal_entities(time_ns: u64, goal_m: [f32; 3], success_radius_m: f32) -> Vec<Value> {
    let g = goal_m.map(f64::from);
    let d = 2.0 * f64::from(success_radius_m);
    vec![
        entity(
            time_ns,
            "goal",
            WORLD,
            json!({ "spheres": [{ "pose": pose_json(g, UnitQuaternion::identity()),
                "size": vec3([d; 3]), "color": rgba(0.1, 0.8, 0.2, 0.35) }] }),
        ),
        entity(
            time_ns,
            "beacon",
            WORLD,
            json!({ "cubes": [{ "pose": pose_json(g, UnitQuaternion::identity()),
                "size": vec3([0.3; 3]), "color": rgba(1.0, 0.85, 0.1, 1.0) }] }),
        ),
    ]
}

/// The path flown so far, a line strip in `world`.
pub fn trajectory_entity(time_ns: u64, path: &[[f32; 3]]) -> Value {
    let points: Vec<Value> = path.iter().map(|p| vec3(p.map(f64::from))).collect();
    entity(
        time_ns,
        "trajectory",
        WORLD,
        json!({ "lines": [{ "type": 0, "pose": identity(), "thickness": 2.0,
            "scale_invariant": true, "points": points, "color": rgba(0.2, 0.6, 1.0, 1.0) }] }),
    )
}

/// The vehicle (a 1 m cube) with the commanded force as an arrow in its frame, its length the
/// normalized force's norm × 3 m.
pub fn vehicle_entity(time_ns: u64, force: [f32; 3]) -> Value {
    let f = Vector3::new(
        f64::from(force[0]),
        f64::from(force[1]),
        f64::from(force[2]),
    );
    let n = f.norm();
    let arrows = if n > 1e-6 {
        // Foxglove's arrow points along +x of its pose.
        let q = UnitQuaternion::rotation_between(&Vector3::x(), &f).unwrap_or_else(|| {
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
        });
        vec![
            json!({ "pose": pose_json([0.0; 3], q), "shaft_length": 3.0 * n, "shaft_diameter": 0.08,
            "head_length": 0.3, "head_diameter": 0.2, "color": rgba(1.0, 0.3, 0.1, 1.0) }),
        ]
    } else {
        Vec::new()
    };
    entity(
        time_ns,
        "vehicle",
        VEHICLE,
        json!({
            "cubes": [{ "pose": identity(), "size": vec3([1.0; 3]), "color": rgba(0.9, 0.9, 0.95, 1.0) }],
            "arrows": arrows,
        }),
    )
}
