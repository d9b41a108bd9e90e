//! The VAE of the Fault Detection & Recovery Module on z_perct (SPEC §3):
//! loss ‖z − ẑ‖² + β_KL · KL(q(w|z) ‖ N(0, I)); anomaly score = reconstruction error + KL.

use candle_core::{Tensor, D};

use crate::config::VaeConfig;
use crate::error::Result;
use crate::layers::Dense;
use crate::params::ParamStore;

/// The loss terms of one batch, each a scalar tensor (batch mean).
#[derive(Debug, Clone)]
pub struct VaeLoss {
    /// ‖z − ẑ‖² + β_KL · KL.
    pub total: Tensor,
    /// ‖z − ẑ‖².
    pub recon: Tensor,
    /// KL(q(w|z) ‖ N(0, I)).
    pub kl: Tensor,
}

/// Per-sample (‖z − ẑ‖², KL(N(μ, σ²) ‖ N(0, I))) over the last axis, from the posterior
/// (μ, log σ²), ẑ decoded by `decode` from w = μ + σ ⊙ ε (`eps`; `None`: w = μ). Shared by the
/// paper's VAE and the grouped channel VAEs, which differ only in their layers.
pub(crate) fn recon_and_kl(
    z: &Tensor,
    mu: &Tensor,
    logvar: &Tensor,
    eps: Option<&Tensor>,
    decode: impl FnOnce(&Tensor) -> Result<Tensor>,
) -> Result<(Tensor, Tensor)> {
    let w = match eps {
        Some(e) => (mu + e.mul(&(logvar * 0.5)?.exp()?)?)?,
        None => mu.clone(),
    };
    let recon = (z - decode(&w)?)?.sqr()?.sum(D::Minus1)?;
    // KL of N(μ, σ²) from N(0, 1): ½ Σ (μ² + σ² − 1 − log σ²).
    let kl = ((mu.sqr()? + logvar.exp()?)? - 1.0)?
        .sub(logvar)?
        .sum(D::Minus1)?
        .affine(0.5, 0.0)?;
    Ok((recon, kl))
}

/// The VAE. Parameters under `vae.`.
#[derive(Debug, Clone)]
pub struct Vae {
    enc: Dense,
    mu: Dense,
    logvar: Dense,
    dec1: Dense,
    dec2: Dense,
    beta_kl: f64,
    latent: usize,
}

impl Vae {
    /// Builds the VAE.
    pub fn new(store: &mut ParamStore, cfg: &VaeConfig) -> Result<Self> {
        Ok(Vae {
            enc: Dense::new(store, "vae.enc", cfg.z_dim, cfg.hidden)?,
            mu: Dense::new(store, "vae.mu", cfg.hidden, cfg.latent)?,
            logvar: Dense::new(store, "vae.logvar", cfg.hidden, cfg.latent)?,
            dec1: Dense::new(store, "vae.dec1", cfg.latent, cfg.hidden)?,
            dec2: Dense::new(store, "vae.dec2", cfg.hidden, cfg.z_dim)?,
            beta_kl: cfg.beta_kl,
            latent: cfg.latent,
        })
    }

    /// Width of the latent w.
    pub fn latent(&self) -> usize {
        self.latent
    }

    /// β_KL.
    pub fn beta_kl(&self) -> f64 {
        self.beta_kl
    }

    /// The posterior q(w|z): (μ, log σ²), each `[B, L]`.
    pub fn encode(&self, z: &Tensor) -> Result<(Tensor, Tensor)> {
        let h = self.enc.forward(z)?.relu()?;
        Ok((self.mu.forward(&h)?, self.logvar.forward(&h)?))
    }

    /// ẑ from a latent w `[B, L]`.
    pub fn decode(&self, w: &Tensor) -> Result<Tensor> {
        self.dec2.forward(&self.dec1.forward(w)?.relu()?)
    }

    /// Per-sample (‖z − ẑ‖², KL), each `[B]`, decoding from w = μ + σ ⊙ ε (`eps = None`: w = μ).
    pub fn terms(&self, z: &Tensor, eps: Option<&Tensor>) -> Result<(Tensor, Tensor)> {
        let (mu, logvar) = self.encode(z)?;
        recon_and_kl(z, &mu, &logvar, eps, |w| self.decode(w))
    }

    /// The training loss with reparameterization noise `eps` `[B, L]` (drawn by the caller's
    /// seeded RNG).
    pub fn loss(&self, z: &Tensor, eps: &Tensor) -> Result<VaeLoss> {
        let (recon, kl) = self.terms(z, Some(eps))?;
        let recon = recon.mean_all()?;
        let kl = kl.mean_all()?;
        let total = (&recon + (&kl * self.beta_kl)?)?;
        Ok(VaeLoss { total, recon, kl })
    }

    /// The anomaly score, reconstruction error + KL, `[B]`, deterministic (w = μ).
    pub fn score(&self, z: &Tensor) -> Result<Tensor> {
        let (recon, kl) = self.terms(z, None)?;
        Ok((recon + kl)?)
    }
}
