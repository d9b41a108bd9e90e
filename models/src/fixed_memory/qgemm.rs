//! The fixed-memory runtime's 8-bit product (the paper's INT8 row): `y = b + x · w` with `w`
//! quantized once at init to int8 per output column (symmetric, scale `max|w| / 127`) and each
//! row of `x` quantized as it is read (symmetric, scale `max|x| / 127`), the products summed in
//! i32 and scaled back to f32 once per element:
//!
//! `y[i, j] = b[j] + (s_x[i] · s_w[j]) · Σₖ q_x[i, k] · q_w[k, j]`
//!
//! The sum is an integer, exact in any order, so the AVX-VNNI build (`vpdpbusd`: 32 products
//! and their sum per instruction, against 8 products for the f32 path's separate multiply and
//! add) and the portable loop give the same bits (MOD-035). `vpdpbusd` multiplies unsigned by
//! signed bytes, so a row goes in as `q_x + 128` and `128 · Σₖ q_w[k, j]` (kept per column) comes
//! off again. A row tile is quantized once into a stack buffer and multiplied by every panel, so
//! nothing is allocated. Without AVX-VNNI the portable loop runs, slower than the f32 path.

use std::sync::OnceLock;

use crate::fixed_memory::WorkspaceError;
use crate::kernels::simd::{avx2_dispatch, avx2_in_use};

/// Rows per tile.
const MR: usize = 4;
/// Columns per panel.
pub const NR: usize = 16;
/// Depth values per group (one `vpdpbusd` lane sums four products).
const KG: usize = 4;
/// The deepest product a row tile's stack buffer holds (deeper layers stay f32).
pub const MAX_DEPTH: usize = 2048;
/// The largest quantized magnitude (symmetric: −127 ..= 127).
const QMAX: f32 = 127.0;
/// The offset that makes a quantized activation an unsigned byte (1 ..= 255).
const OFFSET: i32 = 128;

/// Whether the VNNI tile runs: AVX-VNNI on this CPU and the vector kernels not forced to their
/// baseline ([`crate::kernels::simd::without_avx2`]).
fn vnni_in_use() -> bool {
    static HAS_VNNI: OnceLock<bool> = OnceLock::new();
    #[cfg(target_arch = "x86_64")]
    let has = *HAS_VNNI.get_or_init(|| std::is_x86_feature_detected!("avxvnni"));
    #[cfg(not(target_arch = "x86_64"))]
    let has = *HAS_VNNI.get_or_init(|| false);
    has && avx2_in_use()
}

/// Bytes a `[depth, cols]` weight takes packed: per 16-column panel and per group of four rows
/// `k .. k + 4`, each column's four values side by side (zeros past `cols` and past the depth).
pub fn packed_bytes(depth: usize, cols: usize) -> usize {
    cols.div_ceil(NR) * NR * depth.div_ceil(KG) * KG
}

/// An int8 right operand: the packed values, one scale and one sum of the quantized values per
/// column.
#[derive(Debug, Clone, Copy)]
pub struct QPanels<'a> {
    /// [`packed_bytes`] values.
    pub data: &'a [i8],
    /// Per column, `max|w[.., j]| / 127`.
    pub scale: &'a [f32],
    /// Per column, `Σₖ q_w[k, j]`.
    pub colsum: &'a [i32],
    /// Rows (the product's depth).
    pub depth: usize,
    /// Columns.
    pub cols: usize,
}

/// Quantizes `w` `[depth, cols]` given transposed (`wt[j * depth + k]`, candle's `[out, in]`)
/// into `data` ([`packed_bytes`] of them), `scale` and `colsum` (`cols` of each). A zero column
/// has scale 0 and quantizes to zeros.
pub fn quantize_weights(
    op: &'static str,
    wt: &[f32],
    (depth, cols): (usize, usize),
    data: &mut [i8],
    scale: &mut [f32],
    colsum: &mut [i32],
) -> Result<(), WorkspaceError> {
    if wt.len() < depth * cols {
        return Err(WorkspaceError::new(op, depth * cols, wt.len()));
    }
    if data.len() < packed_bytes(depth, cols) {
        return Err(WorkspaceError::new(
            op,
            packed_bytes(depth, cols),
            data.len(),
        ));
    }
    if scale.len() < cols || colsum.len() < cols {
        return Err(WorkspaceError::new(op, cols, scale.len().min(colsum.len())));
    }
    data.fill(0);
    let groups = depth.div_ceil(KG);
    for j in 0..cols {
        let col = &wt[j * depth..(j + 1) * depth];
        let amax = col.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        scale[j] = amax / QMAX;
        let inv = if amax > 0.0 { QMAX / amax } else { 0.0 };
        let (p, c) = (j / NR, j % NR);
        colsum[j] = 0;
        for (k, &v) in col.iter().enumerate() {
            let q = (v * inv).round().clamp(-QMAX, QMAX) as i8;
            data[(p * groups + k / KG) * KG * NR + KG * c + k % KG] = q;
            colsum[j] += i32::from(q);
        }
    }
    Ok(())
}

/// `y[i, j] = bias[j] + (s_x[i] · s_w[j]) · Σₖ q_x[i, k] · q_w[k, j]` for `i < n` over the rows
/// of `x` (row stride `ldx`), `y` with row stride `ldy`. Operands their buffers cannot hold, or a
/// depth past [`MAX_DEPTH`], are a [`WorkspaceError`] before any element is written. A row with a
/// non-finite value gives a non-finite output row (the decision's finiteness check refuses it).
#[allow(clippy::too_many_arguments)]
pub fn qmatmul(
    op: &'static str,
    n: usize,
    y: &mut [f32],
    ldy: usize,
    x: &[f32],
    ldx: usize,
    w: QPanels<'_>,
    bias: &[f32],
) -> Result<(), WorkspaceError> {
    let (depth, o) = (w.depth, w.cols);
    let holds =
        |len: usize, cols: usize, ld: usize| n == 0 || ((n - 1) * ld + cols <= len && cols <= ld);
    if !holds(y.len(), o, ldy) {
        return Err(WorkspaceError::new(op, (n.max(1) - 1) * ldy + o, y.len()));
    }
    if !holds(x.len(), depth, ldx) {
        return Err(WorkspaceError::new(
            op,
            (n.max(1) - 1) * ldx + depth,
            x.len(),
        ));
    }
    if depth > MAX_DEPTH {
        return Err(WorkspaceError::new(op, depth, MAX_DEPTH));
    }
    let short = w.scale.len().min(w.colsum.len()).min(bias.len());
    if w.data.len() < packed_bytes(depth, o) || short < o {
        return Err(WorkspaceError::new(
            op,
            packed_bytes(depth, o),
            w.data.len(),
        ));
    }
    let groups = depth.div_ceil(KG);
    let vnni = vnni_in_use();
    // A tile's rows as groups of four bytes `q_x + 128` in one i32 each.
    let mut q = [0i32; MR * (MAX_DEPTH / KG)];
    let mut sx = [0.0f32; MR];
    let mut acc = [[0i32; NR]; MR];
    let mut i0 = 0;
    while i0 < n {
        let m = MR.min(n - i0);
        for r in 0..m {
            let row = &x[(i0 + r) * ldx..(i0 + r) * ldx + depth];
            sx[r] = quantize_row(row, &mut q[r * groups..(r + 1) * groups]);
        }
        for p in 0..o.div_ceil(NR) {
            let panel = &w.data[p * groups * KG * NR..(p + 1) * groups * KG * NR];
            let j0 = p * NR;
            let cols = NR.min(o - j0);
            tile(&q, groups, m, panel, vnni, &mut acc);
            for r in 0..m {
                let out = &mut y[(i0 + r) * ldy + j0..(i0 + r) * ldy + j0 + cols];
                for (c, v) in out.iter_mut().enumerate() {
                    // Σ (q_x + 128) q_w − 128 Σ q_w: the signed sum, exactly.
                    let dot = acc[r][c] - OFFSET * w.colsum[j0 + c];
                    *v = bias[j0 + c] + (sx[r] * w.scale[j0 + c]) * dot as f32;
                }
            }
        }
        i0 += MR;
    }
    Ok(())
}

avx2_dispatch! {
    /// Quantizes one row into `groups` (four offset bytes per i32, the first in the lowest
    /// address; past the row's end the offset alone, a quantized 0); returns its scale. Written
    /// as flat loops so the AVX2 build vectorizes them (its `round` is the same IEEE
    /// round-half-away as the baseline's libm call: the same bytes).
    fn quantize_row(row: &[f32], groups: &mut [i32]) -> f32 {
        let (mut amax, mut nan) = (0.0f32, false);
        for &v in row {
            amax = amax.max(v.abs());
            nan |= v.is_nan();
        }
        if nan || !amax.is_finite() {
            groups.fill(0);
            return f32::NAN;
        }
        let inv = if amax > 0.0 { QMAX / amax } else { 0.0 };
        let bytes: &mut [u8] = bytemuck::cast_slice_mut(groups);
        let (head, tail) = bytes.split_at_mut(row.len().min(bytes.len()));
        for (b, &v) in head.iter_mut().zip(row) {
            // 1 ..= 255.
            *b = ((v * inv).round().clamp(-QMAX, QMAX) as i32 + OFFSET) as u8;
        }
        tail.fill(OFFSET as u8);
        amax / QMAX
    }
}

/// `acc[r][c] = Σ (q_x + 128) · q_w` of the tile's `m` rows against one panel.
fn tile(q: &[i32], groups: usize, m: usize, panel: &[i8], vnni: bool, acc: &mut [[i32; NR]; MR]) {
    #[cfg(target_arch = "x86_64")]
    if vnni {
        // SAFETY: `vnni` comes from `vnni_in_use`, true only when the CPU reported AVX2 and
        // AVX-VNNI; `tile_vnni` checks the lengths it reads.
        unsafe {
            match m {
                4 => tile_vnni::<4>(q, groups, panel, acc),
                3 => tile_vnni::<3>(q, groups, panel, acc),
                2 => tile_vnni::<2>(q, groups, panel, acc),
                _ => tile_vnni::<1>(q, groups, panel, acc),
            }
        }
        return;
    }
    let _ = vnni;
    tile_portable(q, groups, m, panel, acc);
}

/// The reference tile: the same integer sums, one product at a time.
fn tile_portable(q: &[i32], groups: usize, m: usize, panel: &[i8], acc: &mut [[i32; NR]; MR]) {
    for (r, row) in acc.iter_mut().enumerate().take(m) {
        row.fill(0);
        let xs = &q[r * groups..(r + 1) * groups];
        let bytes: &[u8] = bytemuck::cast_slice(xs);
        for (x, w) in bytes.chunks_exact(KG).zip(panel.chunks_exact(KG * NR)) {
            for (c, a) in row.iter_mut().enumerate() {
                for i in 0..KG {
                    *a += i32::from(x[i]) * i32::from(w[KG * c + i]);
                }
            }
        }
    }
}

/// [`tile_portable`] with `vpdpbusd`: per group of four rows `k`, each 256-bit half of the
/// panel's 64 bytes holds 8 columns' four values, multiplied by the row's broadcast four bytes
/// and summed into 8 i32 lanes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avxvnni")]
unsafe fn tile_vnni<const M: usize>(
    q: &[i32],
    groups: usize,
    panel: &[i8],
    acc: &mut [[i32; NR]; MR],
) {
    use std::arch::x86_64::*;
    assert!(panel.len() >= groups * KG * NR && q.len() >= M * groups && M <= MR);
    // M is a constant, so the accumulators stay in registers (2·M of the 16).
    let mut lo = [_mm256_setzero_si256(); M];
    let mut hi = [_mm256_setzero_si256(); M];
    let rows: [&[i32]; M] = std::array::from_fn(|r| &q[r * groups..(r + 1) * groups]);
    let base = panel.as_ptr();
    // `g` indexes the panel's bytes and every row of the tile at once.
    #[allow(clippy::needless_range_loop)]
    for g in 0..groups {
        // In bounds: g < groups, and the panel holds 64 bytes per group (asserted above).
        let w = base.add(g * KG * NR);
        let w0 = _mm256_loadu_si256(w.cast());
        let w1 = _mm256_loadu_si256(w.add(KG * NR / 2).cast());
        for r in 0..M {
            let x = _mm256_set1_epi32(rows[r][g]);
            lo[r] = _mm256_dpbusd_avx_epi32(lo[r], x, w0);
            hi[r] = _mm256_dpbusd_avx_epi32(hi[r], x, w1);
        }
    }
    for r in 0..M {
        _mm256_storeu_si256(acc[r].as_mut_ptr().cast(), lo[r]);
        _mm256_storeu_si256(acc[r].as_mut_ptr().add(8).cast(), hi[r]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::simd::without_avx2;

    fn values(len: usize, seed: u32) -> Vec<f32> {
        let mut s = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
        (0..len)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                (s as f32 / u32::MAX as f32) * 2.0 - 1.0
            })
            .collect()
    }

    fn quantized(k: usize, o: usize, wt: &[f32]) -> (Vec<i8>, Vec<f32>, Vec<i32>) {
        let mut data = vec![0i8; packed_bytes(k, o)];
        let mut scale = vec![0.0; o];
        let mut colsum = vec![0; o];
        quantize_weights("test", wt, (k, o), &mut data, &mut scale, &mut colsum).unwrap();
        (data, scale, colsum)
    }

    /// MOD-035: on every tile shape (rows 1..9, depths not a multiple of 4, partial panels) the
    /// 8-bit product is the f32 product within its quantization error, the VNNI and portable
    /// loops give the same bits, and a non-finite row stays non-finite.
    #[test]
    fn mod_035_int8_product_within_quantization_error_and_build_independent() {
        for (n, k, o) in [(1, 1, 1), (3, 7, 5), (4, 16, 16), (9, 33, 40), (6, 256, 48)] {
            let x = values(n * k, 3);
            let wt = values(o * k, 7);
            let b = values(o, 11);
            let (data, scale, colsum) = quantized(k, o, &wt);
            let w = QPanels {
                data: &data,
                scale: &scale,
                colsum: &colsum,
                depth: k,
                cols: o,
            };
            let mut y = vec![0.0; n * o];
            qmatmul("t", n, &mut y, o, &x, k, w, &b).unwrap();
            let mut y_base = vec![0.0; n * o];
            without_avx2(|| qmatmul("t", n, &mut y_base, o, &x, k, w, &b)).unwrap();
            assert_eq!(
                y.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                y_base.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                "{n}x{k}x{o}"
            );
            for i in 0..n {
                for j in 0..o {
                    let exact: f64 = f64::from(b[j])
                        + (0..k)
                            .map(|kk| f64::from(x[i * k + kk]) * f64::from(wt[j * k + kk]))
                            .sum::<f64>();
                    // Each product errs by at most half a step of each operand's scale.
                    let bound = k as f64 * (1.0 / 127.0) * 1.01;
                    let err = (f64::from(y[i * o + j]) - exact).abs();
                    assert!(err <= bound, "{n}x{k}x{o} ({i},{j}): {err} > {bound}");
                }
            }
        }
        let (k, o) = (5, 3);
        let (data, scale, colsum) = quantized(k, o, &values(k * o, 1));
        let w = QPanels {
            data: &data,
            scale: &scale,
            colsum: &colsum,
            depth: k,
            cols: o,
        };
        let mut x = values(k, 2);
        x[2] = f32::NAN;
        let mut y = vec![0.0; o];
        qmatmul("t", 1, &mut y, o, &x, k, w, &[0.0; 3]).unwrap();
        assert!(y.iter().all(|v| v.is_nan()));
    }

    /// MOD-031: an undersized output, input or weight buffer, or a depth past the stack buffer,
    /// is a typed error before anything is written.
    #[test]
    fn mod_031_int8_undersized_operands_are_workspace_errors() {
        let (k, o) = (8, 4);
        let (data, scale, colsum) = quantized(k, o, &values(k * o, 1));
        let w = QPanels {
            data: &data,
            scale: &scale,
            colsum: &colsum,
            depth: k,
            cols: o,
        };
        let x = values(2 * k, 2);
        let mut y = vec![7.0; 2 * o - 1];
        assert!(qmatmul("t", 2, &mut y, o, &x, k, w, &[0.0; 4]).is_err());
        assert!(y.iter().all(|&v| v == 7.0));
        let mut y = vec![0.0; 2 * o];
        assert!(qmatmul("t", 2, &mut y, o, &x[1..], k, w, &[0.0; 4]).is_err());
        let short = QPanels {
            data: &data[1..],
            ..w
        };
        assert!(qmatmul("t", 2, &mut y, o, &x, k, short, &[0.0; 4]).is_err());
        let deep = QPanels {
            depth: MAX_DEPTH + 1,
            ..w
        };
        let big = vec![0.0; MAX_DEPTH + 1];
        assert!(qmatmul("t", 1, &mut y, o, &big, MAX_DEPTH + 1, deep, &[0.0; 4]).is_err());
    }
}
