//! Fitting the detector's VAEs to nominal latents (the calibration's training step): the
//! paper's VAE on z_perct or the grouped channel VAEs, ‖z − ẑ‖² + β_KL·KL with
//! reparameterization noise and minibatch order from a seeded generator, AdamW over that
//! network's parameters only.

use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use models::channel_vae::ChannelVaes;
use models::params::ParamStore;
use models::rng::SplitMix64;
use models::vae::Vae;
use models::Result;

/// A VAE the calibration fits.
pub trait Fittable {
    /// The axis of the data that holds the samples.
    const SAMPLE_AXIS: usize;
    /// The reparameterization noise's shape for `rows` samples.
    fn noise_shape(&self, rows: usize) -> Result<Vec<usize>>;
    /// The scalar training loss of a batch.
    fn total_loss(&self, z: &Tensor, eps: &Tensor) -> Result<Tensor>;
}

impl Fittable for Vae {
    const SAMPLE_AXIS: usize = 0;
    fn noise_shape(&self, rows: usize) -> Result<Vec<usize>> {
        Ok(vec![rows, self.latent()])
    }
    fn total_loss(&self, z: &Tensor, eps: &Tensor) -> Result<Tensor> {
        Ok(self.loss(z, eps)?.total)
    }
}

impl Fittable for ChannelVaes {
    const SAMPLE_AXIS: usize = 1;
    fn noise_shape(&self, rows: usize) -> Result<Vec<usize>> {
        Ok(vec![fsw::icd::NUM_CHANNELS, rows, self.latent()])
    }
    fn total_loss(&self, z: &Tensor, eps: &Tensor) -> Result<Tensor> {
        self.loss(z, eps)
    }
}

/// How one VAE is fitted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitConfig {
    /// Passes over the data.
    pub epochs: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// AdamW learning rate.
    pub learning_rate: f64,
}

/// What a fit measured.
#[derive(Debug, Clone, PartialEq)]
pub struct VaeFit {
    /// Loss on all the data with fixed noise before training.
    pub loss_before: f32,
    /// Mean training loss of each epoch.
    pub epoch_loss: Vec<f32>,
    /// The fixed-noise loss after training.
    pub loss_after: f32,
}

/// Fits `vae` (its parameters: `store`'s under `{prefix}.`) to the samples of `data` (along
/// [`Fittable::SAMPLE_AXIS`]). The draws, in order: the fixed noise, then per epoch the shuffle
/// and each batch's noise. `tick` is called after each epoch.
pub fn fit_vae<V: Fittable>(
    vae: &V,
    store: &ParamStore,
    prefix: &str,
    data: &Tensor,
    cfg: FitConfig,
    rng: &mut SplitMix64,
    tick: &mut dyn FnMut(),
) -> Result<VaeFit> {
    let dotted = format!("{prefix}.");
    let vars: Vec<_> = store
        .vars()
        .iter()
        .filter(|(name, _)| name.starts_with(&dotted))
        .map(|(_, v)| v.clone())
        .collect();
    let rows = data.dim(V::SAMPLE_AXIS)?;
    if rows == 0 || cfg.batch_size == 0 {
        return Err(models::ModelError::Input {
            name: "VAE fit",
            reason: format!("{rows} samples in batches of {}", cfg.batch_size),
        });
    }
    let fixed_eps = normal(rng, &vae.noise_shape(rows)?)?;
    let loss_before = vae.total_loss(data, &fixed_eps)?.to_scalar::<f32>()?;
    let mut opt = AdamW::new(
        vars,
        ParamsAdamW {
            lr: cfg.learning_rate,
            ..ParamsAdamW::default()
        },
    )?;
    let mut epoch_loss = Vec::with_capacity(cfg.epochs);
    let mut order: Vec<u32> = (0..rows as u32).collect();
    for _ in 0..cfg.epochs {
        rng.shuffle(&mut order);
        let (mut sum, mut n) = (0.0f64, 0usize);
        for batch in order.chunks(cfg.batch_size) {
            let idx = Tensor::from_slice(batch, batch.len(), &Device::Cpu)?;
            let z = data.index_select(&idx, V::SAMPLE_AXIS)?;
            let eps = normal(rng, &vae.noise_shape(batch.len())?)?;
            let loss = vae.total_loss(&z, &eps)?;
            opt.backward_step(&loss)?;
            sum += f64::from(loss.to_scalar::<f32>()?) * batch.len() as f64;
            n += batch.len();
        }
        epoch_loss.push((sum / n as f64) as f32);
        tick();
    }
    let loss_after = vae.total_loss(data, &fixed_eps)?.to_scalar::<f32>()?;
    Ok(VaeFit {
        loss_before,
        epoch_loss,
        loss_after,
    })
}

/// Standard normal noise of `shape` from `rng`, drawn in row-major order.
fn normal(rng: &mut SplitMix64, shape: &[usize]) -> Result<Tensor> {
    let v: Vec<f32> = (0..shape.iter().product())
        .map(|_| rng.next_normal())
        .collect();
    Ok(Tensor::from_vec(v, shape, &Device::Cpu)?)
}
