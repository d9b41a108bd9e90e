//! π_safe, the failsafe sub-policy (SPEC §3): station keeping — zero translational thrust,
//! hold the attitude it found on engaging — or, selectable, a velocity-nulling variant that
//! also brakes the translation. Both are a saturated PD law, so the command is bounded and
//! finite for any input; an unusable estimate gives zero thrust.

use crate::attitude::{attitude_error, quat_from_icd};
use crate::vehicle::{F_MAX_N, INERTIA_KGM2, MASS_KG, TAU_MAX_NM};
use fsw::icd::{ActuatorCommand, NavEstimate};
use nalgebra::{UnitQuaternion, Vector3};

/// Which failsafe law runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SafeMode {
    /// The paper's π_safe: zero translational thrust, hold orientation.
    #[default]
    StationKeeping,
    /// Hold orientation and null the velocity relative to the goal.
    VelocityNulling,
}

impl SafeMode {
    /// Every law, in the order the CLI lists them.
    pub const ALL: [SafeMode; 2] = [SafeMode::StationKeeping, SafeMode::VelocityNulling];

    /// The law's name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            SafeMode::StationKeeping => "station-keeping",
            SafeMode::VelocityNulling => "velocity-nulling",
        }
    }
}

/// Gains of π_safe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeConfig {
    /// The law.
    pub mode: SafeMode,
    /// Attitude loop natural frequency, rad/s.
    pub att_omega_n: f64,
    /// Attitude loop damping ratio.
    pub att_zeta: f64,
    /// Velocity-nulling time constant inverse, 1/s.
    pub vel_gain: f64,
}

impl Default for SafeConfig {
    fn default() -> Self {
        SafeConfig {
            mode: SafeMode::StationKeeping,
            // ω_n 0.25 rad/s keeps a 0.5 rad error's torque (J ω_n² φ = 0.25 N·m) unsaturated.
            att_omega_n: 0.25,
            att_zeta: 0.9,
            vel_gain: 0.5,
        }
    }
}

/// π_safe with its held attitude.
#[derive(Debug, Clone, PartialEq)]
pub struct PiSafe {
    cfg: SafeConfig,
    hold: Option<UnitQuaternion<f64>>,
}

impl PiSafe {
    /// π_safe with no attitude held yet: the first usable estimate sets it.
    pub fn new(cfg: SafeConfig) -> Self {
        PiSafe { cfg, hold: None }
    }

    /// Releases the held attitude (call when leaving SafeHold).
    pub fn reset(&mut self) {
        self.hold = None;
    }

    /// The attitude being held, if any.
    pub fn hold_attitude(&self) -> Option<UnitQuaternion<f64>> {
        self.hold
    }

    /// Selects the law.
    pub fn set_mode(&mut self, mode: SafeMode) {
        self.cfg.mode = mode;
    }

    /// The command for this cycle. Always finite and within ±1.
    pub fn step(&mut self, nav: &NavEstimate) -> ActuatorCommand {
        let Some(q) = quat_from_icd(&nav.att_q_ib) else {
            return ActuatorCommand::ZERO;
        };
        let omega = Vector3::from(nav.omega_body_radps.map(f64::from));
        if !omega.iter().all(|w| w.is_finite()) {
            return ActuatorCommand::ZERO;
        }
        let q_ref = *self.hold.get_or_insert(q);
        let phi = attitude_error(&q, &q_ref);
        let wn = self.cfg.att_omega_n;
        let kp = INERTIA_KGM2 * wn * wn;
        let kd = 2.0 * self.cfg.att_zeta * wn * INERTIA_KGM2;
        // φ̇ = ω, so τ = −Kp φ − Kd ω drives φ to zero.
        let tau = (phi * -kp - omega * kd) / TAU_MAX_NM;
        let mut force = Vector3::zeros();
        if self.cfg.mode == SafeMode::VelocityNulling && nav.valid {
            let v = Vector3::from(nav.vel_body_mps.map(f64::from));
            if v.iter().all(|x| x.is_finite()) {
                force = v * (-self.cfg.vel_gain * MASS_KG / F_MAX_N);
            }
        }
        let a = [force.x, force.y, force.z, tau.x, tau.y, tau.z];
        // Finite by construction (finite inputs, finite gains), clamped to the limits.
        ActuatorCommand::from_array(a.map(|x| {
            if x.is_finite() {
                x.clamp(-1.0, 1.0) as f32
            } else {
                0.0
            }
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::allocation::{allocate, Saturation};
    use crate::sim::RigidBodyPlant;
    use proptest::prelude::*;

    fn nav_of(p: &RigidBodyPlant) -> NavEstimate {
        let q = p.q_ib.quaternion();
        NavEstimate {
            att_q_ib: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            omega_body_radps: p.omega_b.map(|x| x as f32).into(),
            vel_body_mps: (p.q_ib * p.vel_i).map(|x| x as f32).into(),
            valid: true,
            ..NavEstimate::default()
        }
    }

    #[test]
    fn gnc_020_station_keeping_zero_thrust_and_attitude_error_decays() {
        let q_hold = UnitQuaternion::from_euler_angles(0.2, -0.1, 0.4);
        let mut safe = PiSafe::new(SafeConfig::default());
        let mut plant = RigidBodyPlant::new(Vector3::zeros(), q_hold);
        plant.vel_i = Vector3::new(0.3, -0.1, 0.05);
        // Engage: capture the hold attitude, then get knocked off it with a tumble.
        safe.step(&nav_of(&plant));
        plant.q_ib = UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.25, 0.2)) * q_hold;
        plant.omega_b = Vector3::new(0.05, 0.03, -0.04);
        let err0 = attitude_error(&plant.q_ib, &q_hold).norm();
        let mut errs = vec![];
        for _ in 0..1200 {
            let cmd = safe.step(&nav_of(&plant));
            assert_eq!(cmd.force, [0.0; 3], "station keeping never thrusts");
            let (w, _) = allocate(&cmd, Saturation::PerAxis);
            plant.step(&w, Vector3::zeros(), 0.05);
            errs.push(attitude_error(&plant.q_ib, &q_hold).norm());
        }
        // 60 s at ω_n 0.25: the error is down by orders of magnitude, and it has decayed
        // steadily (each 10 s window's peak below the previous one's).
        let peaks: Vec<f64> = errs
            .chunks(200)
            .map(|c| c.iter().cloned().fold(0.0, f64::max))
            .collect();
        assert!(
            errs[errs.len() - 1] < 1e-3 * err0,
            "final {} from {}",
            errs[errs.len() - 1],
            err0
        );
        for w in peaks.windows(2) {
            assert!(w[1] < w[0], "{peaks:?}");
        }
        assert!(plant.omega_b.norm() < 1e-3);
    }

    #[test]
    fn gnc_021_velocity_nulling_brakes() {
        let mut safe = PiSafe::new(SafeConfig {
            mode: SafeMode::VelocityNulling,
            ..SafeConfig::default()
        });
        let mut plant = RigidBodyPlant::new(Vector3::zeros(), UnitQuaternion::identity());
        plant.vel_i = Vector3::new(1.5, -0.8, 0.4);
        for _ in 0..1200 {
            let cmd = safe.step(&nav_of(&plant));
            let (w, _) = allocate(&cmd, Saturation::PerAxis);
            plant.step(&w, Vector3::zeros(), 0.05);
        }
        assert!(plant.vel_i.norm() < 1e-3, "{}", plant.vel_i.norm());
    }

    proptest! {
        /// GNC-022: bounded and finite for any estimate, including NaN and infinities.
        #[test]
        fn gnc_022_pi_safe_bounded_for_any_input(
            q in proptest::array::uniform4(proptest::num::f32::ANY),
            w in proptest::array::uniform3(proptest::num::f32::ANY),
            v in proptest::array::uniform3(proptest::num::f32::ANY),
            q2 in proptest::array::uniform4(-1.0f32..1.0),
            valid in any::<bool>(), nulling in any::<bool>()) {
            let mode = if nulling { SafeMode::VelocityNulling } else { SafeMode::StationKeeping };
            let mut safe = PiSafe::new(SafeConfig { mode, ..SafeConfig::default() });
            for quat in [q, q2] {
                let nav = NavEstimate { att_q_ib: quat, omega_body_radps: w, vel_body_mps: v,
                                        valid, ..NavEstimate::default() };
                let a = safe.step(&nav).to_array();
                prop_assert!(a.iter().all(|x| x.is_finite() && x.abs() <= 1.0));
                if mode == SafeMode::StationKeeping { prop_assert_eq!(&a[..3], &[0.0; 3]); }
            }
        }
    }
}
