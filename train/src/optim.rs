//! The trainers' one optimizer: Adam, with optional global gradient-norm clipping (candle has
//! no clipping), its moments held as parameters of their own store so a checkpoint saves them
//! exactly (candle's `AdamW` keeps them private, which would make a resumed run drift from an
//! uninterrupted one). PPO, behaviour cloning and SAC's four optimizers all use it.

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};
use models::params::{Init, ParamStore};

use crate::error::{Result, TrainError};

/// Adam's settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamConfig {
    /// β₁.
    pub beta1: f64,
    /// β₂.
    pub beta2: f64,
    /// ε.
    pub eps: f64,
}

impl Default for AdamConfig {
    /// PPO's and behaviour cloning's settings (ε 1e-5, as SB3's PPO).
    fn default() -> Self {
        AdamConfig {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-5,
        }
    }
}

impl AdamConfig {
    /// SAC's settings (ε 1e-8, the SAC paper's Adam).
    pub const SAC: AdamConfig = AdamConfig {
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
    };
}

/// The global L2 norm of every gradient in `grads` over `vars` (a variable with no gradient
/// contributes nothing).
pub fn global_grad_norm(vars: &[(String, Var)], grads: &GradStore) -> Result<f64> {
    let mut sq = 0.0f64;
    for (_, v) in vars {
        if let Some(g) = grads.get(v.as_tensor()) {
            sq += f64::from(g.sqr()?.sum_all()?.to_scalar::<f32>()?);
        }
    }
    Ok(sq.sqrt())
}

/// The factor that brings a gradient of global norm `norm` within `max_norm` (1 if it is).
pub fn clip_scale(norm: f64, max_norm: f64) -> f64 {
    if norm > max_norm && norm.is_finite() {
        max_norm / (norm + 1e-6)
    } else if norm.is_finite() {
        1.0
    } else {
        0.0
    }
}

/// Adam over a fixed list of variables.
#[derive(Debug)]
pub struct Adam {
    cfg: AdamConfig,
    vars: Vec<(String, Var)>,
    moments: ParamStore,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: u64,
}

impl Adam {
    /// Zero moments for every variable of `params`.
    pub fn new(params: &ParamStore, cfg: AdamConfig) -> Result<Self> {
        let vars: Vec<(String, Var)> = params
            .vars()
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        Self::over(vars, cfg)
    }

    /// Zero moments for the named variables `vars` (a group of a store, or a lone variable).
    pub fn over(vars: Vec<(String, Var)>, cfg: AdamConfig) -> Result<Self> {
        let mut moments = ParamStore::new(0);
        let mut m = Vec::with_capacity(vars.len());
        let mut v = Vec::with_capacity(vars.len());
        for (name, var) in &vars {
            let dims = var.as_tensor().dims().to_vec();
            m.push(moments.param(&format!("m.{name}"), &dims, Init::Zeros)?);
            v.push(moments.param(&format!("v.{name}"), &dims, Init::Zeros)?);
        }
        Ok(Adam {
            cfg,
            vars,
            moments,
            m,
            v,
            step: 0,
        })
    }

    /// The variables optimized, in name order.
    pub fn vars(&self) -> &[(String, Var)] {
        &self.vars
    }

    /// The moments (for checkpoints).
    pub fn moments(&self) -> &ParamStore {
        &self.moments
    }

    /// Steps taken.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// Restores the step count (the moments are restored through [`Adam::moments`]).
    pub fn set_step_count(&mut self, step: u64) {
        self.step = step;
    }

    /// One step at learning rate `lr`, the gradients first brought within a global norm of
    /// `max_grad_norm` ([`clip_scale`]). Returns the global gradient norm before clipping.
    pub fn step(&mut self, grads: &GradStore, lr: f64, max_grad_norm: f64) -> Result<f64> {
        let norm = global_grad_norm(&self.vars, grads)?;
        self.update(grads, lr, Some(clip_scale(norm, max_grad_norm)))?;
        Ok(norm)
    }

    /// One step at learning rate `lr` on the gradients as they are (SAC's updates: no norm is
    /// computed, so none costs time).
    pub fn step_unclipped(&mut self, grads: &GradStore, lr: f64) -> Result<()> {
        self.update(grads, lr, None)
    }

    fn update(&mut self, grads: &GradStore, lr: f64, scale: Option<f64>) -> Result<()> {
        self.step += 1;
        let AdamConfig { beta1, beta2, eps } = self.cfg;
        let bc1 = 1.0 - beta1.powf(self.step as f64);
        let bc2 = 1.0 - beta2.powf(self.step as f64);
        let moments = self.moments.vars();
        for (i, (name, var)) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let g = match scale {
                Some(k) => (g * k)?,
                None => g.detach(),
            };
            let m = ((&self.m[i] * beta1)? + (&g * (1.0 - beta1))?)?;
            let v = ((&self.v[i] * beta2)? + (g.sqr()? * (1.0 - beta2))?)?;
            let update = ((&m / bc1)? / ((&v / bc2)?.sqrt()? + eps)?)?;
            var.set(&(var.as_tensor() - (update * lr)?)?)?;
            // The moment tensors share storage with these variables (ParamStore::param).
            if let (Some(mv), Some(vv)) = (
                moments.get(&format!("m.{name}")),
                moments.get(&format!("v.{name}")),
            ) {
                mv.set(&m)?;
                vv.set(&v)?;
            }
        }
        Ok(())
    }

    /// The moments as named tensors under `prefix` (`{prefix}.m.{name}`, `{prefix}.v.{name}`),
    /// for a checkpoint that stores several optimizers in one file.
    pub fn state(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.vars.len());
        for (i, (n, _)) in self.vars.iter().enumerate() {
            out.push((format!("{prefix}.m.{n}"), self.m[i].clone()));
            out.push((format!("{prefix}.v.{n}"), self.v[i].clone()));
        }
        out
    }

    /// Restores the moments saved by [`Adam::state`] and the step count; every variable must
    /// be present with its shape.
    pub fn restore(
        &mut self,
        prefix: &str,
        step: u64,
        get: &dyn Fn(&str) -> Option<Tensor>,
    ) -> Result<()> {
        let moments = self.moments.vars();
        for (n, var) in &self.vars {
            for kind in ["m", "v"] {
                let key = format!("{prefix}.{kind}.{n}");
                let x =
                    get(&key).ok_or_else(|| TrainError::Checkpoint(format!("missing `{key}`")))?;
                if x.dims() != var.as_tensor().dims() {
                    return Err(TrainError::Checkpoint(format!(
                        "`{key}` has shape {:?}",
                        x.dims()
                    )));
                }
                let slot = moments
                    .get(&format!("{kind}.{n}"))
                    .ok_or_else(|| TrainError::Checkpoint(format!("no moment `{kind}.{n}`")))?;
                slot.set(&x)?;
            }
        }
        self.step = step;
        Ok(())
    }
}
