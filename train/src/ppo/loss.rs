//! The PPO clipped surrogate and its diagnostics.

use candle_core::Tensor;

use crate::error::Result;

/// The policy part of one minibatch's loss.
#[derive(Debug, Clone)]
pub struct PolicyLoss {
    /// −mean(min(r·A, clip(r, 1 − ε, 1 + ε)·A)), a scalar tensor.
    pub loss: Tensor,
    /// Probability ratios r = π_θ(a|s) / π_old(a|s), `[N]`.
    pub ratio: Tensor,
    /// ln r, `[N]`.
    pub log_ratio: Tensor,
    /// Fraction of samples with |r − 1| > ε.
    pub clip_fraction: f32,
    /// mean((r − 1) − ln r), the low-variance estimator of KL(π_old ‖ π_θ).
    pub approx_kl: f32,
}

/// The clipped objective over `new_log_prob`, `old_log_prob` and `adv` (all `[N]`).
pub fn clipped_surrogate(
    new_log_prob: &Tensor,
    old_log_prob: &Tensor,
    adv: &Tensor,
    clip: f64,
) -> Result<PolicyLoss> {
    let log_ratio = (new_log_prob - old_log_prob)?;
    let ratio = log_ratio.exp()?;
    let s1 = (&ratio * adv)?;
    let s2 = (ratio.clamp(1.0 - clip, 1.0 + clip)? * adv)?;
    let loss = s1.minimum(&s2)?.mean_all()?.neg()?;
    let r: Vec<f32> = ratio.detach().to_vec1()?;
    let lr: Vec<f32> = log_ratio.detach().to_vec1()?;
    let (clip_fraction, approx_kl) = ratio_diagnostics(&r, &lr, clip);
    Ok(PolicyLoss {
        loss,
        ratio,
        log_ratio,
        clip_fraction,
        approx_kl,
    })
}

/// KL(π_θ ‖ π₀) per sample of two diagonal Gaussians whose log-stds do not depend on the state:
/// Σⱼ [ln σ₀ⱼ − ln σⱼ + (σⱼ² + (μⱼ − μ₀ⱼ)²) / (2σ₀ⱼ²) − ½], for means `[N, A]` and log-stds
/// `[A]`. Returns `[N]`; exactly 0 where both policies are the same bits.
pub fn gaussian_kl(
    mean: &Tensor,
    log_std: &Tensor,
    mean0: &Tensor,
    log_std0: &Tensor,
) -> Result<Tensor> {
    Ok(gaussian_kl_per_dim(mean, log_std, mean0, log_std0)?.sum(1)?)
}

/// Σⱼ wⱼ·KLⱼ per sample, [`gaussian_kl`]'s terms weighted per action component by `weights`
/// (`[A]`): an anchor that holds some components (the torque commands, whose policy gradient
/// is mostly noise) and leaves the others free. Returns `[N]`.
pub fn weighted_gaussian_kl(
    mean: &Tensor,
    log_std: &Tensor,
    mean0: &Tensor,
    log_std0: &Tensor,
    weights: &Tensor,
) -> Result<Tensor> {
    let per_dim = gaussian_kl_per_dim(mean, log_std, mean0, log_std0)?;
    Ok(per_dim.broadcast_mul(weights)?.sum(1)?)
}

/// The per-component terms of [`gaussian_kl`], `[N, A]`.
fn gaussian_kl_per_dim(
    mean: &Tensor,
    log_std: &Tensor,
    mean0: &Tensor,
    log_std0: &Tensor,
) -> Result<Tensor> {
    let two_var0 = ((log_std0 * 2.0)?.exp()? * 2.0)?;
    let per_dim = (((log_std0 - log_std)? + ((log_std * 2.0)?.exp()? / &two_var0)?)? - 0.5)?;
    let shift = (mean - mean0)?.sqr()?.broadcast_div(&two_var0)?;
    Ok(shift.broadcast_add(&per_dim)?)
}

/// (clip fraction, approx-KL) of the probability ratios `r` and their logarithms `log_r`.
pub fn ratio_diagnostics(r: &[f32], log_r: &[f32], clip: f64) -> (f32, f32) {
    let n = r.len().max(1) as f64;
    let clipped = r
        .iter()
        .filter(|&&x| f64::from((x - 1.0).abs()) > clip)
        .count();
    let kl = r
        .iter()
        .zip(log_r)
        .map(|(&x, &l)| f64::from(x - 1.0) - f64::from(l))
        .sum::<f64>()
        / n;
    ((clipped as f64 / n) as f32, kl as f32)
}
