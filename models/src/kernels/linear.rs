//! Linear layer `y = x Wᵀ + b` on the `gemm` crate candle itself uses, with the bias folded into
//! the GEMM's accumulator and Wᵀ read through strides (no transpose copy). Backward: three
//! GEMM-shaped products, `dx = g W`, `dW = gᵀ x` (strided, again no copy) and `db = Σ_rows g`.

use candle_core::{bail, CpuStorage, CustomOp3, Layout, Shape, Tensor};
use gemm::Parallelism;

use super::{cpu_tensor, f32_slice, with_f32};

/// Below this many multiply-adds a GEMM runs on one thread: splitting costs more than it saves
/// (at batch 1 the ViT's matrices are all below it).
const PARALLEL_MIN_MACS: usize = 1 << 20;

/// The fused linear op over (x `[n, k]`, W `[o, k]`, b `[o]`); apply it through [`linear`].
#[derive(Debug, Clone, Copy)]
pub struct LinearOp;

/// `dst[m×n] = (read_dst ? dst : 0) + scale · lhs[m×k] · rhs[k×n]`, each operand given by its
/// row and column strides (elements). `may_thread`: split over candle's threads when the product
/// is large enough; callers already running in parallel (one attention head per job) pass false.
#[allow(clippy::too_many_arguments)]
pub(super) fn matmul(
    (m, n, k): (usize, usize, usize),
    dst: &mut [f32],
    (dst_rs, dst_cs): (usize, usize),
    read_dst: bool,
    lhs: &[f32],
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: &[f32],
    (rhs_rs, rhs_cs): (usize, usize),
    scale: f32,
    may_thread: bool,
) {
    let threads = super::gemm_threads();
    let par = if may_thread && threads > 1 && m * n * k >= PARALLEL_MIN_MACS {
        Parallelism::Rayon(threads)
    } else {
        Parallelism::None
    };
    // SAFETY: the callers pass slices of exactly m×n, m×k and k×n elements laid out by the given
    // strides (checked by `debug_assert`s below and by the shape checks in `cpu_fwd`), so every
    // pointer gemm forms stays in bounds; `dst` does not alias `lhs` or `rhs` (a `&mut` borrow).
    debug_assert!(m * n == 0 || dst.len() > (m - 1) * dst_rs + (n - 1) * dst_cs);
    debug_assert!(m * k == 0 || lhs.len() > (m - 1) * lhs_rs + (k - 1) * lhs_cs);
    debug_assert!(k * n == 0 || rhs.len() > (k - 1) * rhs_rs + (n - 1) * rhs_cs);
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            dst_cs as isize,
            dst_rs as isize,
            read_dst,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            1.0,
            scale,
            false,
            false,
            false,
            par,
        );
    }
}

impl CustomOp3 for LinearOp {
    fn name(&self) -> &'static str {
        "fused-linear"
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
        let w = f32_slice(self.name(), s2, l2)?;
        let b = f32_slice(self.name(), s3, l3)?;
        let ((n, k), (o, k2)) = (l1.shape().dims2()?, l2.shape().dims2()?);
        if k != k2 || b.len() != o || o == 0 {
            bail!(
                "{}: x {:?}, W {:?}, b {:?} do not fit",
                self.name(),
                l1.shape(),
                l2.shape(),
                l3.shape()
            );
        }
        let mut y: Vec<f32> = Vec::with_capacity(n * o);
        for _ in 0..n {
            y.extend_from_slice(b);
        }
        if n > 0 && k > 0 {
            matmul(
                (n, o, k),
                &mut y,
                (o, 1),
                true,
                x,
                (k, 1),
                w,
                (1, k),
                1.0,
                true,
            );
        }
        Ok((CpuStorage::F32(y), Shape::from((n, o))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _y: &Tensor,
        g: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let ((n, k), (o, _)) = (x.dims2()?, w.dims2()?);
        let name = self.name();
        let (dx, dw, db) = with_f32(name, x, |x| {
            with_f32(name, w, |w| {
                with_f32(name, g, |g| {
                    let mut dx = vec![0f32; n * k];
                    let mut dw = vec![0f32; o * k];
                    let mut db = vec![0f32; o];
                    if n > 0 && k > 0 {
                        matmul(
                            (n, k, o),
                            &mut dx,
                            (k, 1),
                            false,
                            g,
                            (o, 1),
                            w,
                            (k, 1),
                            1.0,
                            true,
                        );
                        matmul(
                            (o, k, n),
                            &mut dw,
                            (k, 1),
                            false,
                            g,
                            (1, o),
                            x,
                            (k, 1),
                            1.0,
                            true,
                        );
                    }
                    for row in g.chunks_exact(o) {
                        db.iter_mut().zip(row).for_each(|(d, &v)| *d += v);
                    }
                    Ok((dx, dw, db))
                })
            })
        })?;
        Ok((
            Some(cpu_tensor(dx, x.shape())?),
            Some(cpu_tensor(dw, w.shape())?),
            Some(cpu_tensor(db, &Shape::from(o))?),
        ))
    }
}

/// `x Wᵀ + b` over the last dimension of an f32 CPU tensor (any leading dimensions), W `[o, k]`,
/// b `[o]`, one autograd node.
pub fn linear(x: &Tensor, w: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    let dims = x.dims();
    let Some((&k, lead)) = dims.split_last() else {
        bail!("fused-linear: x must have at least one dimension");
    };
    let n: usize = lead.iter().product();
    let o = w.dim(0)?;
    let y =
        x.contiguous()?
            .reshape((n, k))?
            .apply_op3(&w.contiguous()?, &b.contiguous()?, LinearOp)?;
    let mut out = lead.to_vec();
    out.push(o);
    y.reshape(out)
}
