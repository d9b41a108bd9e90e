//! A learned π_θ from `aeronav-models` flying in the SIL: the weights are loaded once per
//! episode, then each cycle the plant's LiDAR grid, RGB-D frame, IMU, navigation estimate and
//! dosimeter go through `InferenceRuntime::decide`.

use std::path::Path;

use fsw::icd::{ActuatorCommand, NavEstimate};
use models::InferenceRuntime;

use super::method::{Method, MethodError};
use super::obs_bridge::{fill_bulk, model_observation};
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

    /// One decision; `None` if the runtime refused the input or failed (the core then sees
    /// `InferenceStatus::Unavailable`).
    pub fn decide(&mut self, obs: &Observation, nav: &NavEstimate) -> Option<ActuatorCommand> {
        if !fill_bulk(obs, &mut self.lidar, &mut self.camera) {
            return None;
        }
        let o = model_observation(obs, nav, &self.lidar, &self.camera);
        self.runtime.decide(&o).ok().map(|d| d.action)
    }
}
