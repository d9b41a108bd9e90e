//! 2-D convolution as one gather (im2col) and one GEMM, for the baselines' CNN encoder.
//!
//! candle's CPU `conv2d` is fast enough forward, but its backward computes the weight gradient
//! as another convolution with the output gradient as the kernel, which on the CNN's
//! 23 × 19 maps ran ~37 ms per sample forward + backward and made every CNN method ~10× slower
//! to train than the ViT ones. Written as `index_select` (backward: one `index_add`) and
//! `matmul` (backward: two GEMMs), autograd gets cheap kernels for the same function.

use candle_core::{Device, Tensor};

use crate::error::{config_err, Result};

/// A convolution's geometry: input `[B, c_in, h, w]`, square kernel `k`, stride `s`,
/// zero padding `p`, and the gather indices of its im2col.
#[derive(Debug, Clone)]
pub struct Im2col {
    c_in: usize,
    k: usize,
    p: usize,
    h: usize,
    w: usize,
    h_out: usize,
    w_out: usize,
    /// For each output pixel (row-major), its k × k input pixels (row-major) as indices into
    /// the padded image flattened row-major.
    gather: Tensor,
}

impl Im2col {
    /// The geometry of a `k`/`s`/`p` convolution over `c_in` × `h` × `w` inputs.
    pub fn new(
        c_in: usize,
        h: usize,
        w: usize,
        k: usize,
        s: usize,
        p: usize,
        dev: &Device,
    ) -> Result<Self> {
        let (hp, wp) = (h + 2 * p, w + 2 * p);
        if k == 0 || s == 0 || hp < k || wp < k {
            return config_err(format!(
                "conv: kernel {k} stride {s} does not fit {h}x{w} (pad {p})"
            ));
        }
        let (h_out, w_out) = ((hp - k) / s + 1, (wp - k) / s + 1);
        let mut idx = Vec::with_capacity(h_out * w_out * k * k);
        for oy in 0..h_out {
            for ox in 0..w_out {
                for ki in 0..k {
                    for kj in 0..k {
                        // In range by construction: oy·s + ki ≤ (h_out − 1)·s + k − 1 < hp.
                        idx.push(((oy * s + ki) * wp + ox * s + kj) as u32);
                    }
                }
            }
        }
        let n = idx.len();
        Ok(Im2col {
            c_in,
            k,
            p,
            h,
            w,
            h_out,
            w_out,
            gather: Tensor::from_vec(idx, n, dev)?,
        })
    }

    /// Output height and width.
    pub fn out_hw(&self) -> (usize, usize) {
        (self.h_out, self.w_out)
    }

    /// `x [B, c_in, h, w]` ∗ `weight [c_out, c_in, k, k]` + `bias [c_out]` → `[B, c_out, h_out, w_out]`.
    pub fn forward(&self, x: &Tensor, weight: &Tensor, bias: &Tensor) -> Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        if (c, h, w) != (self.c_in, self.h, self.w) {
            return config_err(format!(
                "conv: input {c}x{h}x{w}, expected {}x{}x{}",
                self.c_in, self.h, self.w
            ));
        }
        let c_out = weight.dim(0)?;
        let x = if self.p > 0 {
            x.pad_with_zeros(2, self.p, self.p)?
                .pad_with_zeros(3, self.p, self.p)?
        } else {
            x.clone()
        };
        let (hp, wp) = (h + 2 * self.p, w + 2 * self.p);
        let kk = self.k * self.k;
        let pixels = self.h_out * self.w_out;
        let cols = x
            .reshape((b, c, hp * wp))?
            .index_select(&self.gather, 2)?
            .reshape((b, c, pixels, kk))?
            .permute((0, 2, 1, 3))?
            .reshape((b * pixels, c * kk))?;
        let wm = weight.reshape((c_out, c * kk))?;
        let y = cols.matmul(&wm.t()?)?.broadcast_add(bias)?;
        Ok(y.reshape((b, self.h_out, self.w_out, c_out))?
            .permute((0, 3, 1, 2))?
            .contiguous()?)
    }
}
