//! Nine-axis IMU: gyro (white noise + a bias state), accelerometer, and a magnetometer-like unit
//! reference vector of a known inertial direction (SPEC §4).

use rapier3d::math::{Rotation, Vector};

use fsw::icd::ImuSample;

use crate::rng::SimRng;

/// The inertial reference direction the "magnetometer" measures (unit, `I`; ours). The navigation
/// filter may rely on it: it is a property of the scenario, not a random draw.
pub const MAG_REF_INERTIAL: [f32; 3] = [0.267_261_24, 0.534_522_5, 0.801_783_7];
/// Accelerometer white-noise σ, m/s² (ours).
pub const ACCEL_NOISE_MPS2: f32 = 1e-3;
/// Reference-vector noise σ per axis before renormalizing (ours).
pub const MAG_NOISE: f32 = 5e-3;
/// Turn-on gyro bias σ per axis, rad/s (0.01 °/s, ours).
pub const GYRO_TURN_ON_BIAS_RADPS: f32 = 1.745e-4;
/// Gyro bias random walk σ per step, rad/s (ours).
pub const GYRO_BIAS_WALK_RADPS: f32 = 2e-6;

/// The IMU's state: its bias, which persists across steps, and its noise stream.
#[derive(Clone)]
pub struct Imu {
    bias_radps: [f32; 3],
    gyro_sigma_radps: f32,
    walk: bool,
    rng: SimRng,
}

impl Imu {
    /// An IMU with gyro noise σ (rad/s); `randomize` draws a turn-on bias and enables the walk.
    pub fn new(gyro_sigma_radps: f32, randomize: bool, mut rng: SimRng) -> Self {
        let mut bias_radps = [0.0; 3];
        if randomize {
            for b in bias_radps.iter_mut() {
                *b = rng.gauss(GYRO_TURN_ON_BIAS_RADPS as f64) as f32;
            }
        }
        Imu {
            bias_radps,
            gyro_sigma_radps,
            walk: randomize,
            rng,
        }
    }

    /// The current gyro bias, rad/s.
    pub fn bias_radps(&self) -> [f32; 3] {
        self.bias_radps
    }

    /// Adds a bias jump (the bias fault), rad/s; it persists.
    pub fn add_bias(&mut self, jump_radps: [f32; 3]) {
        for (b, j) in self.bias_radps.iter_mut().zip(jump_radps) {
            *b += j;
        }
    }

    /// One sample: body rate (rad/s, `B`), mean inertial acceleration (m/s², `I`) and attitude
    /// `q_ib` (I → B).
    pub fn sample(
        &mut self,
        omega_body: [f32; 3],
        accel_inertial: [f32; 3],
        q_ib: Rotation,
    ) -> ImuSample {
        if self.walk {
            for b in self.bias_radps.iter_mut() {
                *b += self.rng.gauss(GYRO_BIAS_WALK_RADPS as f64) as f32;
            }
        }
        let mut gyro = [0.0; 3];
        for k in 0..3 {
            gyro[k] = omega_body[k]
                + self.bias_radps[k]
                + self.rng.gauss(self.gyro_sigma_radps as f64) as f32;
        }
        let a_b = q_ib * Vector::new(accel_inertial[0], accel_inertial[1], accel_inertial[2]);
        let mut accel = [a_b.x, a_b.y, a_b.z];
        for a in accel.iter_mut() {
            *a += self.rng.gauss(ACCEL_NOISE_MPS2 as f64) as f32;
        }
        let m = q_ib
            * Vector::new(
                MAG_REF_INERTIAL[0],
                MAG_REF_INERTIAL[1],
                MAG_REF_INERTIAL[2],
            );
        let mut mv = [m.x, m.y, m.z];
        for c in mv.iter_mut() {
            *c += self.rng.gauss(MAG_NOISE as f64) as f32;
        }
        let n = (mv[0] * mv[0] + mv[1] * mv[1] + mv[2] * mv[2]).sqrt();
        if n > 0.0 {
            for c in mv.iter_mut() {
                *c /= n;
            }
        }
        ImuSample {
            gyro_radps: gyro,
            accel_mps2: accel,
            mag_ref_body: mv,
            valid: true,
        }
    }
}
