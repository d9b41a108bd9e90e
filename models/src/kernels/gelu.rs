//! GELU, erf form (the one the encoder MLP uses, SPEC §7): `y = x · Φ(x)`, backward
//! `Φ(x) + x · φ(x)`, with the vectorizable [`vmath::erf`] and [`vmath::exp`] (within 5e-7 and
//! 2 ulp; candle's `gelu_erf` calls libm's `erff` one element at a time).
use candle_core::{bail, CpuStorage, CustomOp1, Layout, Shape, Tensor};
use rayon::prelude::*;
use std::f32::consts::FRAC_1_SQRT_2;
use std::sync::OnceLock;

use super::{cpu_tensor, f32_slice, vmath, with_f32};

/// 1/√(2π), the standard normal density's scale.
const INV_SQRT_2PI: f32 = 0.398_942_3;

/// From this many elements on, the map runs in chunks on rayon's threads (the paper preset's
/// MLP at batch 1 is 186 × 1024; one thread took 2× candle's threaded GELU there). Each element
/// is computed alone, so the bits do not depend on the split.
const PARALLEL_MIN_ELEMS: usize = 1 << 16;
const CHUNK: usize = 1 << 14;

/// `out[i] = f([a[i], b[i], …])` over the `N` inputs, each as long as `out` (the callers'
/// tensors share one shape), in parallel chunks when large.
fn elementwise<const N: usize>(
    out: &mut [f32],
    inputs: [&[f32]; N],
    f: impl Fn([f32; N]) -> f32 + Sync,
) {
    debug_assert!(inputs.iter().all(|x| x.len() == out.len()));
    let run = |o: &mut [f32], off: usize| {
        let ins = inputs.map(|x| &x[off..off + o.len()]);
        for (i, o) in o.iter_mut().enumerate() {
            *o = f(ins.map(|x| x[i]));
        }
    };
    if out.len() < PARALLEL_MIN_ELEMS {
        run(out, 0);
    } else {
        out.par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(c, o)| run(o, c * CHUNK));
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
        elementwise(&mut y, [x], |[v]| gelu_of(v, erf_half(v)));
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
                    elementwise(&mut dx, [x, e, g], |[v, e, gi]| grad_of(v, e, gi));
                }
                _ => elementwise(&mut dx, [x, g], |[v, gi]| grad_of(v, erf_half(v), gi)),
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
        elementwise(&mut e, [x], |[v]| erf_half(v));
        let mut y = vec![0f32; x.len()];
        elementwise(&mut y, [x, &e], |[v, e]| gelu_of(v, e));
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
