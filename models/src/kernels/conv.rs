//! 2-D convolution as one gather (im2col) and one GEMM, for the baselines' CNN encoder.
//!
//! candle's CPU `conv2d` is fast enough forward, but its backward computes the weight gradient
//! as another convolution with the output gradient as the kernel, which on the CNN's
//! 23 × 19 maps ran ~37 ms per sample forward + backward and made every CNN method ~10× slower
//! to train than the ViT ones. Written as a gather ([`Im2colOp`], backward: one scatter-add) and
//! `matmul` (backward: two GEMMs), autograd gets cheap kernels for the same function.

use std::sync::Arc;

use candle_core::{bail, CpuStorage, CustomOp1, Layout, Shape, Tensor};
use rayon::prelude::*;

use super::{cpu_tensor, f32_slice, with_f32};
use crate::error::{config_err, Result};

/// Marks a column entry that reads the zero padding.
const PAD: u32 = u32::MAX;

/// Below this many column elements per call the gather runs on the calling thread.
const PARALLEL_MIN_ELEMS: usize = 1 << 16;

/// The im2col gather `x [B, c_in, h, w]` → `cols [B·h_out·w_out, c_in·k·k]` (row: one output
/// pixel; column: channel-major, then the kernel window row-major; padding reads 0), one
/// autograd node. It replaces two `pad_with_zeros`, an `index_select` and a permute copy, and
/// their backward (a permute copy, an `index_add`, two narrows); the values are the same copies,
/// so the forward is bit-identical to that composition. Built by [`Im2col`].
#[derive(Debug, Clone)]
pub struct Im2colOp {
    c_in: usize,
    h: usize,
    w: usize,
    kk: usize,
    pixels: usize,
    /// For each output pixel (row-major), its k × k window (row-major) as an offset into one
    /// unpadded channel plane, or [`PAD`].
    src: Arc<[u32]>,
}

impl Im2colOp {
    fn plane(&self) -> usize {
        self.h * self.w
    }

    fn row(&self) -> usize {
        self.c_in * self.kk
    }

    /// The batch of an input shape, if it is `[B, c_in, h, w]`.
    fn batch(&self, name: &str, shape: &Shape) -> candle_core::Result<usize> {
        let (b, c, h, w) = shape.dims4()?;
        if (c, h, w) != (self.c_in, self.h, self.w) {
            bail!(
                "{name}: input {c}x{h}x{w}, expected {}x{}x{}",
                self.c_in,
                self.h,
                self.w
            );
        }
        Ok(b)
    }

    /// One sample: its planes `x [c_in, h·w]` into its column rows `cols [pixels, c_in·kk]`.
    fn gather(&self, x: &[f32], cols: &mut [f32]) {
        let (kk, plane) = (self.kk, self.plane());
        for (pix, out) in cols.chunks_exact_mut(self.row()).enumerate() {
            let win = &self.src[pix * kk..(pix + 1) * kk];
            for (c, out) in out.chunks_exact_mut(kk).enumerate() {
                let xc = &x[c * plane..(c + 1) * plane];
                for (o, &s) in out.iter_mut().zip(win) {
                    if s != PAD {
                        *o = xc[s as usize];
                    }
                }
            }
        }
    }

    /// One sample: `dx [c_in, h·w] += Σ` its column rows' gradient, in pixel order (fixed, so
    /// the bits do not depend on the thread count).
    fn scatter(&self, g: &[f32], dx: &mut [f32]) {
        let (kk, plane) = (self.kk, self.plane());
        for (pix, grow) in g.chunks_exact(self.row()).enumerate() {
            let win = &self.src[pix * kk..(pix + 1) * kk];
            for (c, gc) in grow.chunks_exact(kk).enumerate() {
                let dxc = &mut dx[c * plane..(c + 1) * plane];
                for (&gv, &s) in gc.iter().zip(win) {
                    if s != PAD {
                        dxc[s as usize] += gv;
                    }
                }
            }
        }
    }

    /// Runs `f(input sample, output sample)` for every sample, in parallel when large enough.
    fn per_sample(
        &self,
        input: &[f32],
        in_len: usize,
        out: &mut [f32],
        out_len: usize,
        f: impl Fn(&[f32], &mut [f32]) + Sync,
    ) {
        if out.len().max(input.len()) >= PARALLEL_MIN_ELEMS {
            out.par_chunks_exact_mut(out_len)
                .zip(input.par_chunks_exact(in_len))
                .for_each(|(o, i)| f(i, o));
        } else {
            out.chunks_exact_mut(out_len)
                .zip(input.chunks_exact(in_len))
                .for_each(|(o, i)| f(i, o));
        }
    }
}

impl CustomOp1 for Im2colOp {
    fn name(&self) -> &'static str {
        "im2col"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = f32_slice(self.name(), s, l)?;
        let b = self.batch(self.name(), l.shape())?;
        let per = self.pixels * self.row();
        // Zeros are the padding; `gather` writes every other entry.
        let mut cols = vec![0f32; b * per];
        let in_len = self.c_in * self.plane();
        self.per_sample(x, in_len, &mut cols, per, |x, c| self.gather(x, c));
        Ok((
            CpuStorage::F32(cols),
            Shape::from((b * self.pixels, self.row())),
        ))
    }

    fn bwd(&self, x: &Tensor, _cols: &Tensor, g: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let b = self.batch(self.name(), x.shape())?;
        let in_len = self.c_in * self.plane();
        let per = self.pixels * self.row();
        let dx = with_f32(self.name(), g, |g| {
            if g.len() != b * per {
                bail!(
                    "im2col: gradient of {} elements, expected {}",
                    g.len(),
                    b * per
                );
            }
            let mut dx = vec![0f32; b * in_len];
            self.per_sample(g, per, &mut dx, in_len, |g, d| self.scatter(g, d));
            Ok(dx)
        })?;
        Ok(Some(cpu_tensor(dx, x.shape())?))
    }
}

/// A convolution's geometry: input `[B, c_in, h, w]`, square kernel `k`, stride `s`,
/// zero padding `p`, and its im2col gather.
#[derive(Debug, Clone)]
pub struct Im2col {
    h_out: usize,
    w_out: usize,
    /// The gather: the input geometry and this convolution's window table.
    op: Im2colOp,
}

impl Im2col {
    /// The geometry of a `k`/`s`/`p` convolution over `c_in` × `h` × `w` inputs.
    pub fn new(c_in: usize, h: usize, w: usize, k: usize, s: usize, p: usize) -> Result<Self> {
        let (hp, wp) = (h + 2 * p, w + 2 * p);
        if c_in == 0 || h == 0 || w == 0 || k == 0 || s == 0 || hp < k || wp < k {
            return config_err(format!(
                "conv: kernel {k} stride {s} does not fit {c_in}x{h}x{w} (pad {p})"
            ));
        }
        let (h_out, w_out) = ((hp - k) / s + 1, (wp - k) / s + 1);
        if h * w >= PAD as usize {
            return config_err(format!("conv: {h}x{w} plane too large"));
        }
        let mut src = Vec::with_capacity(h_out * w_out * k * k);
        for oy in 0..h_out {
            for ox in 0..w_out {
                for ki in 0..k {
                    for kj in 0..k {
                        // Padded coordinates, in range by construction: oy·s + ki ≤ (h_out − 1)·s
                        // + k − 1 < hp; those in the border read the padding.
                        let (y, x) = (oy * s + ki, ox * s + kj);
                        let inside = (p..p + h).contains(&y) && (p..p + w).contains(&x);
                        // In u32 range: checked above that h·w < PAD.
                        src.push(if inside {
                            ((y - p) * w + x - p) as u32
                        } else {
                            PAD
                        });
                    }
                }
            }
        }
        Ok(Im2col {
            h_out,
            w_out,
            op: Im2colOp {
                c_in,
                h,
                w,
                kk: k * k,
                pixels: h_out * w_out,
                src: src.into(),
            },
        })
    }

    /// Output height and width.
    pub fn out_hw(&self) -> (usize, usize) {
        (self.h_out, self.w_out)
    }

    /// The im2col columns `[B·h_out·w_out, c_in·k·k]` of `x [B, c_in, h, w]` ([`Im2colOp`]).
    pub fn cols(&self, x: &Tensor) -> Result<Tensor> {
        Ok(x.contiguous()?.apply_op1(self.op.clone())?)
    }

    /// `x [B, c_in, h, w]` ∗ `weight [c_out, c_in, k, k]` + `bias [c_out]` → `[B, c_out, h_out, w_out]`.
    pub fn forward(&self, x: &Tensor, weight: &Tensor, bias: &Tensor) -> Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let op = &self.op;
        if (c, h, w) != (op.c_in, op.h, op.w) {
            return config_err(format!(
                "conv: input {c}x{h}x{w}, expected {}x{}x{}",
                op.c_in, op.h, op.w
            ));
        }
        let c_out = weight.dim(0)?;
        let cols = self.cols(x)?;
        let wm = weight.reshape((c_out, op.row()))?;
        let y = cols.matmul(&wm.t()?)?.broadcast_add(bias)?;
        Ok(y.reshape((b, self.h_out, self.w_out, c_out))?
            .permute((0, 3, 1, 2))?
            .contiguous()?)
    }
}
