//! The SAC-CNN baseline's networks: CNN encoder, twin Q critics, target copies of the critics
//! and of the encoder, and a tanh-squashed Gaussian actor with state-dependent σ.

use std::path::Path;

use candle_core::{Tensor, D};

use crate::cnn::CnnEncoder;
use crate::config::SacConfig;
use crate::error::{config_err, ModelError, Result};
use crate::layers::Dense;
use crate::params::{ParamMode, ParamStore};
use crate::weights;

/// The weight-file kind of [`SacNetworks`].
pub const SAC_KIND: &str = "sac";
const LN_2PI: f64 = 1.837_877_066_409_345_5;
/// Keeps log(1 − tanh²) finite where tanh saturates (SAC's usual ε).
pub const SQUASH_EPS: f64 = 1e-6;
/// Teacher actions are pulled this far inside ±1 before atanh (behaviour cloning by
/// likelihood): a saturated MPC command would otherwise sit at u = ±∞.
pub const BC_ACTION_LIMIT: f64 = 0.995;

/// Q(z, a) = MLP([z, a]) → scalar.
#[derive(Debug, Clone)]
pub struct QNetwork {
    fc1: Dense,
    fc2: Dense,
    out: Dense,
}

impl QNetwork {
    /// Registers `{name}.fc1`, `{name}.fc2`, `{name}.out` for z of width `z`, actions of width
    /// `a`, hidden width `h`.
    pub fn new(store: &mut ParamStore, name: &str, z: usize, a: usize, h: usize) -> Result<Self> {
        Ok(QNetwork {
            fc1: Dense::new(store, &format!("{name}.fc1"), z + a, h)?,
            fc2: Dense::new(store, &format!("{name}.fc2"), h, h)?,
            out: Dense::new(store, &format!("{name}.out"), h, 1)?,
        })
    }

    /// Q `[B]`.
    pub fn forward(&self, z: &Tensor, a: &Tensor) -> Result<Tensor> {
        let x = Tensor::cat(&[z, a], D::Minus1)?;
        let h = self.fc2.forward(&self.fc1.forward(&x)?.relu()?)?.relu()?;
        Ok(self.out.forward(&h)?.squeeze(D::Minus1)?)
    }
}

/// The squashed Gaussian actor: a = tanh(μ + σ ⊙ ε).
#[derive(Debug, Clone)]
pub struct SquashedGaussianActor {
    fc1: Dense,
    fc2: Dense,
    mean: Dense,
    log_std: Dense,
    bounds: [f32; 2],
}

impl SquashedGaussianActor {
    fn new(store: &mut ParamStore, cfg: &SacConfig) -> Result<Self> {
        let (z, h, a) = (cfg.encoder.z_dim, cfg.hidden, cfg.action_dim);
        Self::with_dims(store, "sac.actor", [z, h, a], cfg.log_std_bounds)
    }

    /// An actor under `{name}.` for `[z, hidden, action]` widths (the trainers' toy task builds
    /// one over its 2-D state).
    pub fn with_dims(
        store: &mut ParamStore,
        name: &str,
        [z, h, a]: [usize; 3],
        bounds: [f32; 2],
    ) -> Result<Self> {
        if bounds[0].partial_cmp(&bounds[1]) != Some(std::cmp::Ordering::Less) {
            return config_err("sac actor: log-std bounds not increasing");
        }
        Ok(SquashedGaussianActor {
            fc1: Dense::new(store, &format!("{name}.fc1"), z, h)?,
            fc2: Dense::new(store, &format!("{name}.fc2"), h, h)?,
            mean: Dense::new(store, &format!("{name}.mean"), h, a)?,
            log_std: Dense::new(store, &format!("{name}.log_std"), h, a)?,
            bounds,
        })
    }

    /// (μ, log σ), log σ squashed smoothly into the bounds (a clamp would stop its gradient).
    pub fn dist(&self, z: &Tensor) -> Result<(Tensor, Tensor)> {
        let h = self.fc2.forward(&self.fc1.forward(z)?.relu()?)?.relu()?;
        let [lo, hi] = self.bounds;
        let half = 0.5 * (hi - lo) as f64;
        let raw = self.log_std.forward(&h)?.tanh()?;
        Ok((self.mean.forward(&h)?, raw.affine(half, lo as f64 + half)?))
    }

    /// A reparameterized sample for standard normal `eps` `[B, A]`: (a `[B, A]`, log π(a|z) `[B]`).
    pub fn sample(&self, z: &Tensor, eps: &Tensor) -> Result<(Tensor, Tensor)> {
        let (mu, log_std) = self.dist(z)?;
        let u = (&mu + eps.mul(&log_std.exp()?)?)?;
        let a = u.tanh()?;
        let gauss = ((eps.sqr()? * -0.5)? - &log_std)?.affine(1.0, -0.5 * LN_2PI)?;
        let jac = (1.0 - a.sqr()?)?.affine(1.0, SQUASH_EPS)?.log()?;
        Ok((a, (gauss - jac)?.sum(D::Minus1)?))
    }

    /// log π(a|z) `[B]` of given actions `a` `[B, A]` (behaviour cloning): a is pulled inside
    /// ±[`BC_ACTION_LIMIT`], then u = atanh(a) is scored under N(μ, σ²) with the tanh correction.
    pub fn log_prob(&self, z: &Tensor, a: &Tensor) -> Result<Tensor> {
        let (mu, log_std) = self.dist(z)?;
        let a = a.clamp(-BC_ACTION_LIMIT as f32, BC_ACTION_LIMIT as f32)?;
        // atanh(a) = ½ ln((1 + a) / (1 − a)).
        let u = (((&a + 1.0)?.log()? - (1.0 - &a)?.log()?)? * 0.5)?;
        let eps = ((u - mu)? / log_std.exp()?)?;
        let gauss = ((eps.sqr()? * -0.5)? - &log_std)?.affine(1.0, -0.5 * LN_2PI)?;
        let jac = (1.0 - a.sqr()?)?.affine(1.0, SQUASH_EPS)?.log()?;
        Ok((gauss - jac)?.sum(D::Minus1)?)
    }

    /// The deterministic action tanh(μ) used at evaluation.
    pub fn mean_action(&self, z: &Tensor) -> Result<Tensor> {
        Ok(self.dist(z)?.0.tanh()?)
    }
}

/// Everything SAC-CNN trains, plus the target critics and the target encoder (updated by
/// Polyak averaging, not by gradients). Parameters under `cnn.`, `cnn_target.`, `sac.actor.`,
/// `sac.q1.`, `sac.q2.`, `sac.q1_target.`, `sac.q2_target.`.
#[derive(Debug)]
pub struct SacNetworks {
    cfg: SacConfig,
    store: ParamStore,
    /// The CNN encoder.
    pub encoder: CnnEncoder,
    /// Target of `encoder` (feeds the critics' bootstrap target, as in SAC-AE and DrQ).
    pub encoder_target: CnnEncoder,
    /// The actor.
    pub actor: SquashedGaussianActor,
    /// First critic.
    pub q1: QNetwork,
    /// Second critic.
    pub q2: QNetwork,
    /// Target of `q1`.
    pub q1_target: QNetwork,
    /// Target of `q2`.
    pub q2_target: QNetwork,
}

impl SacNetworks {
    /// Prefixes of the parameters that gradients train (the targets are not among them).
    pub const TRAINED_PREFIXES: [&'static str; 4] = ["cnn.", "sac.actor.", "sac.q1.", "sac.q2."];

    /// Builds the networks; the targets start as exact copies of the critics and encoder.
    pub fn new(cfg: &SacConfig, seed: u64) -> Result<Self> {
        Self::with_mode(cfg, seed, ParamMode::Train)
    }

    /// [`SacNetworks::new`] with parameters in `mode` (inference: no autograd graph).
    pub fn with_mode(cfg: &SacConfig, seed: u64, mode: ParamMode) -> Result<Self> {
        Self::build(cfg, ParamStore::with_mode(seed, mode))
    }

    /// The networks of `cfg` with their parameters registered in `store`.
    fn build(cfg: &SacConfig, mut store: ParamStore) -> Result<Self> {
        if cfg.hidden == 0
            || cfg.action_dim == 0
            || cfg.log_std_bounds[0].partial_cmp(&cfg.log_std_bounds[1])
                != Some(std::cmp::Ordering::Less)
        {
            return config_err("sac: empty layer or log-std bounds not increasing");
        }
        let encoder = CnnEncoder::new(&mut store, &cfg.encoder)?;
        let encoder_target = CnnEncoder::with_prefix(&mut store, &cfg.encoder, "cnn_target")?;
        let actor = SquashedGaussianActor::new(&mut store, cfg)?;
        let (z, a, h) = (cfg.encoder.z_dim, cfg.action_dim, cfg.hidden);
        let q1 = QNetwork::new(&mut store, "sac.q1", z, a, h)?;
        let q2 = QNetwork::new(&mut store, "sac.q2", z, a, h)?;
        let q1_target = QNetwork::new(&mut store, "sac.q1_target", z, a, h)?;
        let q2_target = QNetwork::new(&mut store, "sac.q2_target", z, a, h)?;
        store.soft_update("sac.q1_target.", "sac.q1.", 1.0)?;
        store.soft_update("sac.q2_target.", "sac.q2.", 1.0)?;
        store.soft_update("cnn_target.", "cnn.", 1.0)?;
        Ok(SacNetworks {
            cfg: cfg.clone(),
            store,
            encoder,
            encoder_target,
            actor,
            q1,
            q2,
            q1_target,
            q2_target,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SacConfig {
        &self.cfg
    }

    /// Every parameter.
    pub fn store(&self) -> &ParamStore {
        &self.store
    }

    /// Polyak-averages the target critics toward the critics by `tau`.
    pub fn update_targets(&self, tau: f64) -> Result<()> {
        self.store.soft_update("sac.q1_target.", "sac.q1.", tau)?;
        self.store.soft_update("sac.q2_target.", "sac.q2.", tau)
    }

    /// Polyak-averages the target encoder toward the encoder by `tau`.
    pub fn update_encoder_target(&self, tau: f64) -> Result<()> {
        self.store.soft_update("cnn_target.", "cnn.", tau)
    }

    fn config_json(&self) -> String {
        // Plain numbers, bools and enums always serialize.
        serde_json::to_string(&self.cfg).unwrap_or_default()
    }

    /// Weights and config as safetensors.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        Ok(weights::to_bytes(
            &self.store,
            SAC_KIND,
            &self.config_json(),
        )?)
    }

    /// Strictly loads a file saved from this exact config; on error nothing has changed.
    pub fn load_bytes_into(&mut self, bytes: &[u8]) -> Result<()> {
        let file = weights::parse(bytes)?;
        weights::check_against(&file, &self.store, SAC_KIND, &self.config_json())?;
        Ok(weights::assign(&file, &self.store)?)
    }

    /// Builds the networks a file describes (config from its metadata) and loads them.
    pub fn from_bytes_with_mode(bytes: &[u8], mode: ParamMode) -> Result<Self> {
        let file = weights::parse(bytes)?;
        let found = file.meta(weights::META_KIND)?;
        if found != SAC_KIND {
            return Err(weights::WeightsError::WrongKind {
                expected: SAC_KIND.into(),
                found: found.into(),
            }
            .into());
        }
        let cfg: SacConfig =
            serde_json::from_str(file.meta(weights::META_CONFIG)?).map_err(|e| {
                ModelError::Weights(weights::WeightsError::BadMetadata {
                    key: weights::META_CONFIG,
                    reason: format!("not a SAC config ({e})"),
                })
            })?;
        // The file's own values bound the networks its config may build (MOD-021).
        let nets = SacNetworks::build(&cfg, ParamStore::with_limit(0, mode, file.value_count()))?;
        weights::check_against(&file, &nets.store, SAC_KIND, &nets.config_json())?;
        weights::assign(&file, &nets.store)?;
        Ok(nets)
    }

    /// Saves to `path`.
    pub fn save(&self, path: &Path) -> Result<()> {
        Ok(weights::write(path, &self.to_bytes()?)?)
    }

    /// [`SacNetworks::from_bytes_with_mode`] of a file.
    pub fn load(path: &Path, mode: ParamMode) -> Result<Self> {
        Self::from_bytes_with_mode(&weights::read(path)?, mode)
    }
}
