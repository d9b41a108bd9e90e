//! Anomaly scoring for the flight core: the VAE's score of z_perct and of each single-channel
//! latent, mapped onto `fsw::icd::AnomalyScores`, and τ calibration on nominal scores.

use candle_core::Tensor;
use fsw::icd::{AnomalyScores, NUM_CHANNELS};

use crate::encoder::Encoder;
use crate::error::{ModelError, Result};
use crate::tokenizers::PerceptionInput;
use crate::vae::Vae;

/// Scores of a batch: one [`AnomalyScores`] per sample (the Fig. 4 heatmap's columns).
pub fn score_batch(
    encoder: &Encoder,
    vae: &Vae,
    input: &PerceptionInput,
) -> Result<Vec<AnomalyScores>> {
    let features = encoder.features(input)?;
    let z = encoder.z_from(&features)?;
    let per = encoder.channels_from(&features)?;
    scores_from_latents(vae, &z, &per)
}

/// Scores from precomputed latents (the runtime already holds z_perct).
pub fn scores_from_latents(
    vae: &Vae,
    z: &Tensor,
    per: &[Tensor; NUM_CHANNELS],
) -> Result<Vec<AnomalyScores>> {
    let overall = vae.score(z)?.to_vec1::<f32>()?;
    let mut out: Vec<AnomalyScores> = overall
        .into_iter()
        .map(|o| AnomalyScores {
            overall: o,
            channel: [0.0; NUM_CHANNELS],
        })
        .collect();
    for (c, zc) in per.iter().enumerate() {
        for (s, v) in out.iter_mut().zip(vae.score(zc)?.to_vec1::<f32>()?) {
            s.channel[c] = v;
        }
    }
    Ok(out)
}

/// The flight core's τ calibration: one type from calibration to the latch.
pub use fsw::latch::TauCalibration;

/// Calibrates τ_fault on held-out nominal overall scores (SPEC §3).
pub fn calibrate(nominal: &[f32], k: f32) -> Result<TauCalibration> {
    if nominal.len() < 2 || nominal.iter().any(|s| !s.is_finite()) {
        return Err(ModelError::Input {
            name: "nominal scores",
            reason: "need at least two finite scores".into(),
        });
    }
    let n = nominal.len() as f64;
    let mu = nominal.iter().map(|&s| s as f64).sum::<f64>() / n;
    let var = nominal
        .iter()
        .map(|&s| (s as f64 - mu).powi(2))
        .sum::<f64>()
        / (n - 1.0);
    if !(k.is_finite() && k > 0.0) {
        return Err(ModelError::Input {
            name: "k",
            reason: format!("{k} is not a positive finite multiplier"),
        });
    }
    Ok(TauCalibration {
        mu: mu as f32,
        sigma: var.sqrt() as f32,
        k,
    })
}
