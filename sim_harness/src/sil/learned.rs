//! A learned π_θ from `aeronav-models` flying in the SIL: the weights are loaded once per
//! episode, then each cycle the plant's LiDAR grid, RGB-D frame, IMU, navigation estimate and
//! dosimeter go through the runtime's `decide` (the on-policy agents' `InferenceRuntime`, or
//! `SacRuntime` for SAC-CNN), converted by [`super::obs_bridge`] exactly as in training.

use std::path::Path;

use fsw::icd::NavEstimate;
use models::{Decision, InferenceRuntime, SacRuntime};

use super::method::{Method, MethodError};
use super::obs_bridge::{fill_bulk, model_observation};
use crate::config::EnvConfig;
use crate::env::Observation;

/// The runtime a method's weights file loads into.
#[derive(Debug)]
enum Runtime {
    /// Encoder + actor + critic (+ VAE): TA-PPO, its ablations, PPO-CNN.
    Agent(Box<InferenceRuntime>),
    /// The SAC-CNN actor.
    Sac(Box<SacRuntime>),
}

/// A loaded policy and its input buffers (reused every cycle).
#[derive(Debug)]
pub struct LearnedPilot {
    runtime: Runtime,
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
        let (runtime, want) = if method == Method::SacCnn {
            let r = SacRuntime::load(path).map_err(|e| fail(e.to_string()))?;
            let want = (r.lidar_len(), r.camera_len());
            (Runtime::Sac(Box::new(r)), want)
        } else {
            let r = InferenceRuntime::load(path).map_err(|e| fail(e.to_string()))?;
            let want = (r.lidar_len(), r.camera_len());
            (Runtime::Agent(Box::new(r)), want)
        };
        let lidar_len: usize = fsw::icd::LIDAR_GRID_DIMS.iter().product();
        let cam = &env.sensors.camera;
        let camera_len = cam.width * cam.height * 4;
        if want != (lidar_len, camera_len) {
            return Err(fail(format!(
                "weights expect {} LiDAR and {} camera values, the plant's sensors give {lidar_len} and {camera_len} (pick the matching --preset)",
                want.0, want.1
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
        match &self.runtime {
            Runtime::Agent(r) => r.agent().vae.is_some(),
            Runtime::Sac(_) => false,
        }
    }

    /// One decision (action and, for an agent with a VAE, the anomaly scores); `None` if the
    /// runtime refused the input or failed (the core then sees `InferenceStatus::Unavailable`).
    pub fn decide(&mut self, obs: &Observation, nav: &NavEstimate) -> Option<Decision> {
        if !fill_bulk(obs, &mut self.lidar, &mut self.camera) {
            return None;
        }
        let o = model_observation(obs, nav, &self.lidar, &self.camera);
        match &mut self.runtime {
            Runtime::Agent(r) => r.decide(&o).ok(),
            // SAC has no critic value in flight and no detector.
            Runtime::Sac(r) => r.decide(&o).ok().map(|action| Decision {
                action,
                value: 0.0,
                scores: None,
            }),
        }
    }
}
