//! Host-side observation and the fixed input vectors of the IMU and radiation tokens (SPEC §4).
//!
//! Scales bring each quantity to roughly unit range so one tokenizer weight init fits them all.

use candle_core::{Device, Tensor};
use fsw::icd::{ImuSample, NavEstimate, RadiationSample};

use crate::error::{ModelError, Result};
use crate::tokenizers::PerceptionInput;

/// IMU token input: gyro 3, accel 3, mag 3, goal position 3, velocity 3, attitude 4, IMU valid,
/// navigation valid, goal position and velocity at near-field resolution 3 + 3.
pub const IMU_FEATURES: usize = 27;
/// Radiation token input: log dose rate, valid flag.
pub const RADIATION_FEATURES: usize = 2;

/// Goal position scale: the task starts 90–110 m from the goal (SPEC §4).
const GOAL_POS_SCALE_M: f32 = 100.0;
/// Near-field goal scale: the goal position also enters as `g / (|g| + 3 m)`, a direction
/// whose length saturates far out and resolves the last metres (0.25 at 1 m, 0.14 at 0.5 m),
/// where `g / 100 m` is below 0.01. With the far-field scale alone a cloned policy's approach
/// gain came out ~4× too low (it parked 7–14 m short of the goal); with a 10 m near-field scale
/// it still hovered ~1 m out, outside the 0.5 m success radius.
const NEAR_GOAL_SCALE_M: f32 = 3.0;
/// Near-field velocity scale: `v / (|v| + 0.25 m/s)` resolves the slow final approach.
const NEAR_VEL_SCALE_MPS: f32 = 0.25;
/// Velocity scale: debris-field speeds stay below 2 m/s (SPEC §3).
const VEL_SCALE_MPS: f32 = 2.0;
/// Accelerometer scale: 10 N on 50 kg is 0.2 m/s².
const ACCEL_SCALE_MPS2: f32 = 0.2;

/// One decision's sensor data as the tokenizers consume it.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// LiDAR hit counts, x-major `[x][y][z]` over the grid of the config.
    pub lidar: &'a [f32],
    /// RGB-D frame, row-major `[row][col][channel]` at the config's camera resolution.
    pub camera: &'a [f32],
    /// Nine-axis IMU.
    pub imu: ImuSample,
    /// Navigation estimate relative to the goal.
    pub nav: NavEstimate,
    /// Dosimeter.
    pub radiation: RadiationSample,
}

fn finite_or_err(name: &'static str, v: &[f32]) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(ModelError::Input {
            name,
            reason: format!("non-finite value {} at index {i}", v[i]),
        }),
    }
}

/// Checks sizes and finiteness of an observation against the expected lengths.
pub fn validate_observation(
    obs: &Observation<'_>,
    lidar_len: usize,
    camera_len: usize,
) -> Result<()> {
    if obs.lidar.len() != lidar_len {
        return Err(ModelError::Input {
            name: "lidar",
            reason: format!("{} values, expected {lidar_len}", obs.lidar.len()),
        });
    }
    if obs.camera.len() != camera_len {
        return Err(ModelError::Input {
            name: "camera",
            reason: format!("{} values, expected {camera_len}", obs.camera.len()),
        });
    }
    finite_or_err("lidar", obs.lidar)?;
    finite_or_err("camera", obs.camera)?;
    finite_or_err("imu/nav", &imu_features(&obs.imu, &obs.nav))?;
    finite_or_err("radiation", &radiation_features(&obs.radiation))?;
    Ok(())
}

fn flag(b: bool) -> f32 {
    if b {
        1.0
    } else {
        0.0
    }
}

/// The IMU token's input: the nine-axis reading plus the navigation estimate. An invalid
/// sample contributes zeros (a blackout looks like a blackout, not like stale data).
pub fn imu_features(imu: &ImuSample, nav: &NavEstimate) -> [f32; IMU_FEATURES] {
    let mut f = [0.0; IMU_FEATURES];
    if imu.valid {
        f[0..3].copy_from_slice(&imu.gyro_radps);
        for i in 0..3 {
            f[3 + i] = imu.accel_mps2[i] / ACCEL_SCALE_MPS2;
        }
        f[6..9].copy_from_slice(&imu.mag_ref_body);
    }
    if nav.valid {
        for i in 0..3 {
            f[9 + i] = nav.goal_pos_body_m[i] / GOAL_POS_SCALE_M;
            f[12 + i] = nav.vel_body_mps[i] / VEL_SCALE_MPS;
        }
        f[15..19].copy_from_slice(&nav.att_q_ib);
        let g = nav.goal_pos_body_m;
        let v = nav.vel_body_mps;
        let range = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        let speed = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        for i in 0..3 {
            f[21 + i] = g[i] / (range + NEAR_GOAL_SCALE_M);
            f[24 + i] = v[i] / (speed + NEAR_VEL_SCALE_MPS);
        }
    }
    f[19] = flag(imu.valid);
    f[20] = flag(nav.valid);
    f
}

/// The radiation token's input: ln(1 + dose rate) (spikes span decades) and the valid flag.
pub fn radiation_features(r: &RadiationSample) -> [f32; RADIATION_FEATURES] {
    if r.valid {
        [r.dose_rate_ugy_s.max(0.0).ln_1p(), 1.0]
    } else {
        [0.0, 0.0]
    }
}

/// One observation as a batch of one: `lidar_dims` is `[1, X, Y, Z]`, `camera_dims`
/// `[1, H, W, C]`. The one place a flight decision (either runtime) and the detector calibration
/// turn sensor data into network input.
pub fn single_input(
    obs: &Observation<'_>,
    lidar_dims: &[usize; 4],
    camera_dims: &[usize; 4],
    dev: &Device,
) -> Result<PerceptionInput> {
    Ok(PerceptionInput {
        lidar: Tensor::from_slice(obs.lidar, lidar_dims.as_slice(), dev)?,
        camera: Tensor::from_slice(obs.camera, camera_dims.as_slice(), dev)?,
        imu: Tensor::from_slice(&imu_features(&obs.imu, &obs.nav), (1, IMU_FEATURES), dev)?,
        radiation: Tensor::from_slice(
            &radiation_features(&obs.radiation),
            (1, RADIATION_FEATURES),
            dev,
        )?,
    })
}
