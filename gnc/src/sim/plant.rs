//! A 6-DOF rigid body in microgravity: translational double integrator in the inertial frame
//! and Euler's equations with a diagonal inertia. Forces and torques act in the body frame.

use crate::allocation::Wrench;
use crate::vehicle::{INERTIA_KGM2, MASS_KG};
use nalgebra::{UnitQuaternion, Vector3};

/// Truth state of the test plant.
#[derive(Debug, Clone, PartialEq)]
pub struct RigidBodyPlant {
    /// Position of the vehicle in `I`, metres.
    pub pos_i: Vector3<f64>,
    /// Velocity in `I`, m/s.
    pub vel_i: Vector3<f64>,
    /// Attitude `q_ib`: rotates vectors from `I` to `B` (the ICD's convention).
    pub q_ib: UnitQuaternion<f64>,
    /// Body rate in `B`, rad/s.
    pub omega_b: Vector3<f64>,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Diagonal of the inertia, kg·m².
    pub inertia_kgm2: Vector3<f64>,
}

impl RigidBodyPlant {
    /// The nominal vehicle of SPEC §4 at rest at `pos_i` with attitude `q_ib`.
    pub fn new(pos_i: Vector3<f64>, q_ib: UnitQuaternion<f64>) -> Self {
        RigidBodyPlant {
            pos_i,
            vel_i: Vector3::zeros(),
            q_ib,
            omega_b: Vector3::zeros(),
            mass_kg: MASS_KG,
            inertia_kgm2: Vector3::repeat(INERTIA_KGM2),
        }
    }

    /// Specific force the accelerometer would read for `wrench`, in `B`, m/s².
    pub fn specific_force_b(&self, wrench: &Wrench) -> Vector3<f64> {
        Vector3::from(wrench.force_n) / self.mass_kg
    }

    /// Advances by `dt` seconds holding `wrench` constant (zero-order hold), with an extra
    /// inertial acceleration `perturb_i` (the workspace's stochastic perturbation).
    pub fn step(&mut self, wrench: &Wrench, perturb_i: Vector3<f64>, dt: f64) {
        let a_i = self.q_ib.inverse() * self.specific_force_b(wrench) + perturb_i;
        self.pos_i += self.vel_i * dt + a_i * (0.5 * dt * dt);
        self.vel_i += a_i * dt;
        // Euler's equations; sub-stepped so the gyroscopic term stays accurate at high rates.
        const SUB: usize = 5;
        let h = dt / SUB as f64;
        let tau = Vector3::from(wrench.torque_nm);
        let j = self.inertia_kgm2;
        for _ in 0..SUB {
            let jw = j.component_mul(&self.omega_b);
            let wdot = (tau - self.omega_b.cross(&jw)).component_div(&j);
            let w_mid = self.omega_b + wdot * (0.5 * h);
            self.omega_b += wdot * h;
            // dR_bi/dt = −[ω]× R_bi: a body-frame rotation by −ω h applied on the left.
            self.q_ib = UnitQuaternion::from_scaled_axis(-w_mid * h) * self.q_ib;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_force_is_exact_double_integrator() {
        let mut p = RigidBodyPlant::new(Vector3::zeros(), UnitQuaternion::identity());
        let w = Wrench {
            force_n: [10.0, 0.0, 0.0],
            torque_nm: [0.0; 3],
        };
        for _ in 0..20 {
            p.step(&w, Vector3::zeros(), 0.05);
        }
        // a = 0.2 m/s² for 1 s.
        assert!((p.pos_i.x - 0.1).abs() < 1e-12);
        assert!((p.vel_i.x - 0.2).abs() < 1e-12);
    }

    #[test]
    fn body_rate_rotates_vectors_the_icd_way() {
        let mut p = RigidBodyPlant::new(Vector3::zeros(), UnitQuaternion::identity());
        p.omega_b = Vector3::new(0.0, 0.0, 0.1);
        for _ in 0..20 {
            p.step(&Wrench::default(), Vector3::zeros(), 0.05);
        }
        // Body yawed +0.1 rad about z: an inertial +x vector appears rotated by −0.1 rad in B.
        let x_b = p.q_ib * Vector3::x();
        assert!((libm::atan2(x_b.y, x_b.x) + 0.1).abs() < 1e-9);
    }
}
