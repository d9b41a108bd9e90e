//! The perception encoder under the heads: the ViT TPM or the CNN baseline.

use candle_core::Tensor;
use fsw::icd::NUM_CHANNELS;

use crate::cnn::CnnEncoder;
use crate::config::EncoderConfig;
use crate::error::Result;
use crate::params::ParamStore;
use crate::tokenizers::PerceptionInput;
use crate::vit::PerceptionModule;

/// Either encoder, behind one interface.
#[derive(Debug)]
pub enum Encoder {
    /// The ViT TPM.
    Vit(Box<PerceptionModule>),
    /// The 3-layer CNN.
    Cnn(Box<CnnEncoder>),
}

impl Encoder {
    /// Builds the encoder `cfg` names.
    pub fn new(store: &mut ParamStore, cfg: &EncoderConfig) -> Result<Self> {
        Ok(match cfg {
            EncoderConfig::Vit(c) => Encoder::Vit(Box::new(PerceptionModule::new(store, c)?)),
            EncoderConfig::Cnn(c) => Encoder::Cnn(Box::new(CnnEncoder::new(store, c)?)),
        })
    }

    /// z_perct `[B, d]`.
    pub fn forward(&self, input: &PerceptionInput) -> Result<Tensor> {
        match self {
            Encoder::Vit(m) => m.forward(input),
            Encoder::Cnn(m) => m.forward(input),
        }
    }

    /// The single-channel latents (every other modality masked), in `Channel` order.
    pub fn forward_channels(&self, input: &PerceptionInput) -> Result<[Tensor; NUM_CHANNELS]> {
        match self {
            Encoder::Vit(m) => m.forward_channels(input),
            Encoder::Cnn(m) => m.forward_channels(input),
        }
    }

    /// (LiDAR grid, camera W × H, camera channels, IMU width, radiation width) this encoder reads.
    pub fn input_shape(&self) -> ([usize; 3], [usize; 2], usize, usize, usize) {
        match self {
            Encoder::Vit(m) => {
                let c = m.config();
                (
                    c.lidar_grid,
                    c.camera_res,
                    c.camera_channels,
                    c.imu_features,
                    c.radiation_features,
                )
            }
            Encoder::Cnn(m) => {
                let c = m.config();
                (
                    c.lidar_grid,
                    c.camera_res,
                    c.camera_channels,
                    c.imu_features,
                    c.radiation_features,
                )
            }
        }
    }
}
