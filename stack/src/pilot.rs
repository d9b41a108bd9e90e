//! A learned π_θ from `aeronav-models` flying: the weights are loaded once per flight, then each
//! cycle the LiDAR grid, RGB-D frame, IMU, navigation estimate and dosimeter go through the
//! runtime's `decide` (the on-policy agents' `InferenceRuntime`, or `SacRuntime` for SAC-CNN),
//! converted by [`crate::bridge`] exactly as in training.

use std::path::Path;

use fsw::icd::NavEstimate;
use models::{Decision, InferenceRuntime, SacRuntime};

use crate::bridge::{fill_bulk, model_observation};
use crate::config::SensorPreset;
use crate::frame::SensorInput;
use crate::method::{Method, MethodError};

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
    /// [`LearnedPilot::from_bytes`] of the file at `path` (no manifest check: the flight stack
    /// reads its files through `manifest::read_checked`).
    pub fn load(
        method: Method,
        path: &Path,
        camera_size: (usize, usize),
    ) -> Result<Self, MethodError> {
        let bytes = std::fs::read(path).map_err(|e| MethodError::LoadFailed {
            method: method.name(),
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_bytes(method, path, &bytes, camera_size)
    }

    /// Builds `method`'s pilot from the bytes of its weights file (`path` names it in errors) and
    /// checks that its input sizes match the sensors, whose camera is `camera_size` (W, H)
    /// pixels.
    pub fn from_bytes(
        method: Method,
        path: &Path,
        bytes: &[u8],
        camera_size: (usize, usize),
    ) -> Result<Self, MethodError> {
        let fail = |reason: String| MethodError::LoadFailed {
            method: method.name(),
            path: path.display().to_string(),
            reason,
        };
        let (runtime, want) = if method == Method::SacCnn {
            let r = SacRuntime::from_bytes(bytes).map_err(|e| fail(e.to_string()))?;
            let want = (r.lidar_len(), r.camera_len());
            (Runtime::Sac(Box::new(r)), want)
        } else {
            let r = InferenceRuntime::from_bytes(bytes).map_err(|e| fail(e.to_string()))?;
            let want = (r.lidar_len(), r.camera_len());
            (Runtime::Agent(Box::new(r)), want)
        };
        let lidar_len: usize = fsw::icd::LIDAR_GRID_DIMS.iter().product();
        let camera_len = camera_size.0 * camera_size.1 * 4;
        if want != (lidar_len, camera_len) {
            let preset = |values: usize| {
                SensorPreset::from_camera_len(values)
                    .map_or_else(|| "no known".to_string(), |p| format!("the `{}`", p.name()))
            };
            return Err(fail(format!(
                "the weights were trained on {} sensor preset ({} LiDAR and {} camera values), the stack is configured for {} sensor preset ({lidar_len} and {camera_len}); pick the matching --preset",
                preset(want.1),
                want.0,
                want.1,
                preset(camera_len),
            )));
        }
        Ok(LearnedPilot {
            runtime,
            lidar: vec![0.0; lidar_len],
            camera: vec![0.0; camera_len],
        })
    }

    /// A pilot over the same weights with this one's recurrent state and buffers (the shadow
    /// of a flight: it decides exactly as this one would from here on).
    pub fn fork(&self) -> Self {
        LearnedPilot {
            runtime: match &self.runtime {
                Runtime::Agent(r) => Runtime::Agent(Box::new(r.fork())),
                Runtime::Sac(r) => Runtime::Sac(Box::new(r.fork())),
            },
            lidar: self.lidar.clone(),
            camera: self.camera.clone(),
        }
    }

    /// Every tensor of the loaded network (the weight scrubber digests those of
    /// [`Self::flight_tensors`]).
    pub fn store(&self) -> &models::params::ParamStore {
        match &self.runtime {
            Runtime::Agent(r) => r.agent().store(),
            Runtime::Sac(r) => r.networks().store(),
        }
    }

    /// The tensors of [`Self::store`] a decision reads (what the weight scrubber digests).
    pub fn flight_tensors(&self) -> crate::scrub::FlightTensors {
        match &self.runtime {
            Runtime::Agent(_) => crate::scrub::FlightTensors::All,
            // SacRuntime::decide runs the encoder and the actor's mean only.
            Runtime::Sac(_) => crate::scrub::FlightTensors::Prefixed(&["cnn.", "sac.actor."]),
        }
    }

    /// Whether the agent carries a VAE fault detector.
    pub fn has_detector(&self) -> bool {
        match &self.runtime {
            Runtime::Agent(r) => r.agent().vae.is_some(),
            Runtime::Sac(_) => false,
        }
    }

    /// Whether decisions score each channel with its VAE (see
    /// [`InferenceRuntime::set_channel_scores`]; SAC has no detector).
    pub fn set_channel_scores(&mut self, on: bool) {
        if let Runtime::Agent(r) = &mut self.runtime {
            r.set_channel_scores(on);
        }
    }

    /// One decision (action and, for an agent with a VAE, the anomaly scores); `None` if the
    /// runtime refused the input or failed (the core then sees `InferenceStatus::Unavailable`).
    pub fn decide(&mut self, obs: &SensorInput, nav: &NavEstimate) -> Option<Decision> {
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
