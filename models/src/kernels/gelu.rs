//! GELU, erf form (the one the encoder MLP uses, SPEC §7): `y = x · Φ(x)`, with candle's own
//! `erf_f32` so the forward matches `Tensor::gelu_erf` exactly; backward `Φ(x) + x · φ(x)`.

use candle_core::cpu::erf::erf_f32;
use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};
use std::f32::consts::FRAC_1_SQRT_2;

use super::{cpu_tensor, f32_slice, with_f32};

/// 1/√(2π), the standard normal density's scale.
const INV_SQRT_2PI: f32 = 0.398_942_3;

/// The fused GELU op; apply it through [`gelu_erf`].
#[derive(Debug, Clone, Copy)]
pub struct GeluErf;

impl CustomOp1 for GeluErf {
    fn name(&self) -> &'static str {
        "fused-gelu-erf"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = f32_slice(self.name(), s, l)?;
        let y = x
            .iter()
            .map(|&v| (erf_f32(v * FRAC_1_SQRT_2) + 1.0) * 0.5 * v)
            .collect();
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, x: &Tensor, _y: &Tensor, g: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let dx = with_f32(self.name(), x, |x| {
            with_f32(self.name(), g, |g| {
                Ok(x.iter()
                    .zip(g)
                    .map(|(&v, &gi)| {
                        let cdf = 0.5 * (1.0 + erf_f32(v * FRAC_1_SQRT_2));
                        let pdf = INV_SQRT_2PI * (-0.5 * v * v).exp();
                        gi * (cdf + v * pdf)
                    })
                    .collect())
            })
        })?;
        Ok(Some(cpu_tensor(dx, x.shape())?))
    }
}

/// `x · Φ(x)` elementwise on an f32 CPU tensor, one autograd node.
pub fn gelu_erf(x: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op1(GeluErf)
}
