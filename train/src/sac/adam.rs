//! Adam over a named group of parameters, with its moments exposed for checkpoints (candle's
//! `AdamW` keeps them private, which would make a resumed run drift from an uninterrupted one).

use models::candle_core::backprop::GradStore;
use models::candle_core::{Tensor, Var};

use super::error::{Result, SacError};

/// Adam (β₁ 0.9, β₂ 0.999, ε 1e-8 unless set), no weight decay.
#[derive(Debug)]
pub struct Adam {
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    t: u64,
    names: Vec<String>,
    vars: Vec<Var>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
}

impl Adam {
    /// An optimizer over `params` (name, variable), zero moments.
    pub fn new(params: Vec<(String, Var)>, lr: f64) -> Result<Self> {
        if !(lr.is_finite() && lr > 0.0) {
            return Err(SacError::Config(format!("learning rate {lr}")));
        }
        let mut names = Vec::with_capacity(params.len());
        let mut vars = Vec::with_capacity(params.len());
        let mut m = Vec::with_capacity(params.len());
        let mut v = Vec::with_capacity(params.len());
        for (n, var) in params {
            m.push(var.as_tensor().zeros_like()?);
            v.push(var.as_tensor().zeros_like()?);
            names.push(n);
            vars.push(var);
        }
        Ok(Adam {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            t: 0,
            names,
            vars,
            m,
            v,
        })
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// One step over every parameter that has a gradient in `grads`.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.t += 1;
        let t = self.t as i32;
        let c1 = 1.0 - self.beta1.powi(t);
        let c2 = 1.0 - self.beta2.powi(t);
        for i in 0..self.vars.len() {
            let Some(g) = grads.get(self.vars[i].as_tensor()) else {
                continue;
            };
            let g = g.detach();
            let m = ((&self.m[i] * self.beta1)? + (&g * (1.0 - self.beta1))?)?;
            let v = ((&self.v[i] * self.beta2)? + (g.sqr()? * (1.0 - self.beta2))?)?;
            let denom = ((&v / c2)?.sqrt()? + self.eps)?;
            let delta = ((&m / c1)? / denom)?;
            let w = (self.vars[i].as_tensor().detach() - (delta * self.lr)?)?;
            self.vars[i].set(&w)?;
            self.m[i] = m;
            self.v[i] = v;
        }
        Ok(())
    }

    /// The state as named tensors under `prefix` (moments per parameter, step count apart).
    pub fn state(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.names.len());
        for (i, n) in self.names.iter().enumerate() {
            out.push((format!("{prefix}.m.{n}"), self.m[i].clone()));
            out.push((format!("{prefix}.v.{n}"), self.v[i].clone()));
        }
        out
    }

    /// Restores the moments saved by [`Adam::state`] and the step count; every parameter must
    /// be present with its shape.
    pub fn restore(
        &mut self,
        prefix: &str,
        t: u64,
        get: &dyn Fn(&str) -> Option<Tensor>,
    ) -> Result<()> {
        let mut m = Vec::with_capacity(self.names.len());
        let mut v = Vec::with_capacity(self.names.len());
        for (i, n) in self.names.iter().enumerate() {
            for (dst, kind) in [(&mut m, "m"), (&mut v, "v")] {
                let key = format!("{prefix}.{kind}.{n}");
                let x =
                    get(&key).ok_or_else(|| SacError::Checkpoint(format!("missing `{key}`")))?;
                if x.dims() != self.vars[i].as_tensor().dims() {
                    return Err(SacError::Checkpoint(format!(
                        "`{key}` has shape {:?}",
                        x.dims()
                    )));
                }
                dst.push(x);
            }
        }
        self.m = m;
        self.v = v;
        self.t = t;
        Ok(())
    }
}
