//! Network configurations with the named presets `paper` (SPEC §3 exactly) and `small` (ours: the
//! same structure at a size this 2-core CPU trains). They travel inside weight files as JSON.

use serde::{Deserialize, Serialize};

use crate::error::{config_err, Result};
use crate::features::{IMU_FEATURES, RADIATION_FEATURES};
use crate::obs_norm::ObsNormConfig;
use fsw::icd::{ACTION_DIM, CAMERA_TOKEN_RES_PAPER, LIDAR_GRID_DIMS};

/// Which preset a config was built from (recorded so a file names its origin).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// SPEC §3's numbers.
    Paper,
    /// SPEC §4's CPU-trainable size (docs/models.md).
    Small,
    /// Hand-built.
    Custom,
}

/// The Transformer Perception Module (TPM): four tokenizers and a pre-norm ViT encoder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PerceptionConfig {
    /// LiDAR voxel grid, x × y × z cells.
    pub lidar_grid: [usize; 3],
    /// LiDAR 3D patch (kernel = stride), x × y × z cells.
    pub lidar_patch: [usize; 3],
    /// Camera frame the tokenizer consumes, width × height.
    pub camera_res: [usize; 2],
    /// Camera patch side, pixels.
    pub camera_patch: usize,
    /// Camera channels (RGB-D).
    pub camera_channels: usize,
    /// Width of the IMU + navigation token's input vector.
    pub imu_features: usize,
    /// Width of the radiation token's input vector.
    pub radiation_features: usize,
    /// Encoder width d_model.
    pub d_model: usize,
    /// Number of encoder layers.
    pub n_layers: usize,
    /// Attention heads per layer (d_k = d_model / n_heads).
    pub n_heads: usize,
    /// Feed-forward hidden width.
    pub d_ff: usize,
    /// LayerNorm ε.
    pub ln_eps: f64,
}

impl PerceptionConfig {
    /// SPEC §3: 64 + 120 + 1 + 1 = 186 tokens, 6 layers, 8 heads, d_model 256, d_k 32.
    pub fn paper() -> Self {
        PerceptionConfig {
            lidar_grid: LIDAR_GRID_DIMS,
            lidar_patch: [4, 4, 8],
            camera_res: CAMERA_TOKEN_RES_PAPER,
            camera_patch: 16,
            camera_channels: 4,
            imu_features: IMU_FEATURES,
            radiation_features: RADIATION_FEATURES,
            d_model: 256,
            n_layers: 6,
            n_heads: 8,
            d_ff: 1024, // (ours) the standard ViT 4× MLP ratio; the paper does not say
            ln_eps: 1e-5,
        }
    }

    /// (ours) 16 + 30 + 1 + 1 = 48 tokens, 2 layers, 4 heads, d_model 64.
    pub fn small() -> Self {
        PerceptionConfig {
            lidar_grid: LIDAR_GRID_DIMS,
            lidar_patch: [8, 8, 8],
            camera_res: [96, 80],
            camera_patch: 16,
            camera_channels: 4,
            imu_features: IMU_FEATURES,
            radiation_features: RADIATION_FEATURES,
            d_model: 64,
            n_layers: 2,
            n_heads: 4,
            d_ff: 128,
            ln_eps: 1e-5,
        }
    }

    /// LiDAR tokens (8 × 8 × 1 = 64 at `paper`).
    pub fn lidar_tokens(&self) -> usize {
        (0..3)
            .map(|i| self.lidar_grid[i] / self.lidar_patch[i].max(1))
            .product()
    }

    /// Values in one LiDAR patch.
    pub fn lidar_patch_len(&self) -> usize {
        self.lidar_patch.iter().product()
    }

    /// Camera tokens (12 × 10 = 120 at `paper`).
    pub fn camera_tokens(&self) -> usize {
        let p = self.camera_patch.max(1);
        (self.camera_res[0] / p) * (self.camera_res[1] / p)
    }

    /// Values in one camera patch.
    pub fn camera_patch_len(&self) -> usize {
        self.camera_patch * self.camera_patch * self.camera_channels
    }

    /// Values in one camera frame (H × W × C).
    pub fn camera_len(&self) -> usize {
        self.camera_res[0] * self.camera_res[1] * self.camera_channels
    }

    /// Values in one LiDAR grid.
    pub fn lidar_len(&self) -> usize {
        self.lidar_grid.iter().product()
    }

    /// All tokens: LiDAR, camera, IMU, radiation.
    pub fn num_tokens(&self) -> usize {
        self.lidar_tokens() + self.camera_tokens() + 2
    }

    /// Per-head width d_k.
    pub fn d_k(&self) -> usize {
        self.d_model / self.n_heads.max(1)
    }

    /// Rejects shapes the tokenizers or attention cannot split evenly.
    pub fn validate(&self) -> Result<()> {
        for i in 0..3 {
            let (g, p) = (self.lidar_grid[i], self.lidar_patch[i]);
            if p == 0 || g == 0 || g % p != 0 {
                return config_err(format!(
                    "lidar grid axis {i} ({g}) not divisible by patch {p}"
                ));
            }
        }
        let p = self.camera_patch;
        if p == 0 || self.camera_res.iter().any(|&r| r == 0 || r % p != 0) {
            return config_err(format!(
                "camera {:?} not divisible by patch {p}",
                self.camera_res
            ));
        }
        if self.camera_channels == 0 || self.imu_features == 0 || self.radiation_features == 0 {
            return config_err("empty modality input");
        }
        if self.d_model == 0 || self.n_heads == 0 || !self.d_model.is_multiple_of(self.n_heads) {
            return config_err(format!(
                "d_model {} not divisible by n_heads {}",
                self.d_model, self.n_heads
            ));
        }
        if self.n_layers == 0 || self.d_ff == 0 {
            return config_err("need at least one layer and a non-empty feed-forward");
        }
        if !(self.ln_eps.is_finite() && self.ln_eps > 0.0) {
            return config_err("ln_eps must be finite and positive");
        }
        Ok(())
    }
}

/// The 3-layer CNN encoder of the vanilla PPO and SAC baselines and the "w/o ViT" ablation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CnnConfig {
    /// Camera frame, width × height.
    pub camera_res: [usize; 2],
    /// Camera channels.
    pub camera_channels: usize,
    /// Output channels of the camera branch's three convolutions.
    pub camera_conv: [usize; 3],
    /// LiDAR grid, x × y × z (z becomes the input channels of a 2D convolution).
    pub lidar_grid: [usize; 3],
    /// Output channels of the LiDAR branch's three convolutions.
    pub lidar_conv: [usize; 3],
    /// Width of the IMU + navigation vector.
    pub imu_features: usize,
    /// Width of the radiation vector.
    pub radiation_features: usize,
    /// Width of the encoder output z.
    pub z_dim: usize,
}

impl CnnConfig {
    /// The paper-resolution baseline encoder (z ∈ R^256 like the ViT).
    pub fn paper() -> Self {
        CnnConfig {
            camera_res: CAMERA_TOKEN_RES_PAPER,
            camera_channels: 4,
            camera_conv: [32, 64, 64],
            lidar_grid: LIDAR_GRID_DIMS,
            lidar_conv: [32, 64, 64],
            imu_features: IMU_FEATURES,
            radiation_features: RADIATION_FEATURES,
            z_dim: 256,
        }
    }

    /// The `small` preset's baseline encoder: same layers, the small camera, z ∈ R^64.
    pub fn small() -> Self {
        CnnConfig {
            camera_res: [96, 80],
            camera_channels: 4,
            camera_conv: [8, 16, 16],
            lidar_grid: LIDAR_GRID_DIMS,
            lidar_conv: [8, 16, 16],
            imu_features: IMU_FEATURES,
            radiation_features: RADIATION_FEATURES,
            z_dim: 64,
        }
    }
}

/// The PPO actor (Gaussian) and critic (LSTM + MLP).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActorCriticConfig {
    /// Width of z_perct.
    pub z_dim: usize,
    /// Actor hidden width (ours; the paper gives only the output).
    pub actor_hidden: usize,
    /// Action dimension (6).
    pub action_dim: usize,
    /// Width of the critic MLP's hidden layer (the paper's 256 → 128 → 1).
    pub critic_hidden: usize,
    /// LSTM cell width (128).
    pub lstm_hidden: usize,
    /// Table II's "w/o LSTM critic" ablation when false.
    pub use_lstm: bool,
    /// Initial value of the state-independent log-std.
    pub log_std_init: f32,
    /// (ours) Width of the privileged simulator state the critic reads beside z (the
    /// asymmetric actor-critic of Pinto et al. 2018; training only, the actor never sees it).
    /// 0, the paper's critic on z alone, is left out of the weight file's JSON, so files
    /// written before the field read and digest as they did.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub critic_privileged: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl ActorCriticConfig {
    /// SPEC §3: z 256, critic 256 → 128 → 1 with a 128-unit LSTM cell.
    pub fn paper() -> Self {
        ActorCriticConfig {
            z_dim: 256,
            actor_hidden: 128,
            action_dim: ACTION_DIM,
            critic_hidden: 128,
            lstm_hidden: 128,
            use_lstm: true,
            log_std_init: -0.5,
            critic_privileged: 0,
        }
    }

    /// The small preset: z 64, widths 64.
    pub fn small() -> Self {
        ActorCriticConfig {
            z_dim: 64,
            actor_hidden: 64,
            critic_hidden: 64,
            lstm_hidden: 64,
            ..Self::paper()
        }
    }
}

/// The VAE fault detector on z_perct.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VaeConfig {
    /// Width of z_perct.
    pub z_dim: usize,
    /// Encoder/decoder hidden width (ours).
    pub hidden: usize,
    /// Latent width of w (ours).
    pub latent: usize,
    /// β_KL (0.5).
    pub beta_kl: f64,
}

impl VaeConfig {
    /// z 256, hidden 128, latent 32, β_KL 0.5.
    pub fn paper() -> Self {
        VaeConfig {
            z_dim: 256,
            hidden: 128,
            latent: 32,
            beta_kl: 0.5,
        }
    }

    /// z 64, hidden 32, latent 8, β_KL 0.5.
    pub fn small() -> Self {
        VaeConfig {
            z_dim: 64,
            hidden: 32,
            latent: 8,
            beta_kl: 0.5,
        }
    }
}

/// The perception encoder under the heads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EncoderConfig {
    /// The ViT TPM (TA-PPO).
    Vit(PerceptionConfig),
    /// The 3-layer CNN (vanilla PPO, "w/o ViT").
    Cnn(CnnConfig),
}

impl EncoderConfig {
    /// Width of the z the encoder produces.
    pub fn z_dim(&self) -> usize {
        match self {
            EncoderConfig::Vit(c) => c.d_model,
            EncoderConfig::Cnn(c) => c.z_dim,
        }
    }
}

/// A whole on-policy agent: encoder, actor-critic, optional VAE detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentConfig {
    /// Origin of the sizes.
    pub preset: Preset,
    /// The perception encoder.
    pub encoder: EncoderConfig,
    /// Actor and critic.
    pub actor_critic: ActorCriticConfig,
    /// The fault detector (`None` for "w/o fault module" and vanilla PPO).
    pub vae: Option<VaeConfig>,
    /// The per-channel VAEs beside it, one per modality on its latent from the same pass
    /// (`channel_vae::ChannelVaes`); the calibration adds them. `None` (every weight file before them)
    /// scores z_perct alone, and is left out of the config JSON, so those files still load.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channel_vae: Option<VaeConfig>,
    /// Running normalization of the unscaled inputs (LiDAR counts, RGB-D).
    /// `None` (every weight file before it) leaves the inputs as `features` scales them, and
    /// is left out of the config JSON, so those files still load.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obs_norm: Option<ObsNormConfig>,
}

impl AgentConfig {
    /// Full TA-PPO at `preset` (ViT, LSTM critic, VAE detector).
    pub fn ta_ppo(preset: Preset) -> Self {
        let (p, ac, vae) = match preset {
            Preset::Small => (
                PerceptionConfig::small(),
                ActorCriticConfig::small(),
                VaeConfig::small(),
            ),
            _ => (
                PerceptionConfig::paper(),
                ActorCriticConfig::paper(),
                VaeConfig::paper(),
            ),
        };
        AgentConfig {
            preset,
            encoder: EncoderConfig::Vit(p),
            actor_critic: ac,
            vae: Some(vae),
            channel_vae: None,
            obs_norm: None,
        }
    }

    /// Table II "w/o ViT": the CNN encoder under the TA-PPO heads.
    pub fn without_vit(preset: Preset) -> Self {
        AgentConfig {
            encoder: EncoderConfig::Cnn(cnn_for(preset)),
            ..Self::ta_ppo(preset)
        }
    }

    /// Table II "w/o LSTM critic".
    pub fn without_lstm(preset: Preset) -> Self {
        let mut c = Self::ta_ppo(preset);
        c.actor_critic.use_lstm = false;
        c
    }

    /// Vanilla PPO baseline: CNN encoder, feed-forward critic, no fault module.
    pub fn vanilla_ppo(preset: Preset) -> Self {
        let mut c = Self::without_vit(preset);
        c.actor_critic.use_lstm = false;
        c.vae = None;
        c.channel_vae = None;
        c
    }

    /// Checks every part and that the widths between them agree.
    pub fn validate(&self) -> Result<()> {
        if let EncoderConfig::Vit(p) = &self.encoder {
            p.validate()?;
        }
        let z = self.encoder.z_dim();
        if self.actor_critic.z_dim != z {
            return config_err(format!(
                "actor-critic z_dim {} != encoder z {z}",
                self.actor_critic.z_dim
            ));
        }
        if self.channel_vae.is_some() && self.vae.is_none() {
            return config_err("channel VAEs need the VAE on z_perct beside them");
        }
        for v in self.vae.iter().chain(&self.channel_vae) {
            if v.z_dim != z {
                return config_err(format!("vae z_dim {} != encoder z {z}", v.z_dim));
            }
            if !(v.beta_kl.is_finite() && v.beta_kl >= 0.0) || v.latent == 0 || v.hidden == 0 {
                return config_err("vae: need beta_kl ≥ 0 and non-empty layers");
            }
        }
        let ac = &self.actor_critic;
        if ac.action_dim == 0
            || ac.actor_hidden == 0
            || ac.critic_hidden == 0
            || ac.lstm_hidden == 0
        {
            return config_err("actor-critic: empty layer");
        }
        if !ac.log_std_init.is_finite() {
            return config_err("log_std_init must be finite");
        }
        if let Some(n) = &self.obs_norm {
            n.validate()?;
        }
        Ok(())
    }

    /// The config as the JSON stored in weight files.
    pub fn to_json(&self) -> String {
        // Serializing plain structs of numbers, bools and enums to a String cannot fail.
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// The CNN encoder that goes with `preset`.
pub fn cnn_for(preset: Preset) -> CnnConfig {
    match preset {
        Preset::Small => CnnConfig::small(),
        _ => CnnConfig::paper(),
    }
}

/// The SAC-CNN baseline: CNN encoder, twin Q critics, tanh-squashed Gaussian actor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SacConfig {
    /// Origin of the sizes.
    pub preset: Preset,
    /// The encoder.
    pub encoder: CnnConfig,
    /// Hidden width of actor and critics.
    pub hidden: usize,
    /// Action dimension.
    pub action_dim: usize,
    /// Bounds of the actor's log-std.
    pub log_std_bounds: [f32; 2],
}

impl SacConfig {
    /// SAC-CNN at `preset` (hidden 256 at `paper`, 64 at `small`).
    pub fn new(preset: Preset) -> Self {
        SacConfig {
            preset,
            encoder: cnn_for(preset),
            hidden: if preset == Preset::Small { 64 } else { 256 },
            action_dim: ACTION_DIM,
            log_std_bounds: [-5.0, 2.0],
        }
    }
}
