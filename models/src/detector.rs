//! Anomaly scoring for the flight core: the paper's VAE on z_perct (`overall`) and each channel's
//! VAE on its latent from the same encoder pass, mapped onto `fsw::icd::AnomalyScores`, and τ
//! calibration on nominal scores.

use candle_core::Tensor;
use fsw::icd::{AnomalyScores, NUM_CHANNELS};

use crate::agent::Agent;
use crate::channel_vae::ChannelVaes;
use crate::encoder::Latents;
use crate::error::{ModelError, Result};
use crate::tokenizers::PerceptionInput;
use crate::vae::Vae;

/// Scores of a batch under `agent`'s detector: one [`AnomalyScores`] per sample (the Fig. 4
/// heatmap's columns); `None` for an agent without a VAE.
pub fn score_batch(agent: &Agent, input: &PerceptionInput) -> Result<Option<Vec<AnomalyScores>>> {
    let Some(vae) = &agent.vae else {
        return Ok(None);
    };
    let Some(channel_vaes) = &agent.channel_vaes else {
        let z = agent.encoder.forward(input)?;
        return scores_from_latents(vae, &z, None).map(Some);
    };
    let Latents { z_perct, z_channel } = agent.encoder.latents(input)?;
    scores_from_latents(vae, &z_perct, Some((channel_vaes, &z_channel))).map(Some)
}

/// Scores of one pass's z_perct and, given the channel VAEs and the channel latents of the same
/// pass, of each channel (zero without).
pub fn scores_from_latents(
    vae: &Vae,
    z_perct: &Tensor,
    channels: Option<(&ChannelVaes, &[Tensor; NUM_CHANNELS])>,
) -> Result<Vec<AnomalyScores>> {
    let overall = vae.score(z_perct)?.to_vec1::<f32>()?;
    let mut out: Vec<AnomalyScores> = overall
        .into_iter()
        .map(|o| AnomalyScores {
            overall: o,
            channel: [0.0; NUM_CHANNELS],
        })
        .collect();
    if let Some((vaes, z_channel)) = channels {
        let per = vaes.score(&ChannelVaes::stack(z_channel)?)?;
        for (c, scores) in per.to_vec2::<f32>()?.into_iter().enumerate() {
            for (s, v) in out.iter_mut().zip(scores) {
                s.channel[c] = v;
            }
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
