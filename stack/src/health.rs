//! The frame-health monitor: a deterministic score source for the fault latch while no trained
//! VAE detector exists (ours).
//!
//! Scores are in standard deviations of a unit calibration (μ = 0, σ = 1), so the flight core's
//! default latch (τ = 3.2) applies unchanged:
//! - a channel whose frame did not arrive (LiDAR sweep invalid, RGB-D frame invalid, IMU sample
//!   invalid) scores [`MISSING_SCORE`];
//! - the IMU channel otherwise carries the navigation filter's largest normalized innovation,
//!   `5·√ratio` (the test ratio is `ν² / (5² S)`), i.e. |ν| in σ of its predicted covariance, from
//!   the reference vector every cycle and the beacon on cycles with a fresh fix;
//! - the radiation channel is the log dose rate's excursion above its running baseline, in units of
//!   the dosimeter's 5% noise.
//!
//! `overall` is the largest of the LiDAR, RGB-D and IMU scores. Radiation is scored but left out of
//! `overall`: a natural spike is the environment, not a failed sensor. What it cannot see: LiDAR
//! range noise (a noisy sweep still arrives), which a learned detector is for.

use fsw::icd::{AnomalyScores, Channel, SensorFrame, NUM_CHANNELS};
use gnc::nav::NavOutput;

use crate::frame::SensorInput;
use crate::monitors::dose::DoseMonitor;

/// Score of a channel whose frame is missing, σ.
pub const MISSING_SCORE: f32 = 10.0;
/// Gate of the navigation filter's innovation tests, σ (gnc's default 5σ).
pub const NAV_GATE_SIGMA: f32 = 5.0;
/// Upper bound of any score, so the latch and the plots see finite numbers.
pub const SCORE_CAP: f32 = 50.0;

/// Running state of the monitor (the radiation baseline).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HealthMonitor {
    dose: DoseMonitor,
}

impl HealthMonitor {
    /// A monitor with no baseline yet.
    pub fn new() -> Self {
        HealthMonitor::default()
    }

    /// Scores one cycle.
    pub fn score(&mut self, obs: &SensorInput, nav: &NavOutput) -> AnomalyScores {
        let frame: &SensorFrame = &obs.frame;
        let mut channel = [0.0f32; NUM_CHANNELS];
        channel[Channel::Lidar.index()] = if obs.lidar.valid { 0.0 } else { MISSING_SCORE };
        channel[Channel::Rgbd.index()] = if frame.camera_valid {
            0.0
        } else {
            MISSING_SCORE
        };
        channel[Channel::Imu.index()] = if frame.imu.valid {
            let mut worst = nav.ratios.mag.iter().copied().fold(0.0f32, f32::max);
            if frame.beacon.fresh {
                worst = nav.ratios.beacon.iter().copied().fold(worst, f32::max);
            }
            normalized(worst)
        } else {
            MISSING_SCORE
        };
        channel[Channel::Radiation.index()] = self.radiation(frame);
        let overall = channel[..Channel::Radiation.index()]
            .iter()
            .copied()
            .fold(0.0f32, f32::max);
        AnomalyScores { overall, channel }
    }

    fn radiation(&mut self, frame: &SensorFrame) -> f32 {
        // The same excursion as the fused detector's dosimeter monitor, on this monitor's scale.
        let s = self.dose.score(&frame.radiation);
        if s >= crate::monitors::MISSING_SCORE {
            MISSING_SCORE
        } else {
            s
        }
    }
}

/// |ν| in σ from a PX4-form test ratio `ν² / (gate² S)`, capped; non-finite reads as the cap.
fn normalized(ratio: f32) -> f32 {
    if !ratio.is_finite() {
        return SCORE_CAP;
    }
    (NAV_GATE_SIGMA * ratio.max(0.0).sqrt()).min(SCORE_CAP)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sil_001_ratio_maps_to_sigma() {
        // Ratio 1 is the 5σ gate; (3.2/5)² is τ.
        assert!((normalized(1.0) - 5.0).abs() < 1e-6);
        assert!((normalized((3.2f32 / 5.0).powi(2)) - 3.2).abs() < 1e-5);
        assert_eq!(normalized(f32::NAN), SCORE_CAP);
        assert_eq!(normalized(1e9), SCORE_CAP);
    }
}
