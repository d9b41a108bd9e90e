//! The perception encoder under the heads: the ViT TPM or the CNN baseline, behind the
//! optional normalization of the unscaled inputs (`obs_norm`).

use candle_core::Tensor;
use fsw::icd::NUM_CHANNELS;

use crate::cnn::CnnEncoder;
use crate::config::EncoderConfig;
use crate::error::Result;
use crate::obs_norm::{BulkShape, ObsNorm, ObsNormConfig};
use crate::params::ParamStore;
use crate::tokenizers::PerceptionInput;
use crate::vit::PerceptionModule;

/// One input's per-modality tensors, in `Channel` order, from [`Encoder::features`]; only the
/// encoder that made them reads them (a ViT's tokens and a CNN's features differ in shape, and
/// the layers reject the wrong one as a shape error).
#[derive(Debug, Clone)]
pub struct Features([Tensor; NUM_CHANNELS]);

/// The network of an [`Encoder`].
#[derive(Debug)]
pub enum EncoderNet {
    /// The ViT TPM.
    Vit(Box<PerceptionModule>),
    /// The 3-layer CNN.
    Cnn(Box<CnnEncoder>),
}

/// Either encoder, behind one interface, with its input normalization if configured.
#[derive(Debug)]
pub struct Encoder {
    net: EncoderNet,
    obs_norm: Option<ObsNorm>,
}

impl Encoder {
    /// Builds the encoder `cfg` names, normalizing its unscaled inputs if `obs_norm` is given.
    pub fn new(
        store: &mut ParamStore,
        cfg: &EncoderConfig,
        obs_norm: Option<&ObsNormConfig>,
    ) -> Result<Self> {
        let net = match cfg {
            EncoderConfig::Vit(c) => EncoderNet::Vit(Box::new(PerceptionModule::new(store, c)?)),
            EncoderConfig::Cnn(c) => EncoderNet::Cnn(Box::new(CnnEncoder::new(store, c)?)),
        };
        let mut encoder = Encoder {
            net,
            obs_norm: None,
        };
        if let Some(n) = obs_norm {
            let (grid, cam, ch, _, _) = encoder.input_shape();
            let shape = BulkShape {
                lidar_values: grid.iter().product(),
                camera_values: cam[0] * cam[1] * ch,
                camera_channels: ch,
            };
            encoder.obs_norm = Some(ObsNorm::new(store, n, shape)?);
        }
        Ok(encoder)
    }

    /// The network.
    pub fn net(&self) -> &EncoderNet {
        &self.net
    }

    /// The input normalization, if configured.
    pub fn obs_norm(&self) -> Option<&ObsNorm> {
        self.obs_norm.as_ref()
    }

    /// z_perct `[B, d]`.
    pub fn forward(&self, input: &PerceptionInput) -> Result<Tensor> {
        self.z_from(&self.features(input)?)
    }

    /// The single-channel latents (every other modality masked), in `Channel` order.
    pub fn forward_channels(&self, input: &PerceptionInput) -> Result<[Tensor; NUM_CHANNELS]> {
        self.channels_from(&self.features(input)?)
    }

    /// The per-modality work before fusion (ViT: the tokens; CNN: the branch features), which
    /// z_perct and the detector's single-channel latents share: a flight decision computes it
    /// once ([`Self::z_from`], [`Self::channels_from`]), the same values as `forward` and
    /// `forward_channels` each computing it again.
    pub fn features(&self, input: &PerceptionInput) -> Result<Features> {
        let normalized;
        let input = match &self.obs_norm {
            Some(n) => {
                normalized = n.apply(input)?;
                &normalized
            }
            None => input,
        };
        Ok(Features(match &self.net {
            EncoderNet::Vit(m) => m.tokens(input)?,
            EncoderNet::Cnn(m) => m.features(input)?,
        }))
    }

    /// z_perct `[B, d]` from [`Self::features`].
    pub fn z_from(&self, f: &Features) -> Result<Tensor> {
        match &self.net {
            EncoderNet::Vit(m) => m.z_from_tokens(&f.0),
            EncoderNet::Cnn(m) => m.head(&f.0),
        }
    }

    /// The single-channel latents from [`Self::features`], in `Channel` order.
    pub fn channels_from(&self, f: &Features) -> Result<[Tensor; NUM_CHANNELS]> {
        match &self.net {
            EncoderNet::Vit(m) => m.channels_from_tokens(&f.0),
            EncoderNet::Cnn(m) => m.channels_from_features(&f.0),
        }
    }

    /// (LiDAR grid, camera W × H, camera channels, IMU width, radiation width) this encoder reads.
    pub fn input_shape(&self) -> ([usize; 3], [usize; 2], usize, usize, usize) {
        match &self.net {
            EncoderNet::Vit(m) => {
                let c = m.config();
                (
                    c.lidar_grid,
                    c.camera_res,
                    c.camera_channels,
                    c.imu_features,
                    c.radiation_features,
                )
            }
            EncoderNet::Cnn(m) => {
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
