//! Parameter store: every trainable tensor of a network, by name, with seeded initialization.
//!
//! candle's own initializers draw from an unseeded thread RNG, which would break bit-for-bit
//! reproducibility; here every initial value comes from a SplitMix64 stream keyed by the seed,
//! and the names are kept in a sorted map so iteration (saving, optimizers) is deterministic.

use std::collections::BTreeMap;

use candle_core::{DType, Device, Tensor, Var};

use crate::error::{ModelError, Result};
use crate::rng::SplitMix64;

/// How a parameter starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Init {
    /// All zeros (biases).
    Zeros,
    /// A constant (LayerNorm gains, log-std).
    Const(f32),
    /// U(−bound, bound).
    Uniform(f32),
    /// N(0, std²).
    Normal(f32),
}

/// All trainable parameters of one model, by dotted name (`vit.block0.attn.qkv.weight`).
#[derive(Debug)]
pub struct ParamStore {
    vars: BTreeMap<String, Var>,
    /// Inference mode: `[in, out]` copies of 2-D parameters, by the parameter's name (see
    /// [`ParamStore::param_transposed`]). Not parameters themselves: never saved or counted.
    transposed: BTreeMap<String, Var>,
    rng: SplitMix64,
    device: Device,
    mode: ParamMode,
    /// Values of every parameter registered so far (bounded by `limit`).
    total: usize,
    /// Most values this store may hold: [`MAX_PARAMS`], or less for a network a file describes.
    limit: usize,
}

/// Most values one store may hold (2²⁸ f32 = 1 GiB, ~25× the paper network): a configuration
/// read from a file is refused with a typed error before it can ask the allocator for more,
/// which would abort the process instead of failing.
pub const MAX_PARAMS: usize = 1 << 28;

/// Whether layers see their parameters as variables (autograd records every op on them) or as
/// plain tensors sharing the same storage (inference: no graph is built, loads still reach them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamMode {
    /// Gradients flow to every parameter.
    Train,
    /// No autograd graph: fewer allocations per forward pass, nothing retained across calls.
    Inference,
}

impl ParamStore {
    /// An empty store on the CPU whose initial values derive from `seed`.
    pub fn new(seed: u64) -> Self {
        Self::with_mode(seed, ParamMode::Train)
    }

    /// An empty store in the given mode.
    pub fn with_mode(seed: u64, mode: ParamMode) -> Self {
        Self::with_limit(seed, mode, MAX_PARAMS)
    }

    /// An empty store in `mode` that refuses to hold more than `limit` values (at most
    /// [`MAX_PARAMS`]). A network built from a file's own config is limited to the values the
    /// file holds, so a config that asks for more fails before anything larger than the file
    /// is allocated.
    pub fn with_limit(seed: u64, mode: ParamMode, limit: usize) -> Self {
        ParamStore {
            vars: BTreeMap::new(),
            transposed: BTreeMap::new(),
            rng: SplitMix64::new(seed),
            device: Device::Cpu,
            mode,
            total: 0,
            limit: limit.min(MAX_PARAMS),
        }
    }

    /// The mode layers see their parameters in.
    pub fn mode(&self) -> ParamMode {
        self.mode
    }

    /// The device every parameter lives on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Registers a new parameter and returns a tensor that shares its storage (so gradients and
    /// in-place loads reach the layer that holds it).
    pub fn param(&mut self, name: &str, shape: &[usize], init: Init) -> Result<Tensor> {
        if self.vars.contains_key(name) {
            return Err(ModelError::DuplicateParam(name.to_string()));
        }
        let n = shape
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .filter(|&n| n <= self.limit - self.total)
            .ok_or_else(|| {
                ModelError::Config(format!(
                    "parameter `{name}` of shape {shape:?} takes the network past {} values",
                    self.limit
                ))
            })?;
        self.total += n;
        let data: Vec<f32> = match init {
            Init::Zeros => vec![0.0; n],
            Init::Const(c) => vec![c; n],
            Init::Uniform(b) => (0..n)
                .map(|_| (2.0 * self.rng.next_f32() - 1.0) * b)
                .collect(),
            Init::Normal(s) => (0..n).map(|_| self.rng.next_normal() * s).collect(),
        };
        let t = Tensor::from_vec(data, shape, &self.device)?;
        let var = Var::from_tensor(&t)?;
        let out = match self.mode {
            ParamMode::Train => var.as_tensor().clone(),
            ParamMode::Inference => var.as_tensor().detach(),
        };
        self.vars.insert(name.to_string(), var);
        Ok(out)
    }

    /// The transpose of the 2-D parameter `name` as its own contiguous tensor, for layers that
    /// read a weight `[out, in]` as `[in, out]` (the fused linear's inference GEMM reads it
    /// without repacking it on every call). Inference mode only, one per parameter.
    ///
    /// The copy is kept equal to the parameter by [`ParamStore::refresh_transposed`], which
    /// `weights::assign` and [`ParamStore::soft_update`] call after writing: in inference mode,
    /// write parameters only through those two (nothing else in this workspace writes an
    /// inference store; MOD-017 checks that a load into a network that already ran reaches it).
    pub fn param_transposed(&mut self, name: &str) -> Result<Tensor> {
        if self.mode != ParamMode::Inference {
            return Err(ModelError::Config(format!(
                "{name}: transposed copies are for inference-mode stores"
            )));
        }
        if self.transposed.contains_key(name) {
            return Err(ModelError::DuplicateParam(format!("{name} (transposed)")));
        }
        let var = self
            .vars
            .get(name)
            .ok_or_else(|| ModelError::Config(format!("{name}: no such parameter")))?;
        let copy = Var::from_tensor(&var.as_tensor().t()?.contiguous()?)?;
        let out = copy.as_tensor().detach();
        self.transposed.insert(name.to_string(), copy);
        Ok(out)
    }

    /// Rewrites every transposed copy from its parameter (in place, so the layers holding the
    /// copies see the new values). A copy of exact values: no rounding.
    pub fn refresh_transposed(&self) -> Result<()> {
        for (name, copy) in &self.transposed {
            let var = self
                .vars
                .get(name)
                .ok_or_else(|| ModelError::Config(format!("{name}: no such parameter")))?;
            copy.set(&var.as_tensor().t()?.contiguous()?)?;
        }
        Ok(())
    }

    /// Every parameter, sorted by name.
    pub fn vars(&self) -> &BTreeMap<String, Var> {
        &self.vars
    }

    /// The inference-mode transposed copies, by their parameter's name (empty in train mode).
    /// The layers read these in place of the parameters, so a check of what the network reads
    /// covers both.
    pub fn transposed(&self) -> &BTreeMap<String, Var> {
        &self.transposed
    }

    /// Every parameter as a list, in name order (what `candle_nn::AdamW::new` takes).
    pub fn all_vars(&self) -> Vec<Var> {
        self.vars.values().cloned().collect()
    }

    /// Number of scalar parameters.
    pub fn num_params(&self) -> usize {
        self.vars.values().map(|v| v.elem_count()).sum()
    }

    /// Number of scalar parameters whose name starts with `prefix`.
    pub fn num_params_under(&self, prefix: &str) -> usize {
        self.vars
            .iter()
            .filter(|(k, _)| k.starts_with(prefix))
            .map(|(_, v)| v.elem_count())
            .sum()
    }

    /// The bits of every scalar parameter whose name starts with `prefix` ("" for all), in name
    /// order: an exact fingerprint for the determinism checks (equal iff every value is
    /// bit-identical).
    pub fn bits_under(&self, prefix: &str) -> Result<Vec<u32>> {
        let mut out = Vec::with_capacity(self.num_params_under(prefix));
        for (_, v) in self.vars.iter().filter(|(k, _)| k.starts_with(prefix)) {
            let values = v.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            out.extend(values.into_iter().map(f32::to_bits));
        }
        Ok(out)
    }

    /// Polyak update `target ← (1 − τ)·target + τ·source` for every parameter under `target_prefix`
    /// whose counterpart under `source_prefix` exists (SAC target critics).
    pub fn soft_update(&self, target_prefix: &str, source_prefix: &str, tau: f64) -> Result<()> {
        if !(0.0..=1.0).contains(&tau) {
            return Err(ModelError::Config(format!(
                "soft update: tau {tau} outside [0, 1]"
            )));
        }
        for (name, target) in self.vars.range(target_prefix.to_string()..) {
            let Some(rest) = name.strip_prefix(target_prefix) else {
                break;
            };
            let src_name = format!("{source_prefix}{rest}");
            let src = self.vars.get(&src_name).ok_or_else(|| {
                ModelError::Config(format!("soft update: no source parameter `{src_name}`"))
            })?;
            let mixed = ((target.as_tensor() * (1.0 - tau))? + (src.as_tensor() * tau)?)?;
            target.set(&mixed)?;
        }
        self.refresh_transposed()
    }

    /// The dtype of every parameter.
    pub const DTYPE: DType = DType::F32;
}
