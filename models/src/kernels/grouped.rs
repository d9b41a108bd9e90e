//! A grouped linear layer, `y[g] = x[g] W[g] + b[g]` for G independent weight sets (the channel
//! VAEs), as one custom op: at batch 1 the per-op overhead is the layer's cost, and one op per
//! layer scores four channels for the price of one. Backward per group: `dx = g Wᵀ`,
//! `dW = xᵀ g`, `db = Σ_rows g`.

use candle_core::{bail, CpuStorage, CustomOp3, Layout, Shape, Tensor};

use super::linear::matmul;
use super::{cpu_tensor, f32_slice, with_f32};

/// The op over (x `[G, n, k]`, W `[G, k, o]`, b `[G, 1, o]`); apply it through
/// [`grouped_linear`].
#[derive(Debug, Clone, Copy)]
pub struct GroupedLinearOp;

/// (G, n, k, o) of the operands, or why they do not fit together.
fn dims(name: &str, x: &Shape, w: &Shape, b: &Shape) -> candle_core::Result<[usize; 4]> {
    let ((g, n, k), (g2, k2, o)) = (x.dims3()?, w.dims3()?);
    if g != g2 || k != k2 || b.dims() != [g, 1, o] || o == 0 {
        bail!("{name}: x {x:?}, W {w:?}, b {b:?} do not fit");
    }
    Ok([g, n, k, o])
}

impl CustomOp3 for GroupedLinearOp {
    fn name(&self) -> &'static str {
        "grouped-linear"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sw: &CpuStorage,
        lw: &Layout,
        sb: &CpuStorage,
        lb: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let name = self.name();
        let [g, n, k, o] = dims(name, lx.shape(), lw.shape(), lb.shape())?;
        let (x, w, b) = (
            f32_slice(name, sx, lx)?,
            f32_slice(name, sw, lw)?,
            f32_slice(name, sb, lb)?,
        );
        let mut y: Vec<f32> = Vec::with_capacity(g * n * o);
        for bias in b.chunks_exact(o) {
            for _ in 0..n {
                y.extend_from_slice(bias);
            }
        }
        if n > 0 && k > 0 {
            for ((yg, xg), wg) in y
                .chunks_exact_mut(n * o)
                .zip(x.chunks_exact(n * k))
                .zip(w.chunks_exact(k * o))
            {
                matmul(
                    (n, o, k),
                    yg,
                    (o, 1),
                    true,
                    xg,
                    (k, 1),
                    wg,
                    (o, 1),
                    1.0,
                    true,
                );
            }
        }
        Ok((CpuStorage::F32(y), Shape::from((g, n, o))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        _y: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let name = self.name();
        let [g, n, k, o] = dims(name, x.shape(), w.shape(), b.shape())?;
        let (dx, dw, db) = with_f32(name, x, |x| {
            with_f32(name, w, |w| {
                with_f32(name, grad, |gr| {
                    let mut dx = vec![0f32; g * n * k];
                    let mut dw = vec![0f32; g * k * o];
                    let mut db = vec![0f32; g * o];
                    for i in 0..g {
                        let (xg, wg) = (&x[i * n * k..][..n * k], &w[i * k * o..][..k * o]);
                        let gg = &gr[i * n * o..][..n * o];
                        if n > 0 && k > 0 {
                            // dx [n, k] = g [n, o] · Wᵀ, Wᵀ read through W's strides.
                            let dxg = &mut dx[i * n * k..][..n * k];
                            matmul(
                                (n, k, o),
                                dxg,
                                (k, 1),
                                false,
                                gg,
                                (o, 1),
                                wg,
                                (1, o),
                                1.0,
                                true,
                            );
                            // dW [k, o] = xᵀ [k, n] · g [n, o], xᵀ read through x's strides.
                            let dwg = &mut dw[i * k * o..][..k * o];
                            matmul(
                                (k, o, n),
                                dwg,
                                (o, 1),
                                false,
                                xg,
                                (1, k),
                                gg,
                                (o, 1),
                                1.0,
                                true,
                            );
                        }
                        let dbg = &mut db[i * o..][..o];
                        for row in gg.chunks_exact(o) {
                            dbg.iter_mut().zip(row).for_each(|(d, &v)| *d += v);
                        }
                    }
                    Ok((dx, dw, db))
                })
            })
        })?;
        Ok((
            Some(cpu_tensor(dx, x.shape())?),
            Some(cpu_tensor(dw, w.shape())?),
            Some(cpu_tensor(db, b.shape())?),
        ))
    }
}

/// `x[g] W[g] + b[g]` for x `[G, n, k]`, W `[G, k, o]`, b `[G, 1, o]`, one autograd node.
pub fn grouped_linear(x: &Tensor, w: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, GroupedLinearOp)
}
