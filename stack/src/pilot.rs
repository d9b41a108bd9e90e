//! A learned π_θ from `aeronav-models` flying: the weights are loaded once per flight, then each
//! cycle the LiDAR grid, RGB-D frame, IMU, navigation estimate and dosimeter go through the
//! runtime's `perceive` (perception group) and `act` (GNC group) (the on-policy agents' `InferenceRuntime` or, asked for, the ViT agents'
//! allocation-free `FixedRuntime`; `SacRuntime` for SAC-CNN), converted by [`crate::bridge`]
//! exactly as in training.

use std::path::Path;

use fsw::icd::{ActuatorCommand, AnomalyScores, NavEstimate};
use models::encoder::EncoderNet;
use models::{FixedRuntime, InferenceRuntime, ModelError, SacRuntime};

use crate::bridge::{fill_bulk, model_observation};
use crate::config::{Precision, SensorPreset};
use crate::frame::SensorInput;
use crate::method::{Method, MethodError};
use crate::scrub::{FlightTensors, Memory};

/// The runtime a method's weights file loads into.
#[derive(Debug)]
enum Runtime {
    /// Encoder + actor + critic (+ VAE): TA-PPO, its ablations, PPO-CNN.
    Agent(Box<InferenceRuntime>),
    /// The same agent on buffers fixed at init (the ViT agents; `models::fixed_memory`).
    Fixed(Box<FixedRuntime>),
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
                "the weights were trained on {} sensor preset ({} LiDAR and {} camera values), the stack is configured for {} sensor preset ({lidar_len} and {camera_len}); pick the matching --sensors",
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

    /// This pilot flown by the fixed-memory runtime (`PilotRuntime::FixedMemory`), its encoder
    /// at `precision`: its weights copied once into buffers sized at init, after which a
    /// decision allocates nothing. Only the ViT agents have that runtime: the CNN agents and
    /// SAC-CNN come back as they are ([`Self::is_fixed_memory`] says which).
    pub fn into_fixed_memory(
        self,
        method: Method,
        precision: Precision,
    ) -> Result<Self, MethodError> {
        let runtime = match self.runtime {
            Runtime::Agent(r) if matches!(r.agent().encoder.net(), EncoderNet::Vit(_)) => {
                let mut fixed =
                    FixedRuntime::with_precision(r.agent(), precision).map_err(|e| {
                        MethodError::LoadFailed {
                            method: method.name(),
                            path: "(fixed-memory inference)".into(),
                            reason: e.to_string(),
                        }
                    })?;
                fixed.set_channel_scores(r.channel_scores());
                Runtime::Fixed(Box::new(fixed))
            }
            other => other,
        };
        Ok(LearnedPilot { runtime, ..self })
    }

    /// A pilot over the same weights with this one's recurrent state and buffers (the shadow
    /// of a flight: it decides exactly as this one would from here on).
    pub fn fork(&self) -> Self {
        LearnedPilot {
            runtime: match &self.runtime {
                Runtime::Agent(r) => Runtime::Agent(Box::new(r.fork())),
                Runtime::Fixed(r) => Runtime::Fixed(Box::new(r.fork())),
                Runtime::Sac(r) => Runtime::Sac(Box::new(r.fork())),
            },
            lidar: self.lidar.clone(),
            camera: self.camera.clone(),
        }
    }

    /// The memory a decision reads: what the weight scrubber digests and an upset hits.
    pub fn memory(&mut self) -> Memory<'_> {
        match &mut self.runtime {
            Runtime::Agent(r) => Memory::Store(r.agent().store(), FlightTensors::All),
            Runtime::Fixed(r) => Memory::Fixed(r),
            // SacRuntime::decide runs the encoder and the actor's mean only.
            Runtime::Sac(r) => Memory::Store(
                r.networks().store(),
                FlightTensors::Prefixed(&["cnn.", "sac.actor."]),
            ),
        }
    }

    /// Whether decisions run in fixed memory (`models::fixed_memory`).
    pub fn is_fixed_memory(&self) -> bool {
        matches!(self.runtime, Runtime::Fixed(_))
    }

    /// Whether the agent carries a VAE fault detector.
    pub fn has_detector(&self) -> bool {
        match &self.runtime {
            Runtime::Agent(r) => r.agent().vae.is_some(),
            Runtime::Fixed(r) => r.has_detector(),
            Runtime::Sac(_) => false,
        }
    }

    /// Whether decisions score each channel with its VAE (see
    /// [`InferenceRuntime::set_channel_scores`]; SAC has no detector).
    pub fn set_channel_scores(&mut self, on: bool) {
        match &mut self.runtime {
            Runtime::Agent(r) => r.set_channel_scores(on),
            Runtime::Fixed(r) => r.set_channel_scores(on),
            Runtime::Sac(_) => {}
        }
    }

    /// The perception half of a decision (the perception group's): the frame converted exactly
    /// as in training, then the tokenizers, the encoder and the detector, whose scores it returns
    /// (`None` without a detector); z_perct is held for [`Self::act`].
    pub fn perceive(
        &mut self,
        obs: &SensorInput,
        nav: &NavEstimate,
    ) -> Result<Option<AnomalyScores>, ModelError> {
        if !fill_bulk(obs, &mut self.lidar, &mut self.camera) {
            return Err(ModelError::Input {
                name: "sensor frame",
                reason: "its LiDAR grid or camera image does not fit the network".into(),
            });
        }
        let o = model_observation(obs, nav, &self.lidar, &self.camera);
        match &mut self.runtime {
            Runtime::Agent(r) => r.perceive(&o),
            Runtime::Fixed(r) => r.perceive(&o),
            // SAC has no detector.
            Runtime::Sac(r) => r.perceive(&o).map(|()| None),
        }
    }

    /// The policy half (the GNC group's): π_θ's action on what [`Self::perceive`] held.
    pub fn act(&mut self) -> Result<ActuatorCommand, ModelError> {
        match &mut self.runtime {
            Runtime::Agent(r) => r.act().map(|(action, _value)| action),
            Runtime::Fixed(r) => r.act().map(|(action, _value)| action),
            Runtime::Sac(r) => r.act(),
        }
    }
}
