//! The fixed-memory runtime's matrix product, `y = b + x · w`, `x` strided row-major and `w`
//! packed in 16-column panels ([`Panels`]: the weights once at init, an attention head's keys
//! and values into a workspace buffer), written into a buffer the caller owns. No allocation
//! and no threads: `gemm` (the crate the training path uses) allocates its packing buffers and
//! a flag vector on every blocked call, which is what a fixed-memory decision cannot do.
//!
//! Every output element is computed the same way whatever tile it falls in: the bias (or 0),
//! then `x[i, 0]·w[0, j]`, `x[i, 1]·w[1, j]`, … added in `k` order, each product rounded before
//! its sum (Rust never contracts `a * b + c` into an FMA). So the result does not depend on the
//! tiling, on the AVX2 or baseline build of the loop ([`avx2_dispatch`]) or on the CPU. It is
//! not the training path's bits (`gemm` sums in its own blocked order with FMA): the parity
//! tests hold the two within a tolerance (MOD-030).

use crate::fixed_memory::WorkspaceError;
use crate::kernels::simd::avx2_dispatch;

/// Rows per register tile.
const MR: usize = 4;
/// Columns per register tile and per panel of a packed right operand: two 8-wide AVX
/// registers per row, 8 accumulators in all.
pub const NR: usize = 16;

/// One strided row-major operand: element `(r, c)` at `data[r * ld + c]`.
#[derive(Debug, Clone, Copy)]
pub struct Operand<'a> {
    /// The buffer the operand lies in.
    pub data: &'a [f32],
    /// Elements from one row to the next.
    pub ld: usize,
}

/// A right operand `[depth, cols]` packed in 16-column panels: panel `p` holds, for each
/// `k < depth`, the 16 values `(k, 16p .. 16p + 16)` side by side (zeros past `cols`). A panel
/// is read front to back, where the row-major weight's panel rows lay a row apart (4 KB for a
/// 1024-wide layer, so the L1 sets a panel maps to could not hold it).
#[derive(Debug, Clone, Copy)]
pub struct Panels<'a> {
    /// The packed values, [`packed_len`] of them.
    pub data: &'a [f32],
    /// Rows (the product's depth).
    pub depth: usize,
    /// Columns.
    pub cols: usize,
}

/// Values a `[depth, cols]` operand takes packed.
pub fn packed_len(depth: usize, cols: usize) -> usize {
    cols.div_ceil(NR) * NR * depth
}

/// Whether a buffer of `len` elements holds a `rows × cols` operand with row stride `ld`.
fn holds(len: usize, rows: usize, cols: usize, ld: usize) -> bool {
    if rows == 0 || cols == 0 {
        return true;
    }
    (rows - 1)
        .checked_mul(ld)
        .and_then(|a| a.checked_add(cols))
        .is_some_and(|end| end <= len && cols <= ld)
}

fn need(rows: usize, cols: usize, ld: usize) -> usize {
    rows.saturating_sub(1) * ld + cols
}

/// Packs `src` `[depth, cols]` (or, `transposed`, the transpose of `src` `[cols, depth]`) into
/// `dst` as [`Panels`].
pub fn pack(
    op: &'static str,
    dst: &mut [f32],
    src: Operand<'_>,
    (depth, cols): (usize, usize),
    transposed: bool,
) -> Result<(), WorkspaceError> {
    let (rows, width) = if transposed {
        (cols, depth)
    } else {
        (depth, cols)
    };
    if !holds(src.data.len(), rows, width, src.ld) {
        return Err(WorkspaceError::new(
            op,
            need(rows, width, src.ld),
            src.data.len(),
        ));
    }
    let len = packed_len(depth, cols);
    let have = dst.len();
    let dst = dst
        .get_mut(..len)
        .ok_or(WorkspaceError::new(op, len, have))?;
    for (p, panel) in dst.chunks_exact_mut(NR * depth.max(1)).enumerate() {
        for (kk, row) in panel.chunks_exact_mut(NR).enumerate().take(depth) {
            for (c, v) in row.iter_mut().enumerate() {
                let j = p * NR + c;
                *v = match (j < cols, transposed) {
                    (false, _) => 0.0,
                    (true, false) => src.data[kk * src.ld + j],
                    (true, true) => src.data[j * src.ld + kk],
                };
            }
        }
    }
    Ok(())
}

/// `y[i, j] = bias[j] + Σₖ x[i, k] · w[k, j]` for `i < n`, `j < w.cols`, `k < w.depth` (bias
/// 0 when `None`), `y` with row stride `ldy`. An operand its buffer cannot hold is a
/// [`WorkspaceError`], checked before any element is written.
pub fn matmul(
    op: &'static str,
    n: usize,
    y: &mut [f32],
    ldy: usize,
    x: Operand<'_>,
    w: Panels<'_>,
    bias: Option<&[f32]>,
) -> Result<(), WorkspaceError> {
    let (depth, o) = (w.depth, w.cols);
    if !holds(y.len(), n, o, ldy) {
        return Err(WorkspaceError::new(op, need(n, o, ldy), y.len()));
    }
    if !holds(x.data.len(), n, depth, x.ld) {
        return Err(WorkspaceError::new(op, need(n, depth, x.ld), x.data.len()));
    }
    if w.data.len() < packed_len(depth, o) {
        return Err(WorkspaceError::new(op, packed_len(depth, o), w.data.len()));
    }
    if let Some(b) = bias {
        if b.len() < o {
            return Err(WorkspaceError::new(op, o, b.len()));
        }
    }
    if n > 0 && o > 0 && depth == 0 {
        // An empty product: the bias alone (no panel to walk).
        for row in 0..n {
            let out = &mut y[row * ldy..row * ldy + o];
            match bias {
                Some(b) => out.copy_from_slice(&b[..o]),
                None => out.fill(0.0),
            }
        }
    } else if n > 0 && o > 0 {
        tiles(y, ldy, x.data, x.ld, w.data, bias, n, depth, o);
    }
    Ok(())
}

avx2_dispatch! {
    /// The tile loop: panels of `w` outermost (a panel of `depth` × 16 values stays in L1
    /// while every row tile of `x` streams past it), 4-row tiles inside.
    #[allow(clippy::too_many_arguments)]
    fn tiles(
        y: &mut [f32],
        ldy: usize,
        x: &[f32],
        ldx: usize,
        w: &[f32],
        bias: Option<&[f32]>,
        n: usize,
        depth: usize,
        o: usize,
    ) {
        for (p, panel) in w.chunks_exact(NR * depth.max(1)).take(o.div_ceil(NR)).enumerate() {
            let j0 = p * NR;
            let cols = NR.min(o - j0);
            let mut i0 = 0;
            while i0 < n {
                let at = Tile { i0, j0, cols, depth };
                match MR.min(n - i0) {
                    4 => tile::<4>(y, ldy, x, ldx, panel, bias, at),
                    3 => tile::<3>(y, ldy, x, ldx, panel, bias, at),
                    2 => tile::<2>(y, ldy, x, ldx, panel, bias, at),
                    _ => tile::<1>(y, ldy, x, ldx, panel, bias, at),
                }
                i0 += MR;
            }
        }
    }
}

/// Where a tile starts, how many of its 16 columns are real, and how deep the product is.
#[derive(Clone, Copy)]
struct Tile {
    i0: usize,
    j0: usize,
    cols: usize,
    depth: usize,
}

/// An `M × 16` tile held in registers through the whole depth; the columns past `cols` are the
/// panel's zero padding, computed and not stored. In bounds by [`matmul`]'s checks.
#[inline(always)]
fn tile<const M: usize>(
    y: &mut [f32],
    ldy: usize,
    x: &[f32],
    ldx: usize,
    panel: &[f32],
    bias: Option<&[f32]>,
    Tile {
        i0,
        j0,
        cols,
        depth,
    }: Tile,
) {
    let mut acc = [[0.0f32; NR]; M];
    if let Some(b) = bias {
        for row in acc.iter_mut() {
            row[..cols].copy_from_slice(&b[j0..j0 + cols]);
        }
    }
    let xs: [&[f32]; M] = std::array::from_fn(|r| &x[(i0 + r) * ldx..(i0 + r) * ldx + depth]);
    for (kk, wr) in panel.chunks_exact(NR).take(depth).enumerate() {
        let wr: &[f32; NR] = wr.try_into().unwrap_or(&[0.0; NR]);
        for (row, xr) in acc.iter_mut().zip(&xs) {
            let xv = xr[kk];
            for (a, &wv) in row.iter_mut().zip(wr) {
                *a += xv * wv;
            }
        }
    }
    for (r, row) in acc.iter().enumerate() {
        let start = (i0 + r) * ldy + j0;
        y[start..start + cols].copy_from_slice(&row[..cols]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The product in f64, the same operands.
    fn reference(n: usize, k: usize, o: usize, x: &[f32], w: &[f32], b: &[f32]) -> Vec<f64> {
        let mut y = vec![0.0f64; n * o];
        for i in 0..n {
            for j in 0..o {
                let mut s = f64::from(b[j]);
                for kk in 0..k {
                    s += f64::from(x[i * k + kk]) * f64::from(w[kk * o + j]);
                }
                y[i * o + j] = s;
            }
        }
        y
    }

    fn values(len: usize, seed: u32) -> Vec<f32> {
        (0..len)
            .map(|i| (((i as u32).wrapping_mul(2_654_435_761) ^ seed) % 2001) as f32 / 1000.0 - 1.0)
            .collect()
    }

    /// MOD-030: every tile shape (4, 3, 2, 1 rows; 16 and fewer columns) computes the product;
    /// AVX2 and baseline builds give the same bits.
    #[test]
    fn mod_030_matmul_matches_the_f64_product_on_every_tile_shape() {
        for &(n, k, o) in &[
            (1, 1, 1),
            (5, 7, 33),
            (4, 16, 16),
            (7, 64, 6),
            (186, 32, 50),
        ] {
            let (x, w, b) = (values(n * k, 1), values(k * o, 2), values(o, 3));
            let mut y = vec![0.0f32; n * o];
            let mut packed = vec![0.0f32; packed_len(k, o)];
            pack(
                "test",
                &mut packed,
                Operand { data: &w, ld: o },
                (k, o),
                false,
            )
            .expect("fits");
            let xo = Operand { data: &x, ld: k };
            let wo = Panels {
                data: &packed,
                depth: k,
                cols: o,
            };
            matmul("test", n, &mut y, o, xo, wo, Some(&b)).expect("sized to fit");
            for (got, want) in y.iter().zip(reference(n, k, o, &x, &w, &b)) {
                assert!(
                    (f64::from(*got) - want).abs() <= 1e-5 * (1.0 + k as f64),
                    "{n}x{k}x{o}"
                );
            }
            let mut base = vec![0.0f32; n * o];
            crate::kernels::simd::without_avx2(|| {
                matmul("test", n, &mut base, o, xo, wo, Some(&b)).expect("sized to fit")
            });
            assert_eq!(
                y.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                base.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            );
        }
    }

    /// MOD-030: packing the transpose of `[cols, depth]` gives the product with that
    /// transpose (the attention's keys).
    #[test]
    fn mod_030_a_transposed_pack_multiplies_by_the_transpose() {
        let (n, k, o) = (3, 5, 18);
        let (x, kt) = (values(n * k, 4), values(o * k, 5));
        let mut w = vec![0.0f32; k * o];
        for j in 0..o {
            for kk in 0..k {
                w[kk * o + j] = kt[j * k + kk];
            }
        }
        let mut packed = vec![0.0f32; packed_len(k, o)];
        pack("t", &mut packed, Operand { data: &kt, ld: k }, (k, o), true).expect("fits");
        let mut y = vec![0.0f32; n * o];
        let wo = Panels {
            data: &packed,
            depth: k,
            cols: o,
        };
        matmul("t", n, &mut y, o, Operand { data: &x, ld: k }, wo, None).expect("fits");
        for (got, want) in y.iter().zip(reference(n, k, o, &x, &w, &vec![0.0; o])) {
            assert!((f64::from(*got) - want).abs() <= 1e-5);
        }
    }

    /// MOD-031: an operand its buffer cannot hold is a typed error and nothing is written.
    #[test]
    fn mod_031_an_undersized_operand_is_a_workspace_error() {
        let (x, w) = (values(12, 1), values(12, 2));
        let mut packed = vec![0.0f32; packed_len(4, 3)];
        pack(
            "probe",
            &mut packed,
            Operand { data: &w, ld: 3 },
            (4, 3),
            false,
        )
        .expect("fits");
        let mut y = vec![7.0f32; 8];
        let err = matmul(
            "probe",
            3,
            &mut y,
            3,
            Operand { data: &x, ld: 4 },
            Panels {
                data: &packed,
                depth: 4,
                cols: 3,
            },
            None,
        )
        .expect_err("y holds 8 of 9");
        assert_eq!((err.op, err.need, err.have), ("probe", 9, 8));
        assert!(y.iter().all(|&v| v == 7.0));
        let err = pack(
            "short",
            &mut [0.0; 10],
            Operand { data: &w, ld: 3 },
            (4, 3),
            false,
        )
        .expect_err("16 · 4 packed values");
        assert_eq!((err.need, err.have), (64, 10));
    }
}
