//! Scaled dot-product self-attention over a fused Q/K/V projection, one autograd node.
//!
//! Input `qkv` `[B, T, 3·d]` is the QKV projection's output as it comes out of the GEMM (per
//! token: Q, K, V, each `[H, d_k]`), output `ctx` `[B, T, d]` is laid out as the output
//! projection reads it. The plain candle form needs a permute and three `contiguous` copies, a
//! scale, two batched GEMMs of `B·H` tiny `[T, d_k]` matrices, the softmax and a transpose copy,
//! and about as many ops again in the backward; at ViT-small's shapes (T 50, d_k 16) those are
//! overhead, not arithmetic.
//!
//! [`attention`] keeps the probabilities `[B, H, T, T]` from the forward when the graph will be
//! differentiated (training), and the op alone recomputes them from Q and K in the backward
//! (as FlashAttention does; the same bits, since it is the same function of the same inputs):
//! `dV = Pᵀ dO`, `dP = dO Vᵀ`, `dS = P ⊙ (dP − rowsum(dP ⊙ P))`, `dQ = s·dS K`, `dK = s·dSᵀ Q`.
//! Every (sample, head) is independent and every sum runs in a fixed order, so the bits do not
//! depend on the thread count.

use std::marker::PhantomData;
use std::sync::OnceLock;

use candle_core::{bail, CpuStorage, CustomOp1, Layout, Shape, Tensor};
use rayon::prelude::*;

use super::linear::matmul;
use super::softmax::softmax_rows;
use super::{cpu_tensor, f32_slice, with_f32};

/// From this many tokens on, a head's products are GEMMs (the `gemm` crate's microkernel): the
/// scores `Q Kᵀ` and the context `P V` forward, `dP`, `dQ`, `dK` and `dV` backward; below it,
/// the d_k-unrolled dot and axpy loops, kept as the reference path the tests compare against. GEMM everywhere: measured at batch 1
/// (`examples/paper_ops_bench.rs [--small]`), 0.06 against the loops' 0.13–0.14 ms at ViT-small's
/// 50 tokens, 0.26 vs 0.76 at 65, 0.79 vs 2.6 at 121 and 1.7 vs 6.7 at 186; at batch 256 and
/// 50 tokens 10.5–13.5 vs 23.6–24.0 ms forward, 85 vs 98 ms forward + backward. (The threshold
/// stood at 96 while every GEMM call re-counted the cores in `/proc/cpuinfo`, which made the
/// small shapes' GEMMs look slower than the loops; see `crate::threads`.)
pub const GEMM_MIN_TOKENS: usize = 0;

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
/// probabilities `[T, T]`, the head's results (`o`: context or dQ, `dk`, `dv`) before they are
/// copied out, and the backward's buffers (`dp`: dP, then dS, `[T, T]`, GEMM path only; `ds`:
/// one row of them, loop path). One per worker task.
struct Scratch {
    q: Vec<f32>,
    k: Vec<f32>,
    v: Vec<f32>,
    p: Vec<f32>,
    dp: Vec<f32>,
    go: Vec<f32>,
    ds: Vec<f32>,
    o: Vec<f32>,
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
            dp: if n.gemm {
                vec![0.0; n.t * n.t]
            } else {
                Vec::new()
            },
            go: vec![0.0; len],
            ds: vec![0.0; n.t],
            o: vec![0.0; len],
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
    softmax_rows(p, t);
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

/// The output buffer of one call, shared by its jobs. Each (sample, head) job writes only its
/// own `d_k`-wide column segments of the rows, so the jobs' writes never overlap; handing out
/// those segments needs a raw pointer, since they interleave within every row. It holds the
/// buffer's mutable borrow for its whole life, so nothing else can read or move the buffer.
struct Segments<'a> {
    ptr: *mut f32,
    len: usize,
    _buf: PhantomData<&'a mut [f32]>,
}

// SAFETY: `Segments` is shared only by the jobs of one `jobs` call, which write pairwise
// disjoint ranges (distinct (sample, head) pairs address distinct columns or blocks), and the
// buffer stays mutably borrowed by it (the `PhantomData`) until they are done.
unsafe impl Sync for Segments<'_> {}

impl<'a> Segments<'a> {
    fn of(buf: &'a mut [f32]) -> Segments<'a> {
        Segments {
            ptr: buf.as_mut_ptr(),
            len: buf.len(),
            _buf: PhantomData,
        }
    }

    /// Copies `src` to `[start, start + src.len())`.
    ///
    /// # Safety
    /// No other job writes or reads that range during the call.
    unsafe fn write(&self, start: usize, src: &[f32]) {
        assert!(start + src.len() <= self.len, "segment out of bounds");
        // SAFETY: in bounds (asserted), and the range is this job's alone (the caller's promise).
        unsafe { std::ptr::copy_nonoverlapping(src.as_ptr(), self.ptr.add(start), src.len()) };
    }
}

/// Below this many multiply-adds per call (`B·H·T²·d_k`), the jobs run on the calling thread:
/// waking rayon's workers costs more than ViT-small's four 50-token heads at batch 1.
const PARALLEL_MIN_MACS: usize = 1 << 20;

/// Runs `f(scratch, sample, head)` for every (sample, head): on rayon's threads when the call is
/// large enough (at batch 1 the heads are what runs in parallel), else in order on this thread.
/// A head's arithmetic is the same either way, so the bits do not depend on the thread count.
fn jobs(n: &Dims, f: impl Fn(&mut Scratch, usize, usize) + Sync) {
    if n.b * n.h * n.t * n.t * n.dk >= PARALLEL_MIN_MACS {
        (0..n.b * n.h)
            .into_par_iter()
            .for_each_init(|| Scratch::new(n), |w, job| f(w, job / n.h, job % n.h));
    } else {
        let mut w = Scratch::new(n);
        for job in 0..n.b * n.h {
            f(&mut w, job / n.h, job % n.h);
        }
    }
}

/// The `qkv` rows `[T, 3d]` of sample `b`.
fn sample<'a>(n: &Dims, qkv: &'a [f32], b: usize) -> &'a [f32] {
    let row = n.t * 3 * n.d();
    &qkv[b * row..(b + 1) * row]
}

/// The context `[B, T, d]`; with `probs_out` (`[B, H, T, T]`), every head's probabilities too.
fn forward(n: &Dims, qkv: &[f32], probs_out: Option<&mut [f32]>) -> Vec<f32> {
    let (t, d, dk, tt) = (n.t, n.d(), n.dk, n.t * n.t);
    let mut ctx = vec![0f32; n.b * t * d];
    let out = Segments::of(&mut ctx);
    let saved = probs_out.map(Segments::of);
    jobs(n, |w, b, h| {
        by_width!(forward_w, n, w, sample(n, qkv, b), h);
        for i in 0..t {
            // SAFETY: row i of sample b, columns of head h: this job's segment alone.
            unsafe { out.write((b * t + i) * d + h * dk, &w.o[i * dk..(i + 1) * dk]) };
        }
        if let Some(saved) = &saved {
            // SAFETY: the [T, T] block of (b, h): this job's alone.
            unsafe { saved.write((b * n.h + h) * tt, &w.p) };
        }
    });
    ctx
}

fn weights(n: &Dims, qkv: &[f32]) -> Vec<f32> {
    let tt = n.t * n.t;
    let mut probs_out = vec![0f32; n.b * n.h * tt];
    let out = Segments::of(&mut probs_out);
    jobs(n, |w, b, h| {
        w.gather(n, n.dk, sample(n, qkv, b), h);
        probs(n, n.dk, &w.q, &w.k, &mut w.p);
        // SAFETY: the [T, T] block of (b, h): this job's alone.
        unsafe { out.write((b * n.h + h) * tt, &w.p) };
    });
    probs_out
}

/// dQKV; `saved`: the forward's probabilities `[B, H, T, T]`, else they are recomputed (the
/// same function of Q and K, so the same bits either way).
fn backward(n: &Dims, qkv: &[f32], g: &[f32], saved: Option<&[f32]>) -> Vec<f32> {
    let (t, d, dk, tt) = (n.t, n.d(), n.dk, n.t * n.t);
    let mut dqkv = vec![0f32; qkv.len()];
    let out = Segments::of(&mut dqkv);
    jobs(n, |w, b, h| {
        let gb = &g[b * t * d..(b + 1) * t * d];
        let p = saved.map(|p| &p[(b * n.h + h) * tt..(b * n.h + h + 1) * tt]);
        by_width!(backward_w, n, w, sample(n, qkv, b), gb, p, h);
        for i in 0..t {
            let row = (b * t + i) * 3 * d + h * dk;
            let seg = i * dk..(i + 1) * dk;
            // SAFETY: the Q, K and V columns of head h in row i of sample b: this job's alone.
            unsafe {
                out.write(row, &w.o[seg.clone()]);
                out.write(row + d, &w.dk[seg.clone()]);
                out.write(row + 2 * d, &w.dv[seg]);
            }
        }
    });
    dqkv
}

/// One head of one sample: `qkv` `[T, 3d]` → that head's context `[T, d_k]` in `w.o`.
#[inline(always)]
fn forward_w(n: &Dims, dk: usize, w: &mut Scratch, qkv: &[f32], h: usize) {
    let t = n.t;
    w.gather(n, dk, qkv, h);
    probs(n, dk, &w.q, &w.k, &mut w.p);
    if n.gemm {
        head_product(t, dk, &mut w.o, &w.p, (t, 1), &w.v);
        return;
    }
    w.o.iter_mut().for_each(|x| *x = 0.0);
    for (i, pi) in w.p.chunks_exact(t).enumerate() {
        let o = &mut w.o[i * dk..(i + 1) * dk];
        for (j, &pij) in pi.iter().enumerate() {
            axpy(o, pij, &w.v[j * dk..(j + 1) * dk]);
        }
    }
}

/// One head of one sample: `qkv` `[T, 3d]` and `dctx` `[T, d]` (and the head's saved
/// probabilities, if any) → that head's dQ, dK, dV, each `[T, d_k]`, in `w.o`, `w.dk`, `w.dv`.
#[inline(always)]
fn backward_w(
    n: &Dims,
    dk: usize,
    w: &mut Scratch,
    qkv: &[f32],
    g: &[f32],
    saved: Option<&[f32]>,
    h: usize,
) {
    let (t, d, s) = (n.t, n.d(), n.scale());
    w.gather(n, dk, qkv, h);
    match saved {
        Some(p) => w.p.copy_from_slice(p),
        None => probs(n, dk, &w.q, &w.k, &mut w.p),
    }
    for i in 0..t {
        w.go[i * dk..(i + 1) * dk].copy_from_slice(&g[i * d + h * dk..i * d + (h + 1) * dk]);
    }
    if n.gemm {
        backward_gemm(t, dk, s, w);
        return;
    }
    w.o.iter_mut().for_each(|x| *x = 0.0);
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
        let qi = &w.q[i * dk..(i + 1) * dk];
        let dqi = &mut w.o[i * dk..(i + 1) * dk];
        for (j, (&pij, &dpj)) in pi.iter().zip(&w.ds).enumerate() {
            let dsij = pij * (dpj - rowdot) * s;
            axpy(dqi, dsij, &w.k[j * dk..(j + 1) * dk]);
            axpy(&mut w.dk[j * dk..(j + 1) * dk], dsij, qi);
            axpy(&mut w.dv[j * dk..(j + 1) * dk], pij, gi);
        }
    }
}

/// The GEMM path of [`backward_w`], from `w.p` (P) and `w.go` (dO): the five products of the
/// loop path as four `[T, T]`-sized GEMMs, the transposes read through strides.
#[inline(always)]
fn backward_gemm(t: usize, dk: usize, s: f32, w: &mut Scratch) {
    // dP = dO Vᵀ.
    matmul(
        (t, t, dk),
        &mut w.dp,
        (t, 1),
        false,
        &w.go,
        (dk, 1),
        &w.v,
        (1, dk),
        1.0,
        false,
    );
    // dS = s · P ⊙ (dP − rowsum(dP ⊙ P)), in place; the row sum in the loop path's order.
    for (dpi, pi) in w.dp.chunks_exact_mut(t).zip(w.p.chunks_exact(t)) {
        let mut rowdot = 0f32;
        for (&dpij, &pij) in dpi.iter().zip(pi) {
            rowdot += dpij * pij;
        }
        for (x, &pij) in dpi.iter_mut().zip(pi) {
            *x = pij * (*x - rowdot) * s;
        }
    }
    // dQ = dS K, dK = dSᵀ Q, dV = Pᵀ dO.
    head_product(t, dk, &mut w.o, &w.dp, (t, 1), &w.k);
    head_product(t, dk, &mut w.dk, &w.dp, (1, t), &w.q);
    head_product(t, dk, &mut w.dv, &w.p, (1, t), &w.go);
}

/// `dst [T, d_k] = lhs [T, T] · rhs [T, d_k]`, `lhs` read through `lhs_strides` (so `(1, T)`
/// is its transpose), serial (the caller is one job of many).
#[inline(always)]
fn head_product(
    t: usize,
    dk: usize,
    dst: &mut [f32],
    lhs: &[f32],
    lhs_strides: (usize, usize),
    rhs: &[f32],
) {
    matmul(
        (t, dk, t),
        dst,
        (dk, 1),
        false,
        lhs,
        lhs_strides,
        rhs,
        (dk, 1),
        1.0,
        false,
    );
}

impl CustomOp1 for Attention {
    fn name(&self) -> &'static str {
        "fused-attention"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let qkv = f32_slice(self.name(), s, l)?;
        let n = Dims::of(self.n_heads, self.gemm_min_tokens, l.shape())?;
        let shape = Shape::from((n.b, n.t, n.d()));
        Ok((CpuStorage::F32(forward(&n, qkv, None)), shape))
    }

    fn bwd(&self, qkv: &Tensor, _ctx: &Tensor, g: &Tensor) -> candle_core::Result<Option<Tensor>> {
        attention_bwd(self, qkv, g, None)
    }
}

fn attention_bwd(
    op: &Attention,
    qkv: &Tensor,
    g: &Tensor,
    saved: Option<&[f32]>,
) -> candle_core::Result<Option<Tensor>> {
    let n = Dims::of(op.n_heads, op.gemm_min_tokens, qkv.shape())?;
    let dqkv = with_f32(op.name(), qkv, |qkv| {
        with_f32(op.name(), g, |g| Ok(backward(&n, qkv, g, saved)))
    })?;
    Ok(Some(cpu_tensor(dqkv, qkv.shape())?))
}

/// [`Attention`] for a graph that will be differentiated: the forward keeps the probabilities
/// `[B, H, T, T]` (one copy per head, 10 MB at the PPO minibatch of 256), so the backward skips
/// recomputing `softmax(s·QKᵀ)` — its bits are the recomputation's.
#[derive(Debug)]
struct AttentionSaving {
    op: Attention,
    probs: OnceLock<Vec<f32>>,
}

impl CustomOp1 for AttentionSaving {
    fn name(&self) -> &'static str {
        "fused-attention"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let qkv = f32_slice(self.name(), s, l)?;
        let n = Dims::of(self.op.n_heads, self.op.gemm_min_tokens, l.shape())?;
        let mut probs = vec![0f32; n.b * n.h * n.t * n.t];
        let ctx = forward(&n, qkv, Some(&mut probs));
        // One forward per op instance (candle applies it once); were it called again on the
        // same input, the probabilities would be the same ones.
        let _ = self.probs.set(probs);
        Ok((CpuStorage::F32(ctx), Shape::from((n.b, n.t, n.d()))))
    }

    fn bwd(&self, qkv: &Tensor, _ctx: &Tensor, g: &Tensor) -> candle_core::Result<Option<Tensor>> {
        attention_bwd(&self.op, qkv, g, self.probs.get().map(Vec::as_slice))
    }
}

/// Multi-head self-attention of `qkv` `[B, T, 3·d]` (per token Q, K, V, each `[H, d_k]`) →
/// context `[B, T, d]`, one autograd node. When `qkv` is tracked for gradients the forward keeps
/// the probabilities for the backward; inference keeps nothing.
pub fn attention(qkv: &Tensor, n_heads: usize) -> candle_core::Result<Tensor> {
    let op = Attention {
        n_heads,
        gemm_min_tokens: GEMM_MIN_TOKENS,
    };
    let qkv = qkv.contiguous()?;
    if qkv.track_op() {
        qkv.apply_op1(AttentionSaving {
            op,
            probs: OnceLock::new(),
        })
    } else {
        qkv.apply_op1(op)
    }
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
