//! Running observation normalization of the inputs that arrive unscaled.
//!
//! The IMU and radiation vectors are scaled by hand in `features` (goal over 100 m, speed
//! over 2 m/s, log dose rate). The bulk payloads are not: LiDAR hit counts are small integers
//! (0 in most cells, tens where a fragment is close) and the RGB-D depth is metres, 0–50,
//! beside RGB in [0, 1]. So one tokenizer init sees the depth channel ~50× louder than the
//! colours. This layer z-scores them as sb3's `VecNormalize` does, with one (mean, variance)
//! for the LiDAR grid and one per camera channel, clipped at ±`clip`.
//!
//! The statistics are a parameter of the network (`obs_norm.stats`, saved in the weight file
//! like any other), read detached, so no optimizer step moves them. Only the trainers move
//! them ([`ObsNorm::fit`], [`ObsNorm::update`]). A flight reads them frozen, so training and
//! flight see the same input bit for bit. Statistics with no observations behind them
//! (count 0) leave the input exactly as it is.

use candle_core::{Tensor, Var, D};
use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result};
use crate::params::{Init, ParamStore};
use crate::tokenizers::PerceptionInput;

/// Name of the statistics parameter: `[1 + camera channels, 3]`, rows (LiDAR, camera channel
/// 0, 1, …), columns (observations counted, mean, variance).
pub const STATS_PARAM: &str = "obs_norm.stats";

/// Columns of a statistics row.
const COUNT: usize = 0;
const MEAN: usize = 1;
const VAR: usize = 2;

/// How the unscaled inputs are normalized.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObsNormConfig {
    /// Normalized values are clipped to ±`clip`.
    pub clip: f32,
    /// Added to the variance under the square root.
    pub eps: f32,
}

impl ObsNormConfig {
    /// sb3's `VecNormalize` defaults: clip 10, ε 1e-8.
    pub fn standard() -> Self {
        ObsNormConfig {
            clip: 10.0,
            eps: 1e-8,
        }
    }

    /// Refuses a clip or ε that is not finite and positive.
    pub fn validate(&self) -> Result<()> {
        let ok = |v: f32| v.is_finite() && v > 0.0;
        if ok(self.clip) && ok(self.eps) {
            Ok(())
        } else {
            Err(ModelError::Config(format!(
                "obs_norm: clip and eps must be finite and > 0, got {self:?}"
            )))
        }
    }
}

/// Count, mean and (population) variance of one group of values, in f64.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Moments {
    count: f64,
    mean: f64,
    var: f64,
}

impl Moments {
    /// Moments of `values`, weighted as `count` observations (each observation contributes the
    /// same number of values to a group, so the merge can weigh groups by observations).
    /// Two passes, the mean and then the squared deviations from it: the textbook two-pass
    /// form, whose sums are the bits every shipped weight file's statistics were fitted with.
    fn of(values: impl Iterator<Item = f32> + Clone, count: f64) -> Self {
        // -0.0 is where std's `f64: Sum` starts, kept so the sum's bits stay those of the
        // `sum()` the shipped statistics were fitted with (it differs only on all -0.0 inputs).
        let (n, sum) = values
            .clone()
            .fold((0usize, -0.0f64), |(n, sum), v| (n + 1, sum + f64::from(v)));
        if n == 0 {
            return Moments {
                count: 0.0,
                mean: 0.0,
                var: 1.0,
            };
        }
        let n = n as f64;
        let mean = sum / n;
        let var = values.map(|v| (f64::from(v) - mean).powi(2)).sum::<f64>() / n;
        Moments { count, mean, var }
    }

    /// Chan et al.'s parallel merge of two groups' moments.
    fn merge(self, b: Moments) -> Moments {
        if self.count == 0.0 {
            return b;
        }
        if b.count == 0.0 {
            return self;
        }
        let n = self.count + b.count;
        let delta = b.mean - self.mean;
        let mean = self.mean + delta * b.count / n;
        let m2 = self.var * self.count + b.var * b.count + delta * delta * self.count * b.count / n;
        Moments {
            count: n,
            mean,
            var: m2 / n,
        }
    }
}

/// The moments of a batch of observations, per group (LiDAR, camera channels), in f64: a
/// trainer merges the chunks of a large data set with [`InputMoments::merge`] before one
/// [`ObsNorm::fit`] or [`ObsNorm::update`].
#[derive(Debug, Clone, PartialEq)]
pub struct InputMoments(Vec<Moments>);

impl InputMoments {
    /// The moments of both batches together (Chan et al.'s parallel merge, group by group).
    pub fn merge(self, other: &InputMoments) -> InputMoments {
        InputMoments(
            self.0
                .into_iter()
                .zip(&other.0)
                .map(|(a, b)| a.merge(*b))
                .collect(),
        )
    }

    /// Observations behind the moments.
    pub fn observations(&self) -> f64 {
        self.0.first().map_or(0.0, |g| g.count)
    }
}

/// The sizes of one observation's bulk payloads, as the encoder reads them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BulkShape {
    /// LiDAR grid cells.
    pub lidar_values: usize,
    /// Camera pixels × channels.
    pub camera_values: usize,
    /// Camera channels (RGB-D: 4).
    pub camera_channels: usize,
}

/// The normalization layer in front of an encoder.
#[derive(Debug, Clone)]
pub struct ObsNorm {
    cfg: ObsNormConfig,
    shape: BulkShape,
    /// The statistics parameter (shares storage with the store's entry, so loads reach it).
    stats: Var,
}

impl ObsNorm {
    /// Registers [`STATS_PARAM`] (count 0: the identity until fitted).
    pub fn new(store: &mut ParamStore, cfg: &ObsNormConfig, shape: BulkShape) -> Result<Self> {
        cfg.validate()?;
        let camera_channels = shape.camera_channels;
        if camera_channels == 0 || !shape.camera_values.is_multiple_of(camera_channels) {
            return Err(ModelError::Config(format!(
                "obs_norm: {} camera values over {camera_channels} channels",
                shape.camera_values
            )));
        }
        let rows = 1 + camera_channels;
        store.param(STATS_PARAM, &[rows, 3], Init::Zeros)?;
        let stats = store
            .vars()
            .get(STATS_PARAM)
            .cloned()
            .ok_or_else(|| ModelError::Config(format!("{STATS_PARAM}: not registered")))?;
        let n = ObsNorm {
            cfg: *cfg,
            shape,
            stats,
        };
        n.write(&vec![
            Moments {
                count: 0.0,
                mean: 0.0,
                var: 1.0,
            };
            rows
        ])?;
        Ok(n)
    }

    /// The configuration.
    pub fn config(&self) -> &ObsNormConfig {
        &self.cfg
    }

    /// The statistics as stored (rows LiDAR, camera channels; columns count, mean, variance).
    pub fn stats(&self) -> Result<Vec<[f32; 3]>> {
        let rows: Vec<Vec<f32>> = self.stats.as_tensor().detach().to_vec2()?;
        Ok(rows
            .into_iter()
            .map(|r| [r[COUNT], r[MEAN], r[VAR]])
            .collect())
    }

    fn read(&self) -> Result<Vec<Moments>> {
        Ok(self
            .stats()?
            .into_iter()
            .map(|r| Moments {
                count: f64::from(r[COUNT]),
                mean: f64::from(r[MEAN]),
                var: f64::from(r[VAR]),
            })
            .collect())
    }

    fn write(&self, m: &[Moments]) -> Result<()> {
        let flat: Vec<f32> = m
            .iter()
            .flat_map(|g| [g.count as f32, g.mean as f32, g.var as f32])
            .collect();
        let dev = self.stats.as_tensor().device();
        Ok(self
            .stats
            .set(&Tensor::from_vec(flat, (m.len(), 3), dev)?)?)
    }

    /// The moments of a batch of `observations` observations: the LiDAR values, then each
    /// camera channel of `camera` (`[…][channel]` interleaved).
    pub fn moments(
        &self,
        lidar: &[f32],
        camera: &[f32],
        observations: usize,
    ) -> Result<InputMoments> {
        let c = self.shape.camera_channels;
        let BulkShape {
            lidar_values,
            camera_values,
            ..
        } = self.shape;
        if observations == 0
            || lidar.len() != observations * lidar_values
            || camera.len() != observations * camera_values
        {
            return Err(ModelError::Input {
                name: "obs_norm",
                reason: format!(
                    "{} LiDAR and {} camera values for {observations} observations of {lidar_values} and {camera_values}",
                    lidar.len(),
                    camera.len()
                ),
            });
        }
        for (name, v) in [("lidar", lidar), ("camera", camera)] {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(ModelError::Input {
                    name,
                    reason: format!("non-finite value at index {i} (normalization statistics)"),
                });
            }
        }
        let n = observations as f64;
        let mut groups = vec![Moments::of(lidar.iter().copied(), n)];
        for ch in 0..c {
            groups.push(Moments::of(camera.iter().skip(ch).step_by(c).copied(), n));
        }
        Ok(InputMoments(groups))
    }

    fn check_groups(&self, m: &InputMoments) -> Result<()> {
        if m.0.len() == 1 + self.shape.camera_channels {
            Ok(())
        } else {
            Err(ModelError::Input {
                name: "obs_norm",
                reason: format!(
                    "{} groups of moments, expected {}",
                    m.0.len(),
                    1 + self.shape.camera_channels
                ),
            })
        }
    }

    /// Sets the statistics to `m`: the data a behaviour-cloning fit is made on is the
    /// distribution the clone is for.
    pub fn fit(&self, m: &InputMoments) -> Result<()> {
        self.check_groups(m)?;
        self.write(&m.0)
    }

    /// Merges `m` into the running statistics (PPO: each rollout once its update is done, so
    /// every minibatch of an update sees the statistics its rollout was flown with).
    pub fn update(&self, m: &InputMoments) -> Result<()> {
        self.check_groups(m)?;
        let merged: Vec<Moments> = self
            .read()?
            .into_iter()
            .zip(&m.0)
            .map(|(a, b)| a.merge(*b))
            .collect();
        self.write(&merged)
    }

    /// The input with the LiDAR grid and the camera channels normalized; IMU and radiation as
    /// they are. Unfitted statistics (count 0; every group is fitted and updated together)
    /// pass the input through unchanged.
    pub fn apply(&self, input: &PerceptionInput) -> Result<PerceptionInput> {
        let found = input.camera.dim(D::Minus1)?;
        if found != self.shape.camera_channels {
            return Err(ModelError::Input {
                name: "camera",
                reason: format!("{found} channels, expected {}", self.shape.camera_channels),
            });
        }
        let stats = self.stats()?;
        if stats[0][COUNT] <= 0.0 {
            return Ok(input.clone());
        }
        let (scale, shift): (Vec<f32>, Vec<f32>) = stats
            .iter()
            .map(|r| {
                let s = 1.0 / (r[VAR] + self.cfg.eps).sqrt();
                (s, -r[MEAN] * s)
            })
            .unzip();
        let clip = self.cfg.clip;
        let lidar = input
            .lidar
            .affine(f64::from(scale[0]), f64::from(shift[0]))?
            .clamp(-clip, clip)?;
        let dev = input.camera.device();
        let c = self.shape.camera_channels;
        let camera = input
            .camera
            .broadcast_mul(&Tensor::from_slice(&scale[1..], c, dev)?)?
            .broadcast_add(&Tensor::from_slice(&shift[1..], c, dev)?)?
            .clamp(-clip, clip)?;
        Ok(PerceptionInput {
            lidar,
            camera,
            imu: input.imu.clone(),
            radiation: input.radiation.clone(),
        })
    }
}
