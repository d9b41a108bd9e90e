//! Scaled dot-product self-attention over a fused Q/K/V projection, one autograd node.
//!
//! Input `qkv` `[B, T, 3·d]` is the QKV projection's output as it comes out of the GEMM (per
//! token: Q, K, V, each `[H, d_k]`), output `ctx` `[B, T, d]` is laid out as the output
//! projection reads it. The plain candle form needs a permute and three `contiguous` copies, a
//! scale, two batched GEMMs of `B·H` tiny `[T, d_k]` matrices, the softmax and a transpose copy,
//! and about as many ops again in the backward; at ViT-small's shapes (T 50, d_k 16) those are
//! overhead, not arithmetic.
//!
//! The backward recomputes the attention probabilities from Q and K (as FlashAttention does)
//! instead of keeping `[B, H, T, T]` alive between the passes:
//! `dV = Pᵀ dO`, `dP = dO Vᵀ`, `dS = P ⊙ (dP − rowsum(dP ⊙ P))`, `dQ = s·dS K`, `dK = s·dSᵀ Q`.
//! Every (sample, head) is independent and every sum runs in a fixed order, so the bits do not
//! depend on the thread count.

use candle_core::{bail, CpuStorage, CustomOp1, Layout, Shape, Tensor};
use rayon::prelude::*;

use super::{cpu_tensor, f32_slice, with_f32};

/// The fused attention op; apply it through [`attention`].
#[derive(Debug, Clone, Copy)]
pub struct Attention {
    /// Heads H; `d = H · d_k`.
    pub n_heads: usize,
}

/// The probabilities `[B, H, T, T]` of [`Attention`], forward only (for maps); apply it through
/// [`attention_weights`].
#[derive(Debug, Clone, Copy)]
pub struct AttentionWeights {
    /// Heads H; `d = H · d_k`.
    pub n_heads: usize,
}

/// Shape of one call: batch, tokens, heads, head width.
#[derive(Debug, Clone, Copy)]
struct Dims {
    b: usize,
    t: usize,
    h: usize,
    dk: usize,
}

impl Dims {
    fn of(n_heads: usize, shape: &Shape) -> candle_core::Result<Dims> {
        let (b, t, three_d) = shape.dims3()?;
        if n_heads == 0 || three_d == 0 || three_d % (3 * n_heads) != 0 {
            bail!("fused-attention: last dimension {three_d} is not 3 x {n_heads} heads x d_k");
        }
        Ok(Dims {
            b,
            t,
            h: n_heads,
            dk: three_d / (3 * n_heads),
        })
    }

    fn d(&self) -> usize {
        self.h * self.dk
    }

    fn scale(&self) -> f32 {
        1.0 / (self.dk as f32).sqrt()
    }
}

/// Dot product with eight fixed accumulators (vectorizes; fixed order, so deterministic).
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// `y += a · x`.
#[inline(always)]
fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    for (yi, &xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

/// Scratch of one (sample, head): Q, K, V gathered into `[T, d_k]` row-major buffers, the
/// probabilities `[T, T]` and the backward's per-head sums. One per worker thread.
struct Scratch {
    q: Vec<f32>,
    k: Vec<f32>,
    v: Vec<f32>,
    p: Vec<f32>,
    go: Vec<f32>,
    ds: Vec<f32>,
    dq: Vec<f32>,
    dk: Vec<f32>,
    dv: Vec<f32>,
}

impl Scratch {
    fn new(n: &Dims) -> Scratch {
        let len = n.t * n.dk;
        Scratch {
            q: vec![0.0; len],
            k: vec![0.0; len],
            v: vec![0.0; len],
            p: vec![0.0; n.t * n.t],
            go: vec![0.0; len],
            ds: vec![0.0; n.t],
            dq: vec![0.0; n.dk],
            dk: vec![0.0; len],
            dv: vec![0.0; len],
        }
    }

    /// Copies head `h` out of one sample's `qkv` rows `[T, 3, H, d_k]`.
    #[inline(always)]
    fn gather(&mut self, n: &Dims, dk: usize, qkv: &[f32], h: usize) {
        let d = n.d();
        for t in 0..n.t {
            let row = t * 3 * d + h * dk;
            let dst = t * dk..(t + 1) * dk;
            self.q[dst.clone()].copy_from_slice(&qkv[row..row + dk]);
            self.k[dst.clone()].copy_from_slice(&qkv[row + d..row + d + dk]);
            self.v[dst].copy_from_slice(&qkv[row + 2 * d..row + 2 * d + dk]);
        }
    }
}

/// `P = softmax(s · Q Kᵀ)` into `p` `[T, T]`, max-shifted per row.
#[inline(always)]
fn probs(n: &Dims, dk: usize, q: &[f32], k: &[f32], p: &mut [f32]) {
    let (t, s) = (n.t, n.scale());
    for (i, row) in p.chunks_exact_mut(t).enumerate() {
        let qi = &q[i * dk..(i + 1) * dk];
        for (j, pij) in row.iter_mut().enumerate() {
            *pij = dot(qi, &k[j * dk..(j + 1) * dk]) * s;
        }
        let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut sum = 0f32;
        for pij in row.iter_mut() {
            *pij = (*pij - max).exp();
            sum += *pij;
        }
        let inv = 1.0 / sum;
        row.iter_mut().for_each(|x| *x *= inv);
    }
}

/// Calls `$f(n, d_k, args..)` with d_k a literal for the common head widths: `$f` is
/// `#[inline(always)]`, so each arm is compiled for its width and the d_k loops unroll and
/// vectorize (T 50, d_k 16 spends its time in 16-wide dots and axpys).
macro_rules! by_width {
    ($f:ident, $n:expr, $($arg:expr),*) => {
        match $n.dk {
            8 => $f($n, 8, $($arg),*),
            16 => $f($n, 16, $($arg),*),
            32 => $f($n, 32, $($arg),*),
            dk => $f($n, dk, $($arg),*),
        }
    };
}

/// Samples are independent and write disjoint blocks, so they run in parallel without changing
/// a bit; a worker's scratch is reused across its samples.
fn forward(n: &Dims, qkv: &[f32]) -> Vec<f32> {
    let mut ctx = vec![0f32; n.b * n.t * n.d()];
    ctx.par_chunks_mut(n.t * n.d())
        .zip(qkv.par_chunks(n.t * 3 * n.d()))
        .for_each_init(
            || Scratch::new(n),
            |w, (c, x)| by_width!(forward_w, n, w, x, c),
        );
    ctx
}

fn weights(n: &Dims, qkv: &[f32]) -> Vec<f32> {
    let mut out = vec![0f32; n.b * n.h * n.t * n.t];
    out.par_chunks_mut(n.h * n.t * n.t)
        .zip(qkv.par_chunks(n.t * 3 * n.d()))
        .for_each_init(
            || Scratch::new(n),
            |w, (o, x)| by_width!(weights_w, n, w, x, o),
        );
    out
}

fn backward(n: &Dims, qkv: &[f32], g: &[f32]) -> Vec<f32> {
    let mut dqkv = vec![0f32; qkv.len()];
    let row = n.t * 3 * n.d();
    dqkv.par_chunks_mut(row)
        .zip(qkv.par_chunks(row).zip(g.par_chunks(n.t * n.d())))
        .for_each_init(
            || Scratch::new(n),
            |w, (dx, (x, gb))| by_width!(backward_w, n, w, x, gb, dx),
        );
    dqkv
}

/// One sample: `qkv` `[T, 3d]` → `ctx` `[T, d]`.
#[inline(always)]
fn forward_w(n: &Dims, dk: usize, w: &mut Scratch, qkv: &[f32], ctx: &mut [f32]) {
    let (t, d) = (n.t, n.d());
    for h in 0..n.h {
        w.gather(n, dk, qkv, h);
        probs(n, dk, &w.q, &w.k, &mut w.p);
        for (i, pi) in w.p.chunks_exact(t).enumerate() {
            let o = &mut ctx[i * d + h * dk..i * d + (h + 1) * dk];
            for (j, &pij) in pi.iter().enumerate() {
                axpy(o, pij, &w.v[j * dk..(j + 1) * dk]);
            }
        }
    }
}

/// One sample's probabilities `[H, T, T]`.
#[inline(always)]
fn weights_w(n: &Dims, dk: usize, w: &mut Scratch, qkv: &[f32], out: &mut [f32]) {
    let tt = n.t * n.t;
    for h in 0..n.h {
        w.gather(n, dk, qkv, h);
        probs(n, dk, &w.q, &w.k, &mut out[h * tt..(h + 1) * tt]);
    }
}

/// One sample: `qkv` `[T, 3d]` and `dctx` `[T, d]` → `dqkv` `[T, 3d]`.
#[inline(always)]
fn backward_w(n: &Dims, dk: usize, w: &mut Scratch, qkv: &[f32], g: &[f32], dqkv: &mut [f32]) {
    let (t, d, s) = (n.t, n.d(), n.scale());
    for h in 0..n.h {
        w.gather(n, dk, qkv, h);
        probs(n, dk, &w.q, &w.k, &mut w.p);
        for i in 0..t {
            w.go[i * dk..(i + 1) * dk].copy_from_slice(&g[i * d + h * dk..i * d + (h + 1) * dk]);
        }
        w.dk.iter_mut().for_each(|x| *x = 0.0);
        w.dv.iter_mut().for_each(|x| *x = 0.0);
        for i in 0..t {
            let (pi, gi) = (&w.p[i * t..(i + 1) * t], &w.go[i * dk..(i + 1) * dk]);
            // dP_ij = dO_i · V_j, then the softmax backward along the row.
            let mut rowdot = 0f32;
            for ((dsj, &pij), vj) in w.ds.iter_mut().zip(pi).zip(w.v.chunks_exact(dk)) {
                *dsj = dot(gi, vj);
                rowdot += *dsj * pij;
            }
            w.dq.iter_mut().for_each(|x| *x = 0.0);
            let qi = &w.q[i * dk..(i + 1) * dk];
            for (j, (&pij, &dpj)) in pi.iter().zip(&w.ds).enumerate() {
                let dsij = pij * (dpj - rowdot) * s;
                axpy(&mut w.dq, dsij, &w.k[j * dk..(j + 1) * dk]);
                axpy(&mut w.dk[j * dk..(j + 1) * dk], dsij, qi);
                axpy(&mut w.dv[j * dk..(j + 1) * dk], pij, gi);
            }
            let row = i * 3 * d + h * dk;
            dqkv[row..row + dk].copy_from_slice(&w.dq);
        }
        for j in 0..t {
            let row = j * 3 * d + h * dk;
            dqkv[row + d..row + d + dk].copy_from_slice(&w.dk[j * dk..(j + 1) * dk]);
            dqkv[row + 2 * d..row + 2 * d + dk].copy_from_slice(&w.dv[j * dk..(j + 1) * dk]);
        }
    }
}

impl CustomOp1 for Attention {
    fn name(&self) -> &'static str {
        "fused-attention"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let qkv = f32_slice(self.name(), s, l)?;
        let n = Dims::of(self.n_heads, l.shape())?;
        let shape = Shape::from((n.b, n.t, n.d()));
        Ok((CpuStorage::F32(forward(&n, qkv)), shape))
    }

    fn bwd(&self, qkv: &Tensor, _ctx: &Tensor, g: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let n = Dims::of(self.n_heads, qkv.shape())?;
        let dqkv = with_f32(self.name(), qkv, |qkv| {
            with_f32(self.name(), g, |g| Ok(backward(&n, qkv, g)))
        })?;
        Ok(Some(cpu_tensor(dqkv, qkv.shape())?))
    }
}

/// Multi-head self-attention of `qkv` `[B, T, 3·d]` (per token Q, K, V, each `[H, d_k]`) →
/// context `[B, T, d]`, one autograd node.
pub fn attention(qkv: &Tensor, n_heads: usize) -> candle_core::Result<Tensor> {
    qkv.contiguous()?.apply_op1(Attention { n_heads })
}

impl CustomOp1 for AttentionWeights {
    fn name(&self) -> &'static str {
        "fused-attention-weights"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let qkv = f32_slice(self.name(), s, l)?;
        let n = Dims::of(self.n_heads, l.shape())?;
        let shape = Shape::from((n.b, n.h, n.t, n.t));
        Ok((CpuStorage::F32(weights(&n, qkv)), shape))
    }
}

/// The attention probabilities `[B, H, T, T]` of [`attention`] (rows sum to 1), for maps; not
/// differentiable.
pub fn attention_weights(qkv: &Tensor, n_heads: usize) -> candle_core::Result<Tensor> {
    qkv.contiguous()?
        .apply_op1_no_bwd(&AttentionWeights { n_heads })
}
