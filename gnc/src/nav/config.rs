//! Tuning of the navigation filter: sensor noise, gates, initial uncertainty.

use thiserror::Error;

/// Why a filter could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum NavError {
    /// A configuration value is non-finite, negative, or zero where it must be positive.
    #[error("invalid navigation config: {0}")]
    InvalidConfig(&'static str),
    /// The attitude or position prior is not finite (or the quaternion is not unit).
    #[error("invalid navigation prior: {0}")]
    InvalidPrior(&'static str),
}

/// The known inertial direction the IMU's reference vector measures (`ImuSample::mag_ref_body`
/// is this vector rotated into `B`): (1, 2, 3)/√14, off every axis (ours). It is the value the
/// plant in `sim_harness::sensors::imu` uses; the two must stay equal.
pub const MAG_REF_INERTIAL: [f64; 3] = [
    0.267_261_241_912_424_4,
    0.534_522_483_824_848_8,
    0.801_783_725_737_273_2,
];

/// Noise models, gates and initial uncertainty. Defaults follow SPEC §3–4; where the SPEC is
/// silent the value is ours and says so.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavConfig {
    /// Gyro white noise per sample, rad/s (SPEC §3 randomization "gyro noise N(0, 0.03)", read
    /// as rad/s, the pessimistic unit).
    pub gyro_noise_radps: f64,
    /// Gyro bias random walk, rad/s per √s (ours; lets the filter absorb bias jumps).
    pub gyro_bias_walk: f64,
    /// Accelerometer white noise per sample, m/s² (ours).
    pub accel_noise_mps2: f64,
    /// Unmeasured relative acceleration (the workspace perturbation, SPEC §3 ±5e-4 m/s²), 1σ.
    pub perturb_accel_mps2: f64,
    /// Reference-vector noise per component (ours).
    pub mag_noise: f64,
    /// Inertial direction of the reference vector.
    pub mag_ref_inertial: [f64; 3],
    /// Beacon range noise, constant part, m (SPEC §4: 0.1 m).
    pub range_sigma_m: f64,
    /// Beacon range noise, part proportional to range (SPEC §4: 1%).
    pub range_sigma_frac: f64,
    /// Beacon bearing noise (azimuth and elevation), rad (SPEC §4: 0.5°).
    pub bearing_sigma_rad: f64,
    /// Innovation gate of the beacon, standard deviations (PX4 EKF2 style).
    pub beacon_gate: f64,
    /// Innovation gate of the reference vector, standard deviations.
    pub mag_gate: f64,
    /// Consecutive gate rejections of the beacon after which position is reset to the fix.
    pub beacon_reset_after: u32,
    /// Initial attitude uncertainty, rad (1σ per axis).
    pub init_att_sigma_rad: f64,
    /// Initial velocity uncertainty, m/s (the task starts at rest).
    pub init_vel_sigma_mps: f64,
    /// Initial gyro-bias uncertainty, rad/s (covers the fault space's 0.5 °/s).
    pub init_bias_sigma_radps: f64,
    /// Process noise multiplier while the IMU is out (blackout or rejected sample).
    pub blackout_noise_scale: f64,
    /// Largest 1σ position uncertainty for which the estimate is flagged valid, m.
    pub max_valid_pos_sigma_m: f64,
    /// Largest 1σ attitude uncertainty for which the estimate is flagged valid, rad.
    pub max_valid_att_sigma_rad: f64,
}

impl Default for NavConfig {
    fn default() -> Self {
        NavConfig {
            gyro_noise_radps: 0.03,
            gyro_bias_walk: 1e-4,
            accel_noise_mps2: 0.01,
            perturb_accel_mps2: 5e-4,
            mag_noise: 0.01,
            mag_ref_inertial: MAG_REF_INERTIAL,
            range_sigma_m: 0.1,
            range_sigma_frac: 0.01,
            bearing_sigma_rad: 0.5_f64.to_radians(),
            beacon_gate: 5.0,
            mag_gate: 5.0,
            beacon_reset_after: 5,
            init_att_sigma_rad: 0.05,
            init_vel_sigma_mps: 0.05,
            init_bias_sigma_radps: 0.01,
            blackout_noise_scale: 10.0,
            max_valid_pos_sigma_m: 25.0,
            max_valid_att_sigma_rad: 0.2,
        }
    }
}

impl NavConfig {
    /// Checks every value: noise and initial sigmas positive and finite, gates positive, the
    /// reference direction of unit length.
    pub fn validate(&self) -> Result<(), NavError> {
        let positive = [
            (self.gyro_noise_radps, "gyro_noise_radps"),
            (self.gyro_bias_walk, "gyro_bias_walk"),
            (self.accel_noise_mps2, "accel_noise_mps2"),
            (self.mag_noise, "mag_noise"),
            (self.range_sigma_m, "range_sigma_m"),
            (self.bearing_sigma_rad, "bearing_sigma_rad"),
            (self.beacon_gate, "beacon_gate"),
            (self.mag_gate, "mag_gate"),
            (self.init_att_sigma_rad, "init_att_sigma_rad"),
            (self.init_vel_sigma_mps, "init_vel_sigma_mps"),
            (self.init_bias_sigma_radps, "init_bias_sigma_radps"),
            (self.blackout_noise_scale, "blackout_noise_scale"),
            (self.max_valid_pos_sigma_m, "max_valid_pos_sigma_m"),
            (self.max_valid_att_sigma_rad, "max_valid_att_sigma_rad"),
        ];
        for (v, name) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(NavError::InvalidConfig(name));
            }
        }
        let non_negative = [
            (self.perturb_accel_mps2, "perturb_accel_mps2"),
            (self.range_sigma_frac, "range_sigma_frac"),
        ];
        for (v, name) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(NavError::InvalidConfig(name));
            }
        }
        let m = self.mag_ref_inertial;
        let n = libm::sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]);
        if !n.is_finite() || (n - 1.0).abs() > 1e-6 {
            return Err(NavError::InvalidConfig("mag_ref_inertial"));
        }
        if self.beacon_reset_after == 0 {
            return Err(NavError::InvalidConfig("beacon_reset_after"));
        }
        Ok(())
    }
}
