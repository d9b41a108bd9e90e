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

/// The same product with the weight stored transposed, (x `[n, k]`, Wᵀ `[k, o]`, b `[o]`), for
/// inference; apply it through [`linear_transposed`]. `gemm` multiplies with the weight as its
/// left operand, and reads a column-major one in place where it packs a row-major one on every
/// call (a third of the small preset's linear time): the same products in the same order, so
/// the same bits, for the products [`transposed_keeps_bits`] admits (KER-015). No backward:
/// inference parameters are not differentiated.
#[derive(Debug, Clone, Copy)]
pub struct LinearTransposedOp;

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
    // The bounds gemm's pointers rely on, checked in every build: the callers size each buffer
    // from the same dims they pass here, so a failure is a bug in this module, and it must be a
    // panic (caught at the C ABI) rather than a read or write out of bounds.
    assert!(
        fits(dst.len(), (m, n), (dst_rs, dst_cs))
            && fits(lhs.len(), (m, k), (lhs_rs, lhs_cs))
            && fits(rhs.len(), (k, n), (rhs_rs, rhs_cs)),
        "matmul operands do not hold ({m}, {n}, {k}) at their strides"
    );
    // SAFETY: every element gemm forms lies within its slice (the assert above); `dst` does not
    // alias `lhs` or `rhs` (a `&mut` borrow).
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

/// Whether a buffer of `len` elements holds a `rows × cols` operand at strides `(rs, cs)`:
/// its last element, `(rows − 1)·rs + (cols − 1)·cs`, lies inside (an empty operand always fits;
/// an offset that overflows never does).
fn fits(len: usize, (rows, cols): (usize, usize), (rs, cs): (usize, usize)) -> bool {
    if rows == 0 || cols == 0 {
        return true;
    }
    (rows - 1)
        .checked_mul(rs)
        .zip((cols - 1).checked_mul(cs))
        .and_then(|(a, b)| a.checked_add(b))
        .is_some_and(|last| last < len)
}

/// `y [n, o] = x Wᵀ + b` with W given as its `(rs, cs)` strides over `[o, k]` (`(k, 1)` stored
/// `[o, k]`, `(1, o)` stored transposed): the bias preloaded, one GEMM accumulating onto it.
fn forward(
    name: &str,
    [(sx, lx), (sw, lw), (sb, lb)]: [(&CpuStorage, &Layout); 3],
    transposed: bool,
) -> candle_core::Result<(CpuStorage, Shape)> {
    let (x, w, b) = (
        f32_slice(name, sx, lx)?,
        f32_slice(name, sw, lw)?,
        f32_slice(name, sb, lb)?,
    );
    let (n, k) = lx.shape().dims2()?;
    let (o, k2) = match (lw.shape().dims2()?, transposed) {
        ((o, k2), false) => (o, k2),
        ((k2, o), true) => (o, k2),
    };
    if k != k2 || b.len() != o || o == 0 {
        bail!(
            "{name}: x {:?}, W {:?}, b {:?} do not fit",
            lx.shape(),
            lw.shape(),
            lb.shape()
        );
    }
    let mut y: Vec<f32> = Vec::with_capacity(n * o);
    for _ in 0..n {
        y.extend_from_slice(b);
    }
    // W as the right operand `[k, o]`: element (k_i, o_j) is W[o_j][k_i].
    let w_strides = if transposed { (o, 1) } else { (1, k) };
    if n > 0 && k > 0 {
        matmul(
            (n, o, k),
            &mut y,
            (o, 1),
            true,
            x,
            (k, 1),
            w,
            w_strides,
            1.0,
            true,
        );
    }
    Ok((CpuStorage::F32(y), Shape::from((n, o))))
}

impl CustomOp3 for LinearTransposedOp {
    fn name(&self) -> &'static str {
        "fused-linear-transposed"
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
        forward(self.name(), [(s1, l1), (s2, l2), (s3, l3)], true)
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
        forward(self.name(), [(s1, l1), (s2, l2), (s3, l3)], false)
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
    let o = w.dim(0)?;
    apply(x, w, b, o, LinearOp)
}

/// [`linear`] with the weight given transposed, `wt` `[k, o]` (see [`LinearTransposedOp`]).
/// The same bits as [`linear`] only where [`transposed_keeps_bits`] says so: inference goes
/// through [`linear_inference`], which checks.
pub fn linear_transposed(x: &Tensor, wt: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    let o = wt.dim(1)?;
    apply(x, wt, b, o, LinearTransposedOp)
}

/// Whether an `[n, k] → [n, o]` product takes the same path through `gemm` (0.19) with the
/// weight stored `[in, out]` as with `[out, in]`, and so gives the same bits. `gemm` sends
/// small products to kernels of their own chosen by the operands' layout: a single row or
/// output (matrix-vector loops that sum in another order per layout), `k ≤ 2`, and, for the
/// `[out, in]` layout only, products of at most 16 × 16 outputs. Everything larger takes the
/// blocked path whatever the layout (KER-015 tries the boundaries, so a `gemm` that moves them
/// fails it).
pub fn transposed_keeps_bits(n: usize, k: usize, o: usize) -> bool {
    n >= 2 && o >= 2 && k > 2 && n * o > 16 * 16
}

/// The inference linear layer: `x Wᵀ + b` from the transposed copy `wt` `[k, o]` where that
/// gives [`linear`]'s bits ([`transposed_keeps_bits`]: the token-wise layers of the encoders),
/// from `w` `[o, k]` elsewhere (the batch-1 heads, which `gemm` does not repack anyway).
pub fn linear_inference(
    x: &Tensor,
    w: &Tensor,
    wt: &Tensor,
    b: &Tensor,
) -> candle_core::Result<Tensor> {
    let (o, k) = w.dims2()?;
    let n = x.elem_count() / k.max(1);
    if transposed_keeps_bits(n, k, o) {
        linear_transposed(x, wt, b)
    } else {
        linear(x, w, b)
    }
}

/// `op` over x flattened to `[n, k]`, the result reshaped to x's leading dimensions and `o`.
fn apply(
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    o: usize,
    op: impl CustomOp3 + Send + Sync + 'static,
) -> candle_core::Result<Tensor> {
    let dims = x.dims();
    let Some((&k, lead)) = dims.split_last() else {
        bail!("fused-linear: x must have at least one dimension");
    };
    let n: usize = lead.iter().product();
    let y = x
        .contiguous()?
        .reshape((n, k))?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, op)?;
    let mut out = lead.to_vec();
    out.push(o);
    y.reshape(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// KER-016: the GEMM's operand check admits exactly the buffers that hold the operand at its
    /// strides: the last element inside, empty operands always, overflowing offsets never; and a
    /// product whose buffer is one element short panics instead of reading past it.
    #[test]
    fn ker_016_matmul_checks_its_operands_in_every_build() {
        assert!(fits(6, (2, 3), (3, 1)));
        assert!(!fits(5, (2, 3), (3, 1)));
        assert!(fits(6, (2, 3), (1, 2)), "a transposed view of the same 6");
        assert!(fits(0, (0, 3), (3, 1)) && fits(0, (4, 0), (1, 1)));
        assert!(!fits(usize::MAX, (usize::MAX, 2), (usize::MAX, 1)));
        let lhs = [1.0f32; 6];
        // [2, 3] · [3, 2] into [2, 2], the right operand given by `rhs`.
        let product = |rhs: &[f32]| {
            let mut dst = [0.0f32; 4];
            matmul(
                (2, 2, 3),
                &mut dst,
                (2, 1),
                false,
                &lhs,
                (3, 1),
                rhs,
                (2, 1),
                1.0,
                false,
            );
            dst
        };
        let short = std::panic::catch_unwind(|| product(&[1.0f32; 5]));
        assert!(
            short.is_err(),
            "a 3×2 right operand needs 6 elements, not 5"
        );
        let dst = product(&[1.0f32; 6]);
        assert_eq!(dst, [3.0; 4]);
    }
}
