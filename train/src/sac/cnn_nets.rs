//! SAC-CNN through the generic core: the compact observation the replay buffer keeps and its
//! decoding into the CNN encoder's input.
//!
//! Compact, because a 96×80 RGB-D frame in f32 is 123 KB: stored as u8 RGB and u16 depth in
//! millimetres (38 KB), the LiDAR grid's hit counts (small integers) as u8 (8 KB), and frames
//! shared by reference between consecutive steps (both sensors refresh every second step).

use std::sync::Arc;

use models::candle_core::Tensor;
use models::features::{IMU_FEATURES, RADIATION_FEATURES};
use models::params::ParamStore;
use models::sac::{SacNetworks, SquashedGaussianActor};
use models::tokenizers::PerceptionInput;

use super::nets::SacNets;
use crate::error::{Result, TrainError};

/// Width of the vector part of an observation: IMU + navigation, then radiation.
pub const VEC_FEATURES: usize = IMU_FEATURES + RADIATION_FEATURES;
/// Depth quantum, m (u16 millimetres reach 65.5 m, beyond the camera's 50 m).
pub const DEPTH_QUANTUM_M: f32 = 1e-3;

/// One RGB-D frame, quantized.
#[derive(Debug, Clone, PartialEq)]
pub struct CompactCamera {
    /// Row-major RGB, 0..=255 for [0, 1].
    pub rgb: Vec<u8>,
    /// Row-major depth, millimetres.
    pub depth_mm: Vec<u16>,
}

impl CompactCamera {
    /// Quantizes `[r, g, b, depth_m]` pixels.
    pub fn from_pixels(pixels: &[[f32; 4]]) -> Self {
        let mut rgb = Vec::with_capacity(3 * pixels.len());
        let mut depth_mm = Vec::with_capacity(pixels.len());
        for p in pixels {
            for c in &p[..3] {
                rgb.push((c.clamp(0.0, 1.0) * 255.0).round() as u8);
            }
            depth_mm.push((p[3].max(0.0) / DEPTH_QUANTUM_M).round().min(65_535.0) as u16);
        }
        CompactCamera { rgb, depth_mm }
    }

    /// Appends the frame as `[row][col][r, g, b, depth_m]` f32 values.
    pub fn decode_into(&self, out: &mut Vec<f32>) {
        for (rgb, d) in self.rgb.chunks_exact(3).zip(&self.depth_mm) {
            out.extend(rgb.iter().map(|&c| f32::from(c) / 255.0));
            out.push(f32::from(*d) * DEPTH_QUANTUM_M);
        }
    }
}

/// One stored plant observation.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantObs {
    /// LiDAR hit counts, x-major, saturated at 255.
    pub lidar: Arc<Vec<u8>>,
    /// The RGB-D frame.
    pub camera: Arc<CompactCamera>,
    /// `imu_features(imu, nav)` then `radiation_features(radiation)`.
    pub vector: [f32; VEC_FEATURES],
}

impl SacNets for SacNetworks {
    type Obs = PlantObs;
    type Batch = PerceptionInput;

    fn store(&self) -> &ParamStore {
        SacNetworks::store(self)
    }

    fn action_dim(&self) -> usize {
        self.config().action_dim
    }

    fn batch(&self, obs: &[&PlantObs]) -> Result<PerceptionInput> {
        let c = &self.config().encoder;
        let b = obs.len();
        let [gx, gy, gz] = c.lidar_grid;
        let [w, h] = c.camera_res;
        let (lidar_len, cam_len) = (gx * gy * gz, w * h);
        let mut lidar = Vec::with_capacity(b * lidar_len);
        let mut camera = Vec::with_capacity(b * cam_len * 4);
        let mut imu = Vec::with_capacity(b * IMU_FEATURES);
        let mut rad = Vec::with_capacity(b * RADIATION_FEATURES);
        for o in obs {
            if o.lidar.len() != lidar_len || o.camera.depth_mm.len() != cam_len {
                return Err(TrainError::Config(format!(
                    "observation holds {} LiDAR cells and {} pixels, the encoder reads {lidar_len} and {cam_len}",
                    o.lidar.len(),
                    o.camera.depth_mm.len()
                )));
            }
            lidar.extend(o.lidar.iter().map(|&v| f32::from(v)));
            o.camera.decode_into(&mut camera);
            imu.extend_from_slice(&o.vector[..IMU_FEATURES]);
            rad.extend_from_slice(&o.vector[IMU_FEATURES..]);
        }
        let dev = self.store().device();
        Ok(PerceptionInput {
            lidar: Tensor::from_vec(lidar, (b, gx, gy, gz), dev)?,
            camera: Tensor::from_vec(camera, (b, h, w, 4), dev)?,
            imu: Tensor::from_vec(imu, (b, IMU_FEATURES), dev)?,
            radiation: Tensor::from_vec(rad, (b, RADIATION_FEATURES), dev)?,
        })
    }

    fn encode(&self, b: &PerceptionInput) -> Result<Tensor> {
        Ok(self.encoder.forward(b)?)
    }

    fn encode_target(&self, b: &PerceptionInput) -> Result<Tensor> {
        Ok(self.encoder_target.forward(b)?)
    }

    fn actor(&self) -> &SquashedGaussianActor {
        &self.actor
    }

    fn q(&self, z: &Tensor, a: &Tensor) -> Result<(Tensor, Tensor)> {
        Ok((self.q1.forward(z, a)?, self.q2.forward(z, a)?))
    }

    fn q_target(&self, z: &Tensor, a: &Tensor) -> Result<(Tensor, Tensor)> {
        Ok((self.q1_target.forward(z, a)?, self.q2_target.forward(z, a)?))
    }

    fn update_targets(&self, tau: f64) -> Result<()> {
        SacNetworks::update_targets(self, tau)?;
        Ok(self.update_encoder_target(tau)?)
    }

    fn critic_prefixes(&self) -> &'static [&'static str] {
        &["cnn.", "sac.q1.", "sac.q2."]
    }

    fn actor_prefixes(&self) -> &'static [&'static str] {
        &["sac.actor."]
    }

    fn encoder_prefixes(&self) -> &'static [&'static str] {
        &["cnn."]
    }
}
