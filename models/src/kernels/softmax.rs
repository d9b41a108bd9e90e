//! Row softmax over the last dimension (attention weights), max-shifted like
//! `candle_nn::ops::softmax` ([`vmath::softmax_row`]), backward `dx = y ⊙ (g − Σ g ⊙ y)` in
//! one pass per row.

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};

use super::{cpu_tensor, f32_slice, rows_of, vmath, with_f32};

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
        y.chunks_exact_mut(d).for_each(vmath::softmax_row);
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
