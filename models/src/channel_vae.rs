//! The per-channel VAEs (ours, beside the paper's VAE on z_perct): one VAE per modality, each on
//! that modality's latent `z_c` from the same encoder pass (`encoder::Latents`), with the paper
//! VAE's loss and score (‖z − ẑ‖² + β_KL·KL; score = reconstruction error + KL at w = μ).
//!
//! The four are one grouped network: every layer's weight is `[G, in, out]` with G = 4, so a
//! decision scores all four channels in the op count of one VAE (at the small preset a VAE's
//! arithmetic is a few thousand multiply-adds and its cost is the per-op overhead). The groups
//! share nothing: each channel's gradient reaches only its own slice, so training the group on
//! the sum of the four losses trains each VAE on its own.

use candle_core::Tensor;
use fsw::icd::NUM_CHANNELS;

use crate::config::VaeConfig;
use crate::error::{ModelError, Result};
use crate::kernels;
use crate::params::{Init, ParamStore};
use crate::vae::recon_and_kl;

/// A dense layer per group: `[G, B, in]` → `[G, B, out]`.
#[derive(Debug, Clone)]
struct GroupDense {
    /// `[G, in, out]`.
    weight: Tensor,
    /// `[G, 1, out]`.
    bias: Tensor,
}

impl GroupDense {
    /// `{name}.weight` `[G, in, out]`, U(±1/√in) like `layers::Dense`; `{name}.bias` zeros.
    fn new(store: &mut ParamStore, name: &str, in_dim: usize, out_dim: usize) -> Result<Self> {
        let bound = 1.0 / (in_dim.max(1) as f32).sqrt();
        Ok(GroupDense {
            weight: store.param(
                &format!("{name}.weight"),
                &[NUM_CHANNELS, in_dim, out_dim],
                Init::Uniform(bound),
            )?,
            bias: store.param(
                &format!("{name}.bias"),
                &[NUM_CHANNELS, 1, out_dim],
                Init::Zeros,
            )?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        if kernels::fused_enabled() {
            return Ok(kernels::grouped_linear(x, &self.weight, &self.bias)?);
        }
        Ok(x.matmul(&self.weight)?.broadcast_add(&self.bias)?)
    }
}

/// The four channel VAEs, in `Channel` order. Parameters under `channel_vae.`.
#[derive(Debug, Clone)]
pub struct ChannelVaes {
    enc: GroupDense,
    mu: GroupDense,
    logvar: GroupDense,
    dec1: GroupDense,
    dec2: GroupDense,
    beta_kl: f64,
    latent: usize,
}

impl ChannelVaes {
    /// Parameter prefix (without the trailing dot).
    pub const PREFIX: &'static str = "channel_vae";

    /// Builds the four VAEs, each of shape `cfg`.
    pub fn new(store: &mut ParamStore, cfg: &VaeConfig) -> Result<Self> {
        let mut dense = |part: &str, i: usize, o: usize| {
            GroupDense::new(store, &format!("{}.{part}", Self::PREFIX), i, o)
        };
        Ok(ChannelVaes {
            enc: dense("enc", cfg.z_dim, cfg.hidden)?,
            mu: dense("mu", cfg.hidden, cfg.latent)?,
            logvar: dense("logvar", cfg.hidden, cfg.latent)?,
            dec1: dense("dec1", cfg.latent, cfg.hidden)?,
            dec2: dense("dec2", cfg.hidden, cfg.z_dim)?,
            beta_kl: cfg.beta_kl,
            latent: cfg.latent,
        })
    }

    /// Width of each VAE's latent w.
    pub fn latent(&self) -> usize {
        self.latent
    }

    /// The four latents stacked `[G, B, d]`.
    pub fn stack(z_channel: &[Tensor; NUM_CHANNELS]) -> Result<Tensor> {
        Ok(Tensor::stack(z_channel, 0)?)
    }

    /// Per-sample (‖z − ẑ‖², KL), each `[G, B]`, of stacked latents `z` `[G, B, d]`, decoding
    /// from w = μ + σ ⊙ ε (`eps` `[G, B, L]`; `None`: w = μ).
    pub fn terms(&self, z: &Tensor, eps: Option<&Tensor>) -> Result<(Tensor, Tensor)> {
        if z.rank() != 3 || z.dim(0)? != NUM_CHANNELS {
            return Err(ModelError::Input {
                name: "channel latents",
                reason: format!("shape {:?}, need [{NUM_CHANNELS}, B, d]", z.dims()),
            });
        }
        let h = self.enc.forward(z)?.relu()?;
        let (mu, logvar) = (self.mu.forward(&h)?, self.logvar.forward(&h)?);
        recon_and_kl(z, &mu, &logvar, eps, |w| {
            self.dec2.forward(&self.dec1.forward(w)?.relu()?)
        })
    }

    /// The training loss: the sum over the channels of each VAE's batch-mean
    /// ‖z − ẑ‖² + β_KL·KL, a scalar.
    pub fn loss(&self, z: &Tensor, eps: &Tensor) -> Result<Tensor> {
        let (recon, kl) = self.terms(z, Some(eps))?;
        let per_sample = (recon + (kl * self.beta_kl)?)?;
        Ok((per_sample.sum_all()? / z.dim(1)? as f64)?)
    }

    /// Each channel's anomaly score, reconstruction error + KL, `[G, B]`, deterministic (w = μ).
    pub fn score(&self, z: &Tensor) -> Result<Tensor> {
        let (recon, kl) = self.terms(z, None)?;
        Ok((recon + kl)?)
    }
}
