//! Building blocks whose backward pass candle records (SPEC §7: candle-nn's fused LayerNorm and
//! `softmax_last_dim` record none, so they are not used anywhere a network trains).
//!
//! Each block runs on the fused kernels of [`crate::kernels`] (one autograd node each, with its
//! own backward), or on the plain candle composition inside [`crate::kernels::unfused`].

use candle_core::{Module, Tensor, D};
use candle_nn::Linear;

use crate::error::Result;
use crate::kernels;
use crate::params::{Init, ParamMode, ParamStore};

/// A fully connected layer `y = x Wᵀ + b`, PyTorch's default U(±1/√fan_in) initialization.
#[derive(Debug, Clone)]
pub struct Dense {
    inner: Linear,
    /// Inference mode: the weight's `[in, out]` copy the fused forward reads (kept equal to the
    /// weight by the parameter store; see [`ParamStore::param_transposed`]).
    weight_t: Option<Tensor>,
    in_dim: usize,
    out_dim: usize,
}

impl Dense {
    /// Registers `{name}.weight` `[out, in]` and `{name}.bias` `[out]`.
    pub fn new(store: &mut ParamStore, name: &str, in_dim: usize, out_dim: usize) -> Result<Self> {
        Self::with_gain(store, name, in_dim, out_dim, 1.0)
    }

    /// As [`Dense::new`] with the weight bound scaled by `gain` (small output layers start near 0).
    pub fn with_gain(
        store: &mut ParamStore,
        name: &str,
        in_dim: usize,
        out_dim: usize,
        gain: f32,
    ) -> Result<Self> {
        let bound = gain / (in_dim.max(1) as f32).sqrt();
        let w = store.param(
            &format!("{name}.weight"),
            &[out_dim, in_dim],
            Init::Uniform(bound),
        )?;
        let b = store.param(&format!("{name}.bias"), &[out_dim], Init::Zeros)?;
        let weight_t = match store.mode() {
            ParamMode::Inference => Some(store.param_transposed(&format!("{name}.weight"))?),
            ParamMode::Train => None,
        };
        Ok(Dense {
            inner: Linear::new(w, Some(b)),
            weight_t,
            in_dim,
            out_dim,
        })
    }

    /// Applies the layer over the last dimension of `x` (any leading dimensions).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        match (self.inner.bias(), &self.weight_t) {
            (Some(b), Some(wt)) if kernels::fused_enabled() => {
                Ok(kernels::linear_inference(x, self.inner.weight(), wt, b)?)
            }
            (Some(b), _) if kernels::fused_enabled() => {
                Ok(kernels::linear(x, self.inner.weight(), b)?)
            }
            _ => Ok(self.inner.forward(x)?),
        }
    }

    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.in_dim
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }
}

/// Layer normalization over the last dimension, written with differentiable primitives.
#[derive(Debug, Clone)]
pub struct LayerNorm {
    gamma: Tensor,
    beta: Tensor,
    eps: f64,
}

impl LayerNorm {
    /// Registers `{name}.weight` (ones) and `{name}.bias` (zeros) of width `dim`.
    pub fn new(store: &mut ParamStore, name: &str, dim: usize, eps: f64) -> Result<Self> {
        let gamma = store.param(&format!("{name}.weight"), &[dim], Init::Const(1.0))?;
        let beta = store.param(&format!("{name}.bias"), &[dim], Init::Zeros)?;
        Ok(LayerNorm { gamma, beta, eps })
    }

    /// `(x − mean) / √(var + ε) · γ + β` over the last dimension.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        if kernels::fused_enabled() {
            return Ok(kernels::layer_norm(x, &self.gamma, &self.beta, self.eps)?);
        }
        let mean = x.mean_keepdim(D::Minus1)?;
        let xc = x.broadcast_sub(&mean)?;
        let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
        let xn = xc.broadcast_div(&(var + self.eps)?.sqrt()?)?;
        Ok(xn.broadcast_mul(&self.gamma)?.broadcast_add(&self.beta)?)
    }
}

/// Softmax over the last dimension from differentiable primitives (max-shifted for stability).
pub fn softmax_last(x: &Tensor) -> Result<Tensor> {
    if kernels::fused_enabled() {
        return Ok(kernels::softmax_last(x)?);
    }
    Ok(candle_nn::ops::softmax(x, D::Minus1)?)
}

/// GELU, erf form (the encoder MLP's and the vector tokenizers' activation).
pub fn gelu(x: &Tensor) -> Result<Tensor> {
    if kernels::fused_enabled() {
        return Ok(kernels::gelu_erf(x)?);
    }
    Ok(x.gelu_erf()?)
}
