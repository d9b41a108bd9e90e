//! Row softmax over the last dimension (attention weights), max-shifted like
//! `candle_nn::ops::softmax` ([`vmath::softmax_row`]), backward `dx = y ⊙ (g − Σ g ⊙ y)` in
//! one pass per row.

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};

use super::simd::avx2_dispatch;
use super::{cpu_tensor, f32_slice, rows_of, vmath, with_f32};

/// Rows advanced side by side in [`softmax_rows`].
const LANES: usize = 4;

avx2_dispatch! {
    /// [`vmath::softmax_row`] of every `d`-wide row of `x`, in place, with the same arithmetic in
    /// the same order, so the same bits. A row's max and sum run left to right, a chain of
    /// dependent operations; here four rows advance together, so four independent chains share
    /// the time one took (the scores of the paper preset's attention spent ~2/3 of their softmax
    /// waiting on those chains).
    pub(crate) fn softmax_rows(x: &mut [f32], d: usize) {
        if d == 0 {
            return;
        }
        let mut groups = x.chunks_exact_mut(LANES * d);
        for group in &mut groups {
            let (r0, rest) = group.split_at_mut(d);
            let (r1, rest) = rest.split_at_mut(d);
            let (r2, r3) = rest.split_at_mut(d);
            let mut rows = [r0, r1, r2, r3];
            // softmax_row's folds: max from -inf, the sum from +0.
            let mut max = [f32::NEG_INFINITY; LANES];
            let mut sum = [0.0f32; LANES];
            for (((&a, &b), &c), &e) in rows[0].iter().zip(&*rows[1]).zip(&*rows[2]).zip(&*rows[3]) {
                max = [max[0].max(a), max[1].max(b), max[2].max(c), max[3].max(e)];
            }
            for (row, &m) in rows.iter_mut().zip(&max) {
                row.iter_mut().for_each(|v| *v = vmath::exp(*v - m));
            }
            for (((&a, &b), &c), &e) in rows[0].iter().zip(&*rows[1]).zip(&*rows[2]).zip(&*rows[3]) {
                sum = [sum[0] + a, sum[1] + b, sum[2] + c, sum[3] + e];
            }
            for (row, &s) in rows.iter_mut().zip(&sum) {
                let inv = 1.0 / s;
                row.iter_mut().for_each(|v| *v *= inv);
            }
        }
        groups
            .into_remainder()
            .chunks_exact_mut(d)
            .for_each(vmath::softmax_row);
    }
}

/// The fused softmax op; apply it through [`softmax_last`].
#[derive(Debug, Clone, Copy)]
pub struct SoftmaxLast;

impl CustomOp1 for SoftmaxLast {
    fn name(&self) -> &'static str {
        "fused-softmax-last"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = f32_slice(self.name(), s, l)?;
        let (_, d) = rows_of(self.name(), l.shape())?;
        let mut y = x.to_vec();
        softmax_rows(&mut y, d);
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, _x: &Tensor, y: &Tensor, g: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let (_, d) = rows_of(self.name(), y.shape())?;
        let dx = with_f32(self.name(), y, |y| {
            with_f32(self.name(), g, |g| {
                let mut dx = vec![0f32; y.len()];
                for ((yr, gr), dr) in y
                    .chunks_exact(d)
                    .zip(g.chunks_exact(d))
                    .zip(dx.chunks_exact_mut(d))
                {
                    let dot: f32 = yr.iter().zip(gr).map(|(a, b)| a * b).sum();
                    for ((di, &yi), &gi) in dr.iter_mut().zip(yr).zip(gr) {
                        *di = yi * (gi - dot);
                    }
                }
                Ok(dx)
            })
        })?;
        Ok(Some(cpu_tensor(dx, y.shape())?))
    }
}

/// Softmax over the last dimension of an f32 CPU tensor, one autograd node.
pub fn softmax_last(x: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op1(SoftmaxLast)
}
