//! A learned π_θ from `aeronav-models` flying in the SIL: the weights are loaded once per
//! episode, then each cycle the plant's LiDAR grid, RGB-D frame, IMU, navigation estimate and
//! dosimeter go through `InferenceRuntime::decide`.

use std::path::Path;

use fsw::icd::NavEstimate;
use models::features::Observation as ModelObservation;
use models::{Decision, InferenceRuntime};

use super::method::{Method, MethodError};
use crate::config::EnvConfig;
use crate::env::Observation;

/// A loaded policy and its input buffers (reused every cycle).
#[derive(Debug)]
pub struct LearnedPilot {
    runtime: InferenceRuntime,
    lidar: Vec<f32>,
    camera: Vec<f32>,
}

impl LearnedPilot {
    /// Loads `path` for `method` and checks that its input sizes match the plant's sensors.
    pub fn load(method: Method, path: &Path, env: &EnvConfig) -> Result<Self, MethodError> {
        let fail = |reason: String| MethodError::LoadFailed {
            method: method.name(),
            path: path.display().to_string(),
            reason,
        };
        let runtime = InferenceRuntime::load(path).map_err(|e| fail(e.to_string()))?;
        let lidar_len: usize = fsw::icd::LIDAR_GRID_DIMS.iter().product();
        let cam = &env.sensors.camera;
        let camera_len = cam.width * cam.height * 4;
        if runtime.lidar_len() != lidar_len || runtime.camera_len() != camera_len {
            return Err(fail(format!(
                "weights expect {} LiDAR and {} camera values, the plant's sensors give {lidar_len} and {camera_len} (pick the matching --preset)",
                runtime.lidar_len(),
                runtime.camera_len()
            )));
        }
        Ok(LearnedPilot {
            runtime,
            lidar: vec![0.0; lidar_len],
            camera: vec![0.0; camera_len],
        })
    }

    /// Whether the agent carries a VAE fault detector.
    pub fn has_detector(&self) -> bool {
        self.runtime.agent().vae.is_some()
    }

    /// One decision (action and, for an agent with a VAE, the anomaly scores); `None` if the
    /// runtime refused the input or failed (the core then sees `InferenceStatus::Unavailable`).
    pub fn decide(&mut self, obs: &Observation, nav: &NavEstimate) -> Option<Decision> {
        let grid = obs.lidar.grid.as_slice();
        if grid.len() != self.lidar.len() || obs.camera.pixels.len() * 4 != self.camera.len() {
            return None;
        }
        for (d, s) in self.lidar.iter_mut().zip(grid) {
            *d = f32::from(*s);
        }
        for (d, px) in self.camera.chunks_exact_mut(4).zip(&obs.camera.pixels) {
            d.copy_from_slice(px);
        }
        let o = ModelObservation {
            lidar: &self.lidar,
            camera: &self.camera,
            imu: obs.frame.imu,
            nav: *nav,
            radiation: obs.frame.radiation,
        };
        self.runtime.decide(&o).ok()
    }
}
