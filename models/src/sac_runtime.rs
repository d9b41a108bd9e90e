//! The SAC-CNN flight-loop runtime: a `sac` weights file loaded once, then one call per decision
//! (observation → CNN z → deterministic action tanh(μ)). Shaped like [`crate::InferenceRuntime`]
//! so the SIL's learned pilot can hold either. Parameters are plain tensors (no autograd graph)
//! and nothing is cached across calls, so the live heap stays flat.

use std::path::Path;
use std::sync::Arc;

use candle_core::Tensor;
use fsw::icd::{ActuatorCommand, ACTION_DIM};

use crate::error::{ModelError, Result};
use crate::features::{
    single_input, validate_observation, Observation, IMU_FEATURES, RADIATION_FEATURES,
};
use crate::params::ParamMode;
use crate::sac::SacNetworks;
use crate::weights;

/// A loaded SAC-CNN actor ready to fly (stateless between decisions; [`SacRuntime::fork`]
/// shares the weights).
#[derive(Debug)]
pub struct SacRuntime {
    nets: Arc<SacNetworks>,
    lidar_dims: [usize; 4],
    camera_dims: [usize; 4],
    /// The encoder's features of the frame [`SacRuntime::perceive`] encoded, until
    /// [`SacRuntime::act`].
    perceived: Option<Tensor>,
}

impl SacRuntime {
    /// Wraps networks (weights already in place); they should be in [`ParamMode::Inference`].
    pub fn new(nets: SacNetworks) -> Result<Self> {
        let c = &nets.config().encoder;
        if c.imu_features != IMU_FEATURES || c.radiation_features != RADIATION_FEATURES {
            return Err(ModelError::Config(format!(
                "encoder expects IMU/radiation widths {}/{}, features are {IMU_FEATURES}/{RADIATION_FEATURES}",
                c.imu_features, c.radiation_features
            )));
        }
        if nets.config().action_dim != ACTION_DIM {
            return Err(ModelError::Config(format!(
                "actor has {} outputs, the ICD {ACTION_DIM}",
                nets.config().action_dim
            )));
        }
        let (g, [w, h]) = (c.lidar_grid, c.camera_res);
        Ok(SacRuntime {
            lidar_dims: [1, g[0], g[1], g[2]],
            camera_dims: [1, h, w, c.camera_channels],
            perceived: None,
            nets: Arc::new(nets),
        })
    }

    /// A runtime over the same weights (SAC's actor keeps no state between decisions).
    pub fn fork(&self) -> Self {
        SacRuntime {
            nets: Arc::clone(&self.nets),
            lidar_dims: self.lidar_dims,
            camera_dims: self.camera_dims,
            perceived: self.perceived.clone(),
        }
    }

    /// Loads a `sac` weights file (config from its metadata) once, at init. Any other kind of
    /// file is [`weights::WeightsError::WrongKind`].
    pub fn load(path: &Path) -> Result<Self> {
        Self::from_bytes(&weights::read(path)?)
    }

    /// [`SacRuntime::load`] from bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        Self::new(SacNetworks::from_bytes_with_mode(
            bytes,
            ParamMode::Inference,
        )?)
    }

    /// The networks.
    pub fn networks(&self) -> &SacNetworks {
        &self.nets
    }

    /// Values the LiDAR grid must hold.
    pub fn lidar_len(&self) -> usize {
        self.lidar_dims.iter().product()
    }

    /// Values the camera frame must hold.
    pub fn camera_len(&self) -> usize {
        self.camera_dims.iter().product()
    }

    /// Episode start. The SAC actor is feed-forward, so there is no state to clear; kept so the
    /// SIL drives both runtimes the same way.
    pub fn reset_episode(&mut self) -> Result<()> {
        Ok(())
    }

    /// One decision: [`Self::perceive`] then [`Self::act`].
    pub fn decide(&mut self, obs: &Observation<'_>) -> Result<ActuatorCommand> {
        self.perceive(obs)?;
        self.act()
    }

    /// The perception half: the CNN encoder's features of `obs`, held for [`Self::act`]. A
    /// failure holds nothing.
    pub fn perceive(&mut self, obs: &Observation<'_>) -> Result<()> {
        self.perceived = None;
        validate_observation(obs, self.lidar_len(), self.camera_len())?;
        let dev = self.nets.store().device().clone();
        let input = single_input(obs, &self.lidar_dims, &self.camera_dims, &dev)?;
        self.perceived = Some(self.nets.encoder.forward(&input)?);
        Ok(())
    }

    /// The policy half: the deterministic action tanh(μ(z)), in [−1, 1] by construction, of the
    /// features [`Self::perceive`] held.
    pub fn act(&mut self) -> Result<ActuatorCommand> {
        let z = self.perceived.take().ok_or(ModelError::NotPerceived)?;
        let a = self
            .nets
            .actor
            .mean_action(&z)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let Ok(a) = <[f32; ACTION_DIM]>::try_from(a.as_slice()) else {
            return Err(ModelError::Config(
                "actor output has the wrong width".into(),
            ));
        };
        if !a.iter().all(|v| v.is_finite()) {
            return Err(ModelError::Input {
                name: "decision",
                reason: "network produced a non-finite action".into(),
            });
        }
        Ok(ActuatorCommand::from_array(a))
    }
}
