//! Layer normalization over the last dimension, `y = (x − μ) / √(σ² + ε) · γ + β`: one pass per
//! row forward, and one backward pass giving dx, dγ and dβ together from
//! `dx = r · (ĝ − mean(ĝ) − x̂ · mean(ĝ ⊙ x̂))`, ĝ = g ⊙ γ, r = 1/√(σ² + ε).

use candle_core::{bail, CpuStorage, CustomOp3, Layout, Shape, Tensor};

use super::{cpu_tensor, f32_slice, rows_of, with_f32};

/// The fused layer-norm op over (x, γ, β); apply it through [`layer_norm`].
#[derive(Debug, Clone, Copy)]
pub struct LayerNormOp {
    /// ε under the square root.
    pub eps: f32,
}

/// (μ, 1/√(σ² + ε)) of one row, σ² the biased variance (as PyTorch and the unfused form).
fn moments(row: &[f32], eps: f32) -> (f32, f32) {
    let n = row.len() as f32;
    let mean = row.iter().sum::<f32>() / n;
    let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
    (mean, 1.0 / (var + eps).sqrt())
}

impl CustomOp3 for LayerNormOp {
    fn name(&self) -> &'static str {
        "fused-layer-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = f32_slice(self.name(), s1, l1)?;
        let gamma = f32_slice(self.name(), s2, l2)?;
        let beta = f32_slice(self.name(), s3, l3)?;
        let (_, d) = rows_of(self.name(), l1.shape())?;
        if gamma.len() != d || beta.len() != d {
            bail!("{}: γ, β must have the last dimension {d}", self.name());
        }
        let mut y = vec![0f32; x.len()];
        for (xr, yr) in x.chunks_exact(d).zip(y.chunks_exact_mut(d)) {
            let (mean, rstd) = moments(xr, self.eps);
            for (((yi, &xi), &g), &b) in yr.iter_mut().zip(xr).zip(gamma).zip(beta) {
                *yi = (xi - mean) * rstd * g + b;
            }
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        _beta: &Tensor,
        _y: &Tensor,
        g: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (_, d) = rows_of(self.name(), x.shape())?;
        let name = self.name();
        let (dx, dgamma, dbeta) = with_f32(name, x, |x| {
            with_f32(name, gamma, |gamma| {
                with_f32(name, g, |g| {
                    let mut dx = vec![0f32; x.len()];
                    let mut dgamma = vec![0f32; d];
                    let mut dbeta = vec![0f32; d];
                    // The row terms are summed in f64: dx is a difference of terms that nearly
                    // cancel when σ² is small against ε (narrow rows), and f32 sums lose it.
                    let mut xhat = vec![0f64; d];
                    let inv_d = 1.0 / d as f64;
                    for ((xr, gr), dr) in x
                        .chunks_exact(d)
                        .zip(g.chunks_exact(d))
                        .zip(dx.chunks_exact_mut(d))
                    {
                        let mean = xr.iter().map(|&v| v as f64).sum::<f64>() * inv_d;
                        let var = xr
                            .iter()
                            .map(|&v| (v as f64 - mean) * (v as f64 - mean))
                            .sum::<f64>()
                            * inv_d;
                        let rstd = 1.0 / (var + self.eps as f64).sqrt();
                        let (mut sum_gh, mut sum_ghx) = (0f64, 0f64);
                        let cols = xhat.iter_mut().zip(xr).zip(gr).zip(gamma);
                        for ((((xh, &xi), &gi), &ga), (dga, dbe)) in
                            cols.zip(dgamma.iter_mut().zip(dbeta.iter_mut()))
                        {
                            *xh = (xi as f64 - mean) * rstd;
                            let gh = gi as f64 * ga as f64;
                            sum_gh += gh;
                            sum_ghx += gh * *xh;
                            *dga += gi * *xh as f32;
                            *dbe += gi;
                        }
                        let (m_gh, m_ghx) = (sum_gh * inv_d, sum_ghx * inv_d);
                        for (((di, &xh), &gi), &ga) in dr.iter_mut().zip(&xhat).zip(gr).zip(gamma) {
                            *di = (rstd * (gi as f64 * ga as f64 - m_gh - xh * m_ghx)) as f32;
                        }
                    }
                    Ok((dx, dgamma, dbeta))
                })
            })
        })?;
        Ok((
            Some(cpu_tensor(dx, x.shape())?),
            Some(cpu_tensor(dgamma, gamma.shape())?),
            Some(cpu_tensor(dbeta, gamma.shape())?),
        ))
    }
}

/// Layer norm of an f32 CPU tensor over its last dimension with γ, β `[d]`, one autograd node.
pub fn layer_norm(
    x: &Tensor,
    gamma: &Tensor,
    beta: &Tensor,
    eps: f64,
) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op3(
        &gamma.contiguous()?,
        &beta.contiguous()?,
        LayerNormOp { eps: eps as f32 },
    )
}
