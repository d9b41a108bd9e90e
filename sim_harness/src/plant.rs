//! The rapier3d world: the free-flying vehicle (SPEC §4), the debris field, zero gravity with a
//! stochastic perturbation, and collision detection from contact events.

use std::sync::atomic::{AtomicBool, Ordering};

use rapier3d::dynamics::{SoftBodySet, SoftBodyTearEvent};
use rapier3d::geometry::{ContactPair, Ray, SharedShape};
use rapier3d::math::{Pose, Real, Vector};
use rapier3d::parry::mass_properties::MassProperties;
use rapier3d::prelude::{
    ActiveEvents, ColliderBuilder, ColliderHandle, ColliderSet, CollisionEvent, EventHandler,
    PhysicsWorld, RigidBodyBuilder, RigidBodyHandle, RigidBodySet,
};

use crate::config::{VehicleConfig, WorldConfig};
use crate::debris::{DebrisShape, DebrisSpec};
use crate::error::SimError;
use crate::raycast::{self, ConvexPlanes};
use crate::rng::SimRng;

/// Ground truth of the vehicle, in the ICD's conventions.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleState {
    /// Position in `I`, metres.
    pub position_m: [f32; 3],
    /// Velocity in `I`, m/s.
    pub velocity_mps: [f32; 3],
    /// Attitude `[w, x, y, z]`, rotating vectors from `I` to `B`.
    pub att_q_ib: [f32; 4],
    /// Angular rate of `B` in `B`, rad/s.
    pub omega_body_radps: [f32; 3],
}

/// A fragment's physics handles and appearance.
#[derive(Debug, Clone)]
pub struct DebrisBody {
    /// Rigid body.
    pub body: RigidBodyHandle,
    /// Its single collider.
    pub collider: ColliderHandle,
    /// Shape, shared with the collider, for the sensors' direct ray casts.
    pub shape: SharedShape,
    /// Bounding radius about the body origin, metres.
    pub radius: f32,
    /// Diffuse RGB reflectance.
    pub albedo: [f32; 3],
    /// Specular reflectance.
    pub specular: f32,
    /// Face planes when the shape is a convex polyhedron (the sensors' fast ray path).
    pub planes: Option<ConvexPlanes>,
}

impl DebrisBody {
    /// First hit of `ray` within `max_t` on this fragment at `pose`: (time of impact, normal).
    pub fn cast_ray(&self, pose: &Pose, ray: &Ray, max_t: f32) -> Option<(f32, Vector)> {
        raycast::cast(
            &self.shape,
            self.planes.as_ref(),
            pose,
            self.radius,
            ray,
            max_t,
        )
    }
}

/// A fragment's pose this step, as the sensors see it.
#[derive(Debug, Clone, Copy)]
pub struct DebrisView {
    /// Collider pose in `I`.
    pub pose: Pose,
    /// Bounding radius about `pose.translation`, metres.
    pub radius: f32,
    /// Index into [`Plant::debris`].
    pub index: usize,
}

/// Records whether the vehicle's collider started touching anything during a step.
struct CollisionLog {
    vehicle: ColliderHandle,
    hit: AtomicBool,
}

impl EventHandler for CollisionLog {
    fn handle_collision_event(
        &self,
        _bodies: &RigidBodySet,
        _colliders: &ColliderSet,
        event: CollisionEvent,
        _contact_pair: Option<&ContactPair>,
    ) {
        if let CollisionEvent::Started(a, b, _) = event {
            if a == self.vehicle || b == self.vehicle {
                self.hit.store(true, Ordering::Relaxed);
            }
        }
    }

    fn handle_contact_force_event(
        &self,
        _dt: Real,
        _bodies: &RigidBodySet,
        _colliders: &ColliderSet,
        _contact_pair: &ContactPair,
        _total_force_magnitude: Real,
    ) {
    }

    fn handle_soft_body_tear_event(&self, _soft_bodies: &SoftBodySet, _event: &SoftBodyTearEvent) {}
}

/// Outcome of one physics step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhysicsStep {
    /// The vehicle started a contact during the step.
    pub collided: bool,
    /// Mean acceleration of the vehicle over the step, in `I`, m/s².
    pub accel_inertial: [f32; 3],
}

/// The physics world of one episode.
pub struct Plant {
    world: PhysicsWorld,
    vehicle: RigidBodyHandle,
    vehicle_collider: ColliderHandle,
    vehicle_shape: SharedShape,
    debris: Vec<DebrisBody>,
    mass_kg: f32,
    perturbation_mps2: f32,
    rng: SimRng,
}

fn vec(a: [f32; 3]) -> Vector {
    Vector::new(a[0], a[1], a[2])
}

fn arr(v: Vector) -> [f32; 3] {
    [v.x, v.y, v.z]
}

/// Builds the collider shape of a fragment; a degenerate hull falls back to its bounding ball.
fn debris_collider(shape: &DebrisShape) -> ColliderBuilder {
    match shape {
        DebrisShape::Ball(r) => ColliderBuilder::ball(*r),
        DebrisShape::Cuboid(h) => ColliderBuilder::cuboid(h[0], h[1], h[2]),
        DebrisShape::Hull(pts) => {
            let pts: Vec<Vector> = pts.iter().map(|p| vec(*p)).collect();
            ColliderBuilder::convex_hull(&pts)
                .unwrap_or_else(|| ColliderBuilder::ball(shape.bounding_radius()))
        }
    }
}

impl Plant {
    /// Builds the world: the vehicle at rest at `start` (body-to-inertial pose, rapier's
    /// convention), and the fragments of `debris`.
    pub fn new(
        vehicle: &VehicleConfig,
        inertia_kgm2: [f32; 3],
        world_cfg: &WorldConfig,
        dt_s: f32,
        start: Pose,
        debris: &[DebrisSpec],
        rng: SimRng,
    ) -> Plant {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::ZERO;
        world.integration_parameters.dt = dt_s;
        let h = vehicle.half_extents_m;
        let body = RigidBodyBuilder::dynamic()
            .pose(start)
            .can_sleep(false)
            .additional_mass_properties(MassProperties::new(
                Vector::ZERO,
                vehicle.mass_kg,
                vec(inertia_kgm2),
            ));
        // Density 0: the mass properties above are the vehicle's, not the box's.
        let collider = ColliderBuilder::cuboid(h[0], h[1], h[2])
            .density(0.0)
            .active_events(ActiveEvents::COLLISION_EVENTS);
        let (vh, vc) = world.insert(body, collider);
        let vehicle_shape = SharedShape::cuboid(h[0], h[1], h[2]);
        let mut bodies = Vec::with_capacity(debris.len());
        for d in debris {
            let rb = RigidBodyBuilder::dynamic()
                .translation(vec(d.position))
                .rotation(vec(d.rotation))
                .linvel(vec(d.linvel))
                .angvel(vec(d.angvel))
                // Sleeping debris would stop drifting: in microgravity nothing comes to rest.
                .can_sleep(false);
            let col = debris_collider(&d.shape).density(d.density).build();
            let shape = col.shared_shape().clone();
            let (bh, ch) = world.insert(rb, col);
            bodies.push(DebrisBody {
                body: bh,
                collider: ch,
                radius: d.shape.bounding_radius(),
                planes: ConvexPlanes::from_shape(&shape),
                shape,
                albedo: d.albedo,
                specular: d.specular,
            });
        }
        Plant {
            world,
            vehicle: vh,
            vehicle_collider: vc,
            vehicle_shape,
            debris: bodies,
            mass_kg: vehicle.mass_kg,
            perturbation_mps2: world_cfg.perturbation_mps2,
            rng,
        }
    }

    /// The fragments.
    pub fn debris(&self) -> &[DebrisBody] {
        &self.debris
    }

    /// Velocity of fragment `index` in `I`, m/s (`None` past the last fragment).
    pub fn debris_velocity(&self, index: usize) -> Option<[f32; 3]> {
        let d = self.debris.get(index)?;
        self.world.bodies.get(d.body).map(|rb| arr(rb.linvel()))
    }

    /// Applies the body-frame force (N) and torque (N·m) for one step of `dt` and integrates.
    pub fn step(
        &mut self,
        force_body_n: [f32; 3],
        torque_body_nm: [f32; 3],
    ) -> Result<PhysicsStep, SimError> {
        let a = self.perturbation_mps2 as f64;
        let mut pert = [0.0f32; 3];
        for p in pert.iter_mut() {
            *p = self.rng.uniform(-a, a) as f32;
        }
        let dt = self.world.integration_parameters.dt;
        let rb = self
            .world
            .bodies
            .get_mut(self.vehicle)
            .ok_or(SimError::PhysicsDiverged)?;
        let rot = *rb.rotation();
        let v0 = rb.linvel();
        let f = rot * vec(force_body_n) + vec(pert) * self.mass_kg;
        // rapier keeps user forces across steps: clear last step's before adding this one's.
        rb.reset_forces(true);
        rb.reset_torques(true);
        rb.add_force(f, true);
        rb.add_torque(rot * vec(torque_body_nm), true);
        let log = CollisionLog {
            vehicle: self.vehicle_collider,
            hit: AtomicBool::new(false),
        };
        self.world.step_with_events(&(), &log);
        if !self.world.quarantine().is_empty() {
            return Err(SimError::PhysicsDiverged);
        }
        let rb = self
            .world
            .bodies
            .get(self.vehicle)
            .ok_or(SimError::PhysicsDiverged)?;
        let acc = (rb.linvel() - v0) / dt;
        Ok(PhysicsStep {
            collided: log.hit.load(Ordering::Relaxed),
            accel_inertial: arr(acc),
        })
    }

    /// Pose of the vehicle (body to inertial).
    pub fn vehicle_pose(&self) -> Pose {
        self.world
            .bodies
            .get(self.vehicle)
            .map(|rb| *rb.position())
            .unwrap_or(Pose::IDENTITY)
    }

    /// Ground truth of the vehicle.
    pub fn vehicle_state(&self) -> VehicleState {
        let Some(rb) = self.world.bodies.get(self.vehicle) else {
            return VehicleState::default();
        };
        let pose = rb.position();
        let q_bi = pose.rotation;
        // ICD attitude rotates I → B: the inverse of rapier's body-to-world rotation.
        let q_ib = q_bi.conjugate();
        let omega_b = q_ib * rb.angvel();
        VehicleState {
            position_m: arr(pose.translation),
            velocity_mps: arr(rb.linvel()),
            att_q_ib: [q_ib.w, q_ib.x, q_ib.y, q_ib.z],
            omega_body_radps: arr(omega_b),
        }
    }

    /// Linear momentum (kg·m/s) and angular momentum about the centre of mass (kg·m²/s) of the
    /// vehicle, in `I`.
    pub fn vehicle_momentum(&self, inertia_kgm2: [f32; 3]) -> ([f32; 3], [f32; 3]) {
        let Some(rb) = self.world.bodies.get(self.vehicle) else {
            return ([0.0; 3], [0.0; 3]);
        };
        let q = rb.position().rotation;
        let w_b = q.conjugate() * rb.angvel();
        let l_b = Vector::new(
            inertia_kgm2[0] * w_b.x,
            inertia_kgm2[1] * w_b.y,
            inertia_kgm2[2] * w_b.z,
        );
        (arr(rb.linvel() * self.mass_kg), arr(q * l_b))
    }

    /// Sets the vehicle's velocity (`I`, m/s) and body rate (`B`, rad/s); for tests and scripted
    /// scenarios.
    pub fn set_vehicle_velocity(&mut self, linvel: [f32; 3], omega_body: [f32; 3]) {
        if let Some(rb) = self.world.bodies.get_mut(self.vehicle) {
            let q = rb.position().rotation;
            rb.set_linvel(vec(linvel), true);
            rb.set_angvel(q * vec(omega_body), true);
        }
    }

    /// Snapshot of every fragment's pose, in fragment order.
    pub fn debris_views(&self, out: &mut Vec<DebrisView>) {
        out.clear();
        for (index, d) in self.debris.iter().enumerate() {
            if let Some(c) = self.world.colliders.get(d.collider) {
                out.push(DebrisView {
                    pose: *c.position(),
                    radius: d.radius,
                    index,
                });
            }
        }
    }

    /// Surface-to-surface clearance from the vehicle to the nearest fragment, metres, looking
    /// no further than `horizon_m` (beyond it, `horizon_m` is returned).
    pub fn clearance(&self, views: &[DebrisView], horizon_m: f32) -> f32 {
        let vp = self.vehicle_pose();
        let vr = self.vehicle_shape.compute_local_bounding_sphere().radius;
        let mut best = horizon_m;
        for v in views {
            let centre_gap = (v.pose.translation - vp.translation).length() - v.radius - vr;
            if centre_gap >= best {
                continue;
            }
            let shape = &self.debris[v.index].shape;
            let d = rapier3d::parry::query::distance(&vp, &*self.vehicle_shape, &v.pose, &**shape)
                .map(|d| d.distance)
                // Unsupported pairs cannot occur (box vs ball/box/convex); the bound is safe.
                .unwrap_or(centre_gap.max(0.0));
            best = best.min(d);
        }
        best
    }

    /// A ray cast through rapier's own query pipeline (BVH), for cross-checks and benchmarks:
    /// the first fragment hit by the ray from `origin` along unit `dir` within `max_toi`.
    pub fn cast_ray_bvh(&self, origin: [f32; 3], dir: [f32; 3], max_toi: f32) -> Option<f32> {
        let ray = Ray::new(vec(origin), vec(dir));
        let filter = rapier3d::pipeline::QueryFilter::default().exclude_rigid_body(self.vehicle);
        self.world
            .cast_ray_and_get_normal(&ray, max_toi, true, filter)
            .map(|(_, hit)| hit.time_of_impact)
    }
}
