//! GELU, erf form (the one the encoder MLP uses, SPEC §7): `y = x · Φ(x)`, with candle's own
//! `erf_f32` so the forward matches `Tensor::gelu_erf` exactly; backward `Φ(x) + x · φ(x)`.

use candle_core::cpu::erf::erf_f32;
use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};
use rayon::prelude::*;
use std::f32::consts::FRAC_1_SQRT_2;

use super::{cpu_tensor, f32_slice, with_f32};

/// 1/√(2π), the standard normal density's scale.
const INV_SQRT_2PI: f32 = 0.398_942_3;

/// From this many elements on, the map runs in chunks on rayon's threads (the paper preset's
/// MLP at batch 1 is 186 × 1024; one thread took 2× candle's threaded GELU there). Each element
/// is computed alone, so the bits do not depend on the split.
const PARALLEL_MIN_ELEMS: usize = 1 << 16;
const CHUNK: usize = 1 << 14;

/// `out[i] = f(a[i], b[i])`, in parallel chunks when large.
fn elementwise(out: &mut [f32], a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32 + Sync) {
    let run = |o: &mut [f32], a: &[f32], b: &[f32]| {
        for ((o, &a), &b) in o.iter_mut().zip(a).zip(b) {
            *o = f(a, b);
        }
    };
    if out.len() < PARALLEL_MIN_ELEMS {
        run(out, a, b);
    } else {
        out.par_chunks_mut(CHUNK)
            .zip(a.par_chunks(CHUNK).zip(b.par_chunks(CHUNK)))
            .for_each(|(o, (a, b))| run(o, a, b));
    }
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
        elementwise(&mut y, x, x, |v, _| {
            (erf_f32(v * FRAC_1_SQRT_2) + 1.0) * 0.5 * v
        });
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, x: &Tensor, _y: &Tensor, g: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let dx = with_f32(self.name(), x, |x| {
            with_f32(self.name(), g, |g| {
                let mut dx = vec![0f32; x.len()];
                elementwise(&mut dx, x, g, |v, gi| {
                    let cdf = 0.5 * (1.0 + erf_f32(v * FRAC_1_SQRT_2));
                    let pdf = INV_SQRT_2PI * (-0.5 * v * v).exp();
                    gi * (cdf + v * pdf)
                });
                Ok(dx)
            })
        })?;
        Ok(Some(cpu_tensor(dx, x.shape())?))
    }
}

/// `x · Φ(x)` elementwise on an f32 CPU tensor, one autograd node.
pub fn gelu_erf(x: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op1(GeluErf)
}
