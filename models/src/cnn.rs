//! The 3-layer CNN encoder of the baselines (vanilla PPO, SAC-CNN) and the "w/o ViT" ablation:
//! one three-convolution branch per image modality, the vectors concatenated, one linear to z.

use candle_core::{Tensor, D};
use candle_nn::{Conv2d, Conv2dConfig, Module};
use fsw::icd::{Channel, NUM_CHANNELS};

use crate::config::CnnConfig;
use crate::error::{config_err, Result};
use crate::kernels::{self, Im2col};
use crate::layers::Dense;
use crate::params::{Init, ParamStore};
use crate::tokenizers::PerceptionInput;

/// (kernel, stride, padding) of the camera branch: the Nature-DQN stack.
const CAMERA_CONVS: [(usize, usize, usize); 3] = [(8, 4, 0), (4, 2, 0), (3, 2, 0)];
/// (kernel, stride, padding) of the LiDAR branch over the 32 × 32 bird's-eye grid.
const LIDAR_CONVS: [(usize, usize, usize); 3] = [(3, 1, 1), (4, 2, 1), (4, 2, 1)];

fn conv_out(n: usize, (k, s, p): (usize, usize, usize)) -> Option<usize> {
    (n + 2 * p).checked_sub(k).map(|v| v / s + 1)
}

struct Branch {
    /// candle's convolution (the unfused path) and the same one as im2col + GEMM.
    convs: Vec<(Conv2d, Im2col)>,
    flat: usize,
}

fn branch(
    store: &mut ParamStore,
    name: &str,
    in_ch: usize,
    chans: [usize; 3],
    hw: [usize; 2],
    specs: [(usize, usize, usize); 3],
) -> Result<Branch> {
    let (mut h, mut w, mut c_in) = (hw[0], hw[1], in_ch);
    let mut convs = Vec::with_capacity(3);
    for (i, (spec, c_out)) in specs.into_iter().zip(chans).enumerate() {
        let (k, s, p) = spec;
        let im2col = Im2col::new(c_in, h, w, k, s, p)?;
        h = conv_out(h, spec).filter(|&v| v > 0).map_or_else(
            || config_err(format!("{name}: input too small for conv{i}")),
            Ok,
        )?;
        w = conv_out(w, spec).filter(|&v| v > 0).map_or_else(
            || config_err(format!("{name}: input too small for conv{i}")),
            Ok,
        )?;
        let bound = 1.0 / ((c_in * k * k) as f32).sqrt();
        let wt = store.param(
            &format!("{name}.conv{i}.weight"),
            &[c_out, c_in, k, k],
            Init::Uniform(bound),
        )?;
        let b = store.param(&format!("{name}.conv{i}.bias"), &[c_out], Init::Zeros)?;
        let cfg = Conv2dConfig {
            padding: p,
            stride: s,
            dilation: 1,
            groups: 1,
            cudnn_fwd_algo: None,
        };
        convs.push((Conv2d::new(wt, Some(b), cfg), im2col));
        c_in = c_out;
    }
    Ok(Branch {
        convs,
        flat: c_in * h * w,
    })
}

impl Branch {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut x = x.clone();
        for (conv, im2col) in &self.convs {
            x = if kernels::fused_enabled() {
                // `branch` builds every Conv2d with a bias; a missing one is a typed error.
                let bias = conv
                    .bias()
                    .ok_or_else(|| crate::error::ModelError::Config("conv without bias".into()))?;
                im2col.forward(&x, conv.weight(), bias)?
            } else {
                conv.forward(&x)?
            }
            .relu()?;
        }
        Ok(x.flatten_from(1)?)
    }
}

/// The CNN encoder. Parameters under `cnn.`.
pub struct CnnEncoder {
    cfg: CnnConfig,
    camera: Branch,
    lidar: Branch,
    fc: Dense,
}

impl std::fmt::Debug for CnnEncoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CnnEncoder")
            .field("cfg", &self.cfg)
            .finish()
    }
}

impl CnnEncoder {
    /// Builds the encoder under `cnn.`.
    pub fn new(store: &mut ParamStore, cfg: &CnnConfig) -> Result<Self> {
        Self::with_prefix(store, cfg, "cnn")
    }

    /// Builds the encoder under `{prefix}.` (SAC's target encoder lives beside the online one).
    pub fn with_prefix(store: &mut ParamStore, cfg: &CnnConfig, prefix: &str) -> Result<Self> {
        let [w, h] = cfg.camera_res;
        if cfg.camera_channels == 0
            || cfg.z_dim == 0
            || cfg.lidar_grid.contains(&0)
            || cfg.camera_conv.contains(&0)
            || cfg.lidar_conv.contains(&0)
        {
            return config_err("cnn: empty input or output");
        }
        let camera = branch(
            store,
            &format!("{prefix}.rgbd"),
            cfg.camera_channels,
            cfg.camera_conv,
            [h, w],
            CAMERA_CONVS,
        )?;
        let [gx, gy, gz] = cfg.lidar_grid;
        let lidar = branch(
            store,
            &format!("{prefix}.lidar"),
            gz,
            cfg.lidar_conv,
            [gx, gy],
            LIDAR_CONVS,
        )?;
        let fc_in = camera.flat + lidar.flat + cfg.imu_features + cfg.radiation_features;
        let fc = Dense::new(store, &format!("{prefix}.fc"), fc_in, cfg.z_dim)?;
        Ok(CnnEncoder {
            cfg: cfg.clone(),
            camera,
            lidar,
            fc,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &CnnConfig {
        &self.cfg
    }

    /// The branch features (LiDAR, camera) and the raw vectors (IMU, radiation), in `Channel`
    /// order: what z and the channel latents share.
    pub fn features(&self, input: &PerceptionInput) -> Result<[Tensor; NUM_CHANNELS]> {
        let c = &self.cfg;
        input.check(
            c.lidar_grid,
            c.camera_res,
            c.camera_channels,
            c.imu_features,
            c.radiation_features,
        )?;
        // NHWC → NCHW; the LiDAR grid's z cells become the channels of a bird's-eye image.
        let cam = input.camera.permute((0, 3, 1, 2))?.contiguous()?;
        let lid = input.lidar.permute((0, 3, 1, 2))?.contiguous()?;
        Ok([
            self.lidar.forward(&lid)?,
            self.camera.forward(&cam)?,
            input.imu.clone(),
            input.radiation.clone(),
        ])
    }

    /// z from [`Self::features`]' output: the fusion layer.
    pub fn head(&self, feats: &[Tensor]) -> Result<Tensor> {
        Ok(self.fc.forward(&Tensor::cat(feats, D::Minus1)?)?.relu()?)
    }

    /// z `[B, z_dim]`.
    pub fn forward(&self, input: &PerceptionInput) -> Result<Tensor> {
        self.head(&self.features(input)?)
    }

    /// Each modality's latent from [`Self::features`]' output (its branch ran once): the fusion
    /// layer applied to that modality's features with every other modality's zeroed.
    pub fn channels_from_features(
        &self,
        feats: &[Tensor; NUM_CHANNELS],
    ) -> Result<[Tensor; NUM_CHANNELS]> {
        let mut per = Vec::with_capacity(NUM_CHANNELS);
        for keep in Channel::ALL {
            let masked = feats
                .iter()
                .enumerate()
                .map(|(i, f)| {
                    if i == keep.index() {
                        Ok(f.clone())
                    } else {
                        f.zeros_like()
                    }
                })
                .collect::<candle_core::Result<Vec<_>>>()?;
            per.push(self.head(&masked)?);
        }
        let [a, b, c, d]: [Tensor; NUM_CHANNELS] = per
            .try_into()
            .map_err(|_| crate::error::ModelError::Config("channel count".into()))?;
        Ok([a, b, c, d])
    }
}
