//! Classical frame monitors: one score per channel from the sensor data itself, beside the
//! learned detector (ours; what flight software runs anyway).
//!
//! | channel | monitor | what it flags |
//! |---|---|---|
//! | LiDAR | [`lidar::LidarMonitor`]: missing or stale sweep; median of a ray's range second difference over three sweeps, m | blackout, range noise |
//! | RGB-D | [`camera::CameraMonitor`]: missing or stale frame; clipped mean of the luminance second difference | blackout, pixel noise |
//! | IMU | [`gyro::GyroMonitor`]: missing sample; gyro–reference-vector residual slope, σ | blackout, gyro bias jump |
//! | radiation | [`dose::DoseMonitor`]: log dose rate over its baseline, noise units | a dose spike |
//!
//! Each score is in its own unit; its threshold τ comes from the calibration file
//! (`aeronav calibrate --method ta-ppo-fused`), so the latch compares each channel with its own
//! τ. Every monitor holds fixed-size state and allocates nothing per cycle.

pub mod camera;
pub mod dose;
pub mod gyro;
pub mod level;
pub mod lidar;

use fsw::icd::{Channel, NavEstimate, NUM_CHANNELS};

use crate::frame::SensorInput;

/// Score of a channel whose data did not arrive: above any calibrated τ of any monitor.
pub const MISSING_SCORE: f32 = 1.0e3;
/// A LiDAR sweep or camera frame older than this at the cycle's frame time is missing: the
/// sensor stopped delivering while its last payload is still held (both run at ≥ 10 Hz).
pub const STALE_AFTER_US: u64 = 500_000;

/// The four monitors of one vehicle.
#[derive(Debug, Clone)]
pub struct FrameMonitors {
    lidar: lidar::LidarMonitor,
    camera: camera::CameraMonitor,
    gyro: gyro::GyroMonitor,
    dose: dose::DoseMonitor,
}

impl FrameMonitors {
    /// Monitors for cycles `dt_s` apart.
    pub fn new(dt_s: f32) -> Self {
        FrameMonitors {
            lidar: lidar::LidarMonitor::default(),
            camera: camera::CameraMonitor::default(),
            gyro: gyro::GyroMonitor::new(dt_s),
            dose: dose::DoseMonitor::default(),
        }
    }

    /// Each channel's score this cycle, by [`Channel::index`].
    pub fn score(&mut self, obs: &SensorInput, nav: &NavEstimate) -> [f32; NUM_CHANNELS] {
        let now = obs.frame.stamp_us;
        let stale = |stamp_us: u64| now.saturating_sub(stamp_us) > STALE_AFTER_US;
        let mut s = [0.0f32; NUM_CHANNELS];
        s[Channel::Lidar.index()] = self.lidar.score(&obs.lidar, obs.lidar_fresh);
        s[Channel::Rgbd.index()] = self.camera.score(&obs.camera, obs.camera_fresh);
        if stale(obs.lidar.stamp_us) {
            s[Channel::Lidar.index()] = MISSING_SCORE;
        }
        if stale(obs.camera.stamp_us) {
            s[Channel::Rgbd.index()] = MISSING_SCORE;
        }
        s[Channel::Imu.index()] = self.gyro.score(&obs.frame.imu, nav);
        s[Channel::Radiation.index()] = self.dose.score(&obs.frame.radiation);
        s
    }
}
