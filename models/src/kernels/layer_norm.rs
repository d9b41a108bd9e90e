//! Layer normalization over the last dimension, `y = (x − μ) / √(σ² + ε) · γ + β`: one pass per
//! row forward, and one backward pass giving dx, dγ and dβ together from
//! `dx = r · (ĝ − mean(ĝ) − x̂ · mean(ĝ ⊙ x̂))`, ĝ = g ⊙ γ, r = 1/√(σ² + ε).

use candle_core::{bail, CpuStorage, CustomOp3, Layout, Shape, Tensor};

use super::simd::avx2_dispatch;
use super::{cpu_tensor, f32_slice, rows_of, with_f32};

/// The fused layer-norm op over (x, γ, β); apply it through [`layer_norm`].
#[derive(Debug, Clone, Copy)]
pub struct LayerNormOp {
    /// ε under the square root.
    pub eps: f32,
}

/// (μ, 1/√(σ² + ε)) of one row, σ² the biased variance (as PyTorch and the unfused form).
#[inline(always)]
fn moments(row: &[f32], eps: f32) -> (f32, f32) {
    let n = row.len() as f32;
    let mean = row.iter().sum::<f32>() / n;
    let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
    (mean, 1.0 / (var + eps).sqrt())
}

/// Rows advanced side by side in [`forward_rows`].
const LANES: usize = 4;

/// [`moments`] of four rows of equal width, the same arithmetic in the same order (so the same
/// bits): each row's sums still run left to right, but four of those dependent chains advance
/// together, which is what the row sums of a 256-wide row spent their time waiting on.
#[inline(always)]
fn moments4(rows: [&[f32]; LANES], eps: f32) -> [(f32, f32); LANES] {
    let n = rows[0].len() as f32;
    let cols = || rows[0].iter().zip(rows[1]).zip(rows[2]).zip(rows[3]);
    // `Sum for f32` starts from -0.0.
    let mut s = [-0.0f32; LANES];
    for (((&a, &b), &c), &e) in cols() {
        s = [s[0] + a, s[1] + b, s[2] + c, s[3] + e];
    }
    let mean = s.map(|v| v / n);
    let mut q = [-0.0f32; LANES];
    for (((&a, &b), &c), &e) in cols() {
        let dev = [a - mean[0], b - mean[1], c - mean[2], e - mean[3]];
        q = [
            q[0] + dev[0] * dev[0],
            q[1] + dev[1] * dev[1],
            q[2] + dev[2] * dev[2],
            q[3] + dev[3] * dev[3],
        ];
    }
    [0, 1, 2, 3].map(|r| (mean[r], 1.0 / (q[r] / n + eps).sqrt()))
}

/// `y = x̂ · γ + β` of one row from its moments.
#[inline(always)]
fn normalize(yr: &mut [f32], xr: &[f32], (mean, rstd): (f32, f32), gamma: &[f32], beta: &[f32]) {
    for (((yi, &xi), &g), &b) in yr.iter_mut().zip(xr).zip(gamma).zip(beta) {
        *yi = (xi - mean) * rstd * g + b;
    }
}

avx2_dispatch! {
    /// The forward over every `d`-wide row of `x` (d = γ's width), four rows at a time.
    pub(crate) fn forward_rows(y: &mut [f32], x: &[f32], gamma: &[f32], beta: &[f32], eps: f32) {
        let d = gamma.len();
        if d == 0 {
            return;
        }
        let mut ys = y.chunks_exact_mut(LANES * d);
        let mut xs = x.chunks_exact(LANES * d);
        for (yg, xg) in (&mut ys).zip(&mut xs) {
            let (x0, rest) = xg.split_at(d);
            let (x1, rest) = rest.split_at(d);
            let (x2, x3) = rest.split_at(d);
            let m = moments4([x0, x1, x2, x3], eps);
            for ((yr, xr), m) in yg.chunks_exact_mut(d).zip(xg.chunks_exact(d)).zip(m) {
                normalize(yr, xr, m, gamma, beta);
            }
        }
        let rows = ys.into_remainder().chunks_exact_mut(d).zip(xs.remainder().chunks_exact(d));
        for (yr, xr) in rows {
            normalize(yr, xr, moments(xr, eps), gamma, beta);
        }
    }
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
        forward_rows(&mut y, x, gamma, beta, self.eps);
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
