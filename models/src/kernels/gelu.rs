//! GELU, erf form (the one the encoder MLP uses, SPEC §7): `y = x · Φ(x)`, backward
//! `Φ(x) + x · φ(x)`, with the vectorizable [`vmath::erf`] and [`vmath::exp`] (within 5e-7 and
//! 2 ulp; candle's `gelu_erf` calls libm's `erff` one element at a time), each map compiled for
//! AVX2 too and chosen at run time ([`super::simd`]; the same bits either way).

use candle_core::{bail, CpuStorage, CustomOp1, Layout, Shape, Tensor};
use rayon::prelude::*;
use std::f32::consts::FRAC_1_SQRT_2;
use std::sync::OnceLock;

use super::simd::avx2_dispatch;
use super::{cpu_tensor, f32_slice, vmath, with_f32};

/// 1/√(2π), the standard normal density's scale.
const INV_SQRT_2PI: f32 = 0.398_942_3;

/// From this many elements on, the map runs in chunks on rayon's threads (the paper preset's
/// MLP at batch 1 is 186 × 1024; one thread took 2× candle's threaded GELU there). Each element
/// is computed alone, so the bits do not depend on the split.
const PARALLEL_MIN_ELEMS: usize = 1 << 16;
const CHUNK: usize = 1 << 14;

/// Runs `f(out_chunk, input_chunks)` over `out` and the `N` inputs (each as long as `out`: the
/// callers' tensors share one shape), in parallel chunks when large.
fn elementwise<const N: usize>(
    out: &mut [f32],
    inputs: [&[f32]; N],
    f: impl Fn(&mut [f32], [&[f32]; N]) + Sync,
) {
    debug_assert!(inputs.iter().all(|x| x.len() == out.len()));
    if out.len() < PARALLEL_MIN_ELEMS {
        f(out, inputs);
    } else {
        out.par_chunks_mut(CHUNK).enumerate().for_each(|(c, o)| {
            let off = c * CHUNK;
            f(o, inputs.map(|x| &x[off..off + o.len()]));
        });
    }
}

avx2_dispatch! {
    /// `y = x · Φ(x)`.
    fn gelu_slice(y: &mut [f32], x: &[f32]) {
        for (o, &v) in y.iter_mut().zip(x) {
            *o = gelu_of(v, erf_half(v));
        }
    }
}

avx2_dispatch! {
    /// `x ← x · Φ(x)` in place: [`gelu_slice`]'s arithmetic, so its bits (the fixed-memory
    /// runtime's MLP, which has no second buffer to write into).
    pub(crate) fn gelu_in_place(x: &mut [f32]) {
        for v in x.iter_mut() {
            *v = gelu_of(*v, erf_half(*v));
        }
    }
}

avx2_dispatch! {
    /// `e = erf(x/√2)`.
    fn erf_half_slice(e: &mut [f32], x: &[f32]) {
        for (o, &v) in e.iter_mut().zip(x) {
            *o = erf_half(v);
        }
    }
}

avx2_dispatch! {
    /// `y` from `x` and its `erf(x/√2)`.
    fn gelu_from_erf_slice(y: &mut [f32], x: &[f32], e: &[f32]) {
        for ((o, &v), &ei) in y.iter_mut().zip(x).zip(e) {
            *o = gelu_of(v, ei);
        }
    }
}

avx2_dispatch! {
    /// `dx = ∂y/∂x · g` from `x`, its `erf(x/√2)` and `g`.
    fn grad_slice(dx: &mut [f32], x: &[f32], e: &[f32], g: &[f32]) {
        for (((o, &v), &ei), &gi) in dx.iter_mut().zip(x).zip(e).zip(g) {
            *o = grad_of(v, ei, gi);
        }
    }
}

avx2_dispatch! {
    /// `dx = ∂y/∂x · g` from `x` and `g`, erf evaluated afresh.
    fn grad_fresh_slice(dx: &mut [f32], x: &[f32], g: &[f32]) {
        for ((o, &v), &gi) in dx.iter_mut().zip(x).zip(g) {
            *o = grad_of(v, erf_half(v), gi);
        }
    }
}

/// `erf(x/√2)`, the one transcendental of the forward.
#[inline(always)]
fn erf_half(v: f32) -> f32 {
    vmath::erf(v * FRAC_1_SQRT_2)
}

/// `y` from `x` and its `erf(x/√2)`, in `Tensor::gelu_erf`'s order of operations.
#[inline(always)]
fn gelu_of(v: f32, e: f32) -> f32 {
    (e + 1.0) * 0.5 * v
}

/// `∂y/∂x · g` from `x`, its `erf(x/√2)` and `g`: `Φ(x) + x·φ(x)`, `Φ = (1 + erf)/2`.
#[inline(always)]
fn grad_of(v: f32, e: f32, g: f32) -> f32 {
    let cdf = 0.5 * (1.0 + e);
    let pdf = INV_SQRT_2PI * vmath::exp(-0.5 * v * v);
    g * (cdf + v * pdf)
}

/// The fused GELU op; apply it through [`gelu_erf`].
#[derive(Debug, Clone, Copy)]
pub struct GeluErf;

impl CustomOp1 for GeluErf {
    fn name(&self) -> &'static str {
        "fused-gelu-erf"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = f32_slice(self.name(), s, l)?;
        let mut y = vec![0f32; x.len()];
        elementwise(&mut y, [x], |y, [x]| gelu_slice(y, x));
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, x: &Tensor, _y: &Tensor, g: &Tensor) -> candle_core::Result<Option<Tensor>> {
        gelu_bwd(self.name(), x, g, None)
    }
}

fn gelu_bwd(
    name: &str,
    x: &Tensor,
    g: &Tensor,
    saved_erf: Option<&[f32]>,
) -> candle_core::Result<Option<Tensor>> {
    let dx = with_f32(name, x, |x| {
        with_f32(name, g, |g| {
            if g.len() != x.len() {
                bail!("{name}: gradient of {} elements for {}", g.len(), x.len());
            }
            let mut dx = vec![0f32; x.len()];
            match saved_erf {
                Some(e) if e.len() == x.len() => {
                    elementwise(&mut dx, [x, e, g], |dx, [x, e, g]| grad_slice(dx, x, e, g));
                }
                _ => elementwise(&mut dx, [x, g], |dx, [x, g]| grad_fresh_slice(dx, x, g)),
            }
            Ok(dx)
        })
    })?;
    Ok(Some(cpu_tensor(dx, x.shape())?))
}

/// [`GeluErf`] for a graph that will be differentiated: the forward keeps `erf(x/√2)` of every
/// element, so the backward does not evaluate erf again (the same values, so the same bits).
#[derive(Debug)]
struct GeluSaving {
    erf: OnceLock<Vec<f32>>,
}

impl CustomOp1 for GeluSaving {
    fn name(&self) -> &'static str {
        "fused-gelu-erf"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = f32_slice(self.name(), s, l)?;
        let mut e = vec![0f32; x.len()];
        elementwise(&mut e, [x], |e, [x]| erf_half_slice(e, x));
        let mut y = vec![0f32; x.len()];
        elementwise(&mut y, [x, &e], |y, [x, e]| gelu_from_erf_slice(y, x, e));
        // One forward per op instance (candle applies it once).
        let _ = self.erf.set(e);
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, x: &Tensor, _y: &Tensor, g: &Tensor) -> candle_core::Result<Option<Tensor>> {
        gelu_bwd(self.name(), x, g, self.erf.get().map(Vec::as_slice))
    }
}

/// `x · Φ(x)` elementwise on an f32 CPU tensor, one autograd node; when `x` is tracked for
/// gradients the forward keeps `erf(x/√2)` for the backward.
pub fn gelu_erf(x: &Tensor) -> candle_core::Result<Tensor> {
    let x = x.contiguous()?;
    if x.track_op() {
        x.apply_op1(GeluSaving {
            erf: OnceLock::new(),
        })
    } else {
        x.apply_op1(GeluErf)
    }
}
