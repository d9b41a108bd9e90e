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

use super::linear::matmul;
use super::{cpu_tensor, f32_slice, with_f32};

/// From this many tokens on, the scores `Q Kᵀ` and the context `P V` of a head are GEMMs (the
/// `gemm` crate's microkernel); below it, the d_k-unrolled dot and axpy loops. Measured at batch
/// 1 (`examples/paper_ops_bench.rs`): the loops win at ViT-small's 50 tokens, GEMM wins by ~3× at
/// the paper preset's 186; the small preset's bits stay those of the loops.
pub const GEMM_MIN_TOKENS: usize = 128;

/// The fused attention op; apply it through [`attention`].
#[derive(Debug, Clone, Copy)]
pub struct Attention {
    /// Heads H; `d = H · d_k`.
    pub n_heads: usize,
    /// Token count from which the products are GEMMs ([`GEMM_MIN_TOKENS`]; the tests set 0 or
    /// `usize::MAX` to check both paths on small shapes).
    pub gemm_min_tokens: usize,
}

/// The probabilities `[B, H, T, T]` of [`Attention`], forward only (for maps); apply it through
/// [`attention_weights`].
#[derive(Debug, Clone, Copy)]
pub struct AttentionWeights {
    /// Heads H; `d = H · d_k`.
    pub n_heads: usize,
    /// As [`Attention::gemm_min_tokens`].
    pub gemm_min_tokens: usize,
}

/// Shape of one call: batch, tokens, heads, head width, and which path the products take.
#[derive(Debug, Clone, Copy)]
struct Dims {
    b: usize,
    t: usize,
    h: usize,
    dk: usize,
    gemm: bool,
}

impl Dims {
    fn of(n_heads: usize, gemm_min_tokens: usize, shape: &Shape) -> candle_core::Result<Dims> {
        let (b, t, three_d) = shape.dims3()?;
        if n_heads == 0 || three_d == 0 || three_d % (3 * n_heads) != 0 {
            bail!("fused-attention: last dimension {three_d} is not 3 x {n_heads} heads x d_k");
        }
        Ok(Dims {
            b,
            t,
            h: n_heads,
            dk: three_d / (3 * n_heads),
            gemm: t >= gemm_min_tokens,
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
/// probabilities `[T, T]` and the backward's row buffers. One per worker thread.
struct Scratch {
    q: Vec<f32>,
    k: Vec<f32>,
    v: Vec<f32>,
    p: Vec<f32>,
    go: Vec<f32>,
    ds: Vec<f32>,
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
    if n.gemm {
        // S = s · Q Kᵀ: Q `[T, d_k]` row-major, Kᵀ read through K's strides.
        matmul(
            (t, t, dk),
            p,
            (t, 1),
            false,
            q,
            (dk, 1),
            k,
            (1, dk),
            s,
            false,
        );
    } else {
        for (i, row) in p.chunks_exact_mut(t).enumerate() {
            let qi = &q[i * dk..(i + 1) * dk];
            for (j, pij) in row.iter_mut().enumerate() {
                *pij = dot(qi, &k[j * dk..(j + 1) * dk]) * s;
            }
        }
    }
    for row in p.chunks_exact_mut(t) {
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

/// Every (sample, head) is one job: at batch 1 (flight) the heads are what runs in parallel, at
/// batch 256 (training) there are jobs enough either way. Each job writes its own contiguous
/// `[T, d_k]` block(s); a serial scatter then puts them where the layout wants them, so the
/// arithmetic of a head, and so every bit, is the same whatever the thread count. A worker's
/// scratch is reused across its jobs.
fn forward(n: &Dims, qkv: &[f32]) -> Vec<f32> {
    let block = n.t * n.dk;
    let mut heads = vec![0f32; n.b * n.h * block];
    heads.par_chunks_mut(block).enumerate().for_each_init(
        || Scratch::new(n),
        |w, (job, o)| by_width!(forward_w, n, w, sample(n, qkv, job), job % n.h, o),
    );
    let d = n.d();
    let mut ctx = vec![0f32; n.b * n.t * d];
    for (job, o) in heads.chunks_exact(block).enumerate() {
        let (b, h) = (job / n.h, job % n.h);
        for i in 0..n.t {
            let dst = (b * n.t + i) * d + h * n.dk;
            ctx[dst..dst + n.dk].copy_from_slice(&o[i * n.dk..(i + 1) * n.dk]);
        }
    }
    ctx
}

/// The `qkv` rows `[T, 3d]` of job `job`'s sample.
fn sample<'a>(n: &Dims, qkv: &'a [f32], job: usize) -> &'a [f32] {
    let row = n.t * 3 * n.d();
    let b = job / n.h;
    &qkv[b * row..(b + 1) * row]
}

fn weights(n: &Dims, qkv: &[f32]) -> Vec<f32> {
    let tt = n.t * n.t;
    let mut out = vec![0f32; n.b * n.h * tt];
    out.par_chunks_mut(tt).enumerate().for_each_init(
        || Scratch::new(n),
        |w, (job, o)| {
            w.gather(n, n.dk, sample(n, qkv, job), job % n.h);
            probs(n, n.dk, &w.q, &w.k, o);
        },
    );
    out
}

fn backward(n: &Dims, qkv: &[f32], g: &[f32]) -> Vec<f32> {
    let block = n.t * n.dk;
    // Per job: dQ, dK, dV of its head, each `[T, d_k]`.
    let mut heads = vec![0f32; n.b * n.h * 3 * block];
    let grow = n.t * n.d();
    heads.par_chunks_mut(3 * block).enumerate().for_each_init(
        || Scratch::new(n),
        |w, (job, o)| {
            let gb = &g[(job / n.h) * grow..(job / n.h + 1) * grow];
            by_width!(backward_w, n, w, sample(n, qkv, job), gb, job % n.h, o)
        },
    );
    let d = n.d();
    let mut dqkv = vec![0f32; qkv.len()];
    for (job, o) in heads.chunks_exact(3 * block).enumerate() {
        let (b, h) = (job / n.h, job % n.h);
        for (part, src) in o.chunks_exact(block).enumerate() {
            for i in 0..n.t {
                let dst = (b * n.t + i) * 3 * d + part * d + h * n.dk;
                dqkv[dst..dst + n.dk].copy_from_slice(&src[i * n.dk..(i + 1) * n.dk]);
            }
        }
    }
    dqkv
}

/// One head of one sample: `qkv` `[T, 3d]` → that head's context `[T, d_k]` (zeroed).
#[inline(always)]
fn forward_w(n: &Dims, dk: usize, w: &mut Scratch, qkv: &[f32], h: usize, ctx: &mut [f32]) {
    let t = n.t;
    w.gather(n, dk, qkv, h);
    probs(n, dk, &w.q, &w.k, &mut w.p);
    if n.gemm {
        matmul(
            (t, dk, t),
            ctx,
            (dk, 1),
            false,
            &w.p,
            (t, 1),
            &w.v,
            (dk, 1),
            1.0,
            false,
        );
        return;
    }
    for (i, pi) in w.p.chunks_exact(t).enumerate() {
        let o = &mut ctx[i * dk..(i + 1) * dk];
        for (j, &pij) in pi.iter().enumerate() {
            axpy(o, pij, &w.v[j * dk..(j + 1) * dk]);
        }
    }
}

/// One head of one sample: `qkv` `[T, 3d]` and `dctx` `[T, d]` → that head's dQ, dK, dV, each
/// `[T, d_k]`, one after the other in `out`.
#[inline(always)]
fn backward_w(
    n: &Dims,
    dk: usize,
    w: &mut Scratch,
    qkv: &[f32],
    g: &[f32],
    h: usize,
    out: &mut [f32],
) {
    let (t, d, s) = (n.t, n.d(), n.scale());
    w.gather(n, dk, qkv, h);
    probs(n, dk, &w.q, &w.k, &mut w.p);
    for i in 0..t {
        w.go[i * dk..(i + 1) * dk].copy_from_slice(&g[i * d + h * dk..i * d + (h + 1) * dk]);
    }
    let (dq, rest) = out.split_at_mut(t * dk);
    let (dkk, dv) = rest.split_at_mut(t * dk);
    for i in 0..t {
        let (pi, gi) = (&w.p[i * t..(i + 1) * t], &w.go[i * dk..(i + 1) * dk]);
        // dP_ij = dO_i · V_j, then the softmax backward along the row.
        let mut rowdot = 0f32;
        for ((dsj, &pij), vj) in w.ds.iter_mut().zip(pi).zip(w.v.chunks_exact(dk)) {
            *dsj = dot(gi, vj);
            rowdot += *dsj * pij;
        }
        let qi = &w.q[i * dk..(i + 1) * dk];
        let dqi = &mut dq[i * dk..(i + 1) * dk];
        for (j, (&pij, &dpj)) in pi.iter().zip(&w.ds).enumerate() {
            let dsij = pij * (dpj - rowdot) * s;
            axpy(dqi, dsij, &w.k[j * dk..(j + 1) * dk]);
            axpy(&mut dkk[j * dk..(j + 1) * dk], dsij, qi);
            axpy(&mut dv[j * dk..(j + 1) * dk], pij, gi);
        }
    }
}

impl CustomOp1 for Attention {
    fn name(&self) -> &'static str {
        "fused-attention"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let qkv = f32_slice(self.name(), s, l)?;
        let n = Dims::of(self.n_heads, self.gemm_min_tokens, l.shape())?;
        let shape = Shape::from((n.b, n.t, n.d()));
        Ok((CpuStorage::F32(forward(&n, qkv)), shape))
    }

    fn bwd(&self, qkv: &Tensor, _ctx: &Tensor, g: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let n = Dims::of(self.n_heads, self.gemm_min_tokens, qkv.shape())?;
        let dqkv = with_f32(self.name(), qkv, |qkv| {
            with_f32(self.name(), g, |g| Ok(backward(&n, qkv, g)))
        })?;
        Ok(Some(cpu_tensor(dqkv, qkv.shape())?))
    }
}

/// Multi-head self-attention of `qkv` `[B, T, 3·d]` (per token Q, K, V, each `[H, d_k]`) →
/// context `[B, T, d]`, one autograd node.
pub fn attention(qkv: &Tensor, n_heads: usize) -> candle_core::Result<Tensor> {
    qkv.contiguous()?.apply_op1(Attention {
        n_heads,
        gemm_min_tokens: GEMM_MIN_TOKENS,
    })
}

impl CustomOp1 for AttentionWeights {
    fn name(&self) -> &'static str {
        "fused-attention-weights"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let qkv = f32_slice(self.name(), s, l)?;
        let n = Dims::of(self.n_heads, self.gemm_min_tokens, l.shape())?;
        let shape = Shape::from((n.b, n.h, n.t, n.t));
        Ok((CpuStorage::F32(weights(&n, qkv)), shape))
    }
}

/// The attention probabilities `[B, H, T, T]` of [`attention`] (rows sum to 1), for maps; not
/// differentiable.
pub fn attention_weights(qkv: &Tensor, n_heads: usize) -> candle_core::Result<Tensor> {
    qkv.contiguous()?.apply_op1_no_bwd(&AttentionWeights {
        n_heads,
        gemm_min_tokens: GEMM_MIN_TOKENS,
    })
}
