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

/// z_perct and each modality's latent, from one encoder pass ([`Encoder::latents_from`]): what
/// the paper's VAE and the per-channel VAEs score.
#[derive(Debug, Clone)]
pub struct Latents {
    /// z_perct `[B, d]`.
    pub z_perct: Tensor,
    /// Each modality's latent `[B, d]`, in `Channel` order.
    pub z_channel: [Tensor; NUM_CHANNELS],
}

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

    /// z_perct and each modality's latent, in one pass.
    pub fn latents(&self, input: &PerceptionInput) -> Result<Latents> {
        self.latents_from(&self.features(input)?)
    }

    /// The per-modality work before fusion (ViT: the tokens; CNN: the branch features), from
    /// which [`Self::z_from`] and [`Self::latents_from`] continue.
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

    /// z_perct and each modality's latent from [`Self::features`], with no second pass: the ViT
    /// pools its last layer over each modality's tokens; the CNN, whose branches ran once, applies
    /// its fusion layer to each modality's features with the others zeroed (one dense layer per
    /// channel). z_perct is bit for bit [`Self::z_from`]'s.
    pub fn latents_from(&self, f: &Features) -> Result<Latents> {
        let (z_perct, z_channel) = match &self.net {
            EncoderNet::Vit(m) => m.pooled_from_tokens(&f.0)?,
            EncoderNet::Cnn(m) => (m.head(&f.0)?, m.channels_from_features(&f.0)?),
        };
        Ok(Latents { z_perct, z_channel })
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
