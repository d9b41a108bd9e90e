//! Detector calibration (`aeronav calibrate`): nominal rollouts through the
//! flight stack with the detector not yet armed → z_perct and each channel's latent from the
//! same encoder pass → the paper's VAE trained on z_perct and each channel's VAE on its latent,
//! on a training split (‖z − ẑ‖² + β_KL·KL, AdamW; `vae_fit`) → τ_fault = μ + k·σ of the
//! held-out overall score, each channel's τ the same statistic of its own VAE's score → the VAEs
//! written back into the weights file (channel VAEs added to a file without them) and the
//! calibration beside it → false-alarm rate on separate nominal episodes and detection latency
//! per fault type, flown by the SIL with the new calibration armed.
//!
//! Deterministic: rollouts are seeded episodes, the split is by episode, minibatch order and the
//! reparameterization noise come from seeded generators, so the same seed writes the same files.

use std::path::PathBuf;

use candle_core::{Device, Tensor};
use fsw::icd::{NavEstimate, MAJOR_FRAME_US, NUM_CHANNELS};
use models::channel_vae::ChannelVaes;
use models::features::single_input;
use models::rng::SplitMix64;
use models::{Agent, ModelError};
use thiserror::Error;

use sim_harness::config::FaultConfig;
use sim_harness::env::{Env, Observation};
use sim_harness::error::SimError;
use sim_harness::faults::FaultKind;
use sim_harness::sil::executive::{run_episode, SilConfig};
use sim_harness::sil::metrics::EpisodeMetrics;
use sim_harness::sil::SilError;
use stack::calibration::{write_atomic, CalibrationError, DetectorCalibration};
use stack::{Arming, FlightStack, Method, MethodError, StackInit};

use crate::vae_fit::{fit_vae, FitConfig, VaeFit};

/// Seed offset of the false-alarm episodes (never among the calibration rollouts' seeds).
pub const FALSE_ALARM_SEED_OFFSET: u64 = 1_000_000;
/// Seed offset of the fault episodes.
pub const FAULT_SEED_OFFSET: u64 = 2_000_000;
/// Seed offset of the nominal rollouts the fallback's controller flies.
pub const FALLBACK_SEED_OFFSET: u64 = 3_000_000;
/// Mixed into the seed for the overall VAE fit's generator ("VAE1").
const OVERALL_VAE_STREAM: u64 = 0x5641_4531;
/// Mixed into the seed for the channel VAEs' generator ("CVAE").
const CHANNEL_VAE_STREAM: u64 = 0x4356_4145;

/// Why a calibration could not be made.
#[derive(Debug, Error)]
pub enum CalibrateError {
    /// The SIL could not fly (weights missing, plant refused the configuration).
    #[error(transparent)]
    Sil(#[from] SilError),
    /// The weights could not be loaded, trained or written.
    #[error("model: {0}")]
    Model(#[from] ModelError),
    /// A tensor operation failed.
    #[error("tensor: {0}")]
    Tensor(#[from] candle_core::Error),
    /// The calibration file could not be written.
    #[error(transparent)]
    Calibration(#[from] CalibrationError),
    /// The method's agent has no VAE to calibrate.
    #[error("method `{method}`: {reason}")]
    NoDetector {
        /// The method.
        method: &'static str,
        /// Why.
        reason: String,
    },
    /// A parameter is out of range.
    #[error("invalid calibration parameter `{field}`: {reason}")]
    InvalidParameter {
        /// The parameter.
        field: &'static str,
        /// Why.
        reason: String,
    },
}

impl From<SimError> for CalibrateError {
    fn from(e: SimError) -> Self {
        CalibrateError::Sil(SilError::Sim(e))
    }
}

impl From<MethodError> for CalibrateError {
    fn from(e: MethodError) -> Self {
        CalibrateError::Sil(SilError::Method(e))
    }
}

/// What a calibration run does.
#[derive(Debug, Clone)]
pub struct CalibrateConfig {
    /// The method whose agent's VAE is calibrated.
    pub method: Method,
    /// Plant, core and weights directory (its fault settings are replaced per phase).
    pub sil: SilConfig,
    /// Nominal rollouts for training and held-out data, flown by the method's π_θ.
    pub episodes: usize,
    /// More nominal rollouts, flown by the MPC that MpcFallback flies (`mpc`'s stack, seeds
    /// `seed + FALLBACK_SEED_OFFSET + i`), split the same way; 0 or at least 2 (ours). Nominal
    /// means healthy sensors whoever flies: fitted to π_θ's flights alone, the VAE scores the
    /// fallback's own flight as anomalous, and a latch then holds itself.
    pub fallback_episodes: usize,
    /// Share of each group's episodes (π_θ's, the fallback's) held out for τ (at least one
    /// episode each side).
    pub held_out_fraction: f32,
    /// A z_perct sample every this many cycles.
    pub sample_every: u32,
    /// Passes over the training split.
    pub epochs: usize,
    /// Keep the paper's VAE on z_perct as the file has it and fit only the channel VAEs
    /// (τ_fault is measured again on the held-out split): adds channel scores to a calibrated
    /// file without moving its overall detector.
    pub keep_overall_vae: bool,
    /// Minibatch size.
    pub batch_size: usize,
    /// AdamW learning rate.
    pub learning_rate: f64,
    /// k of τ = μ + k·σ (the paper's 3.2).
    pub k: f32,
    /// Separate nominal episodes for the false-alarm rate.
    pub false_alarm_episodes: usize,
    /// Fault episodes per fault type for the detection latency.
    pub fault_episodes: usize,
    /// Fault onset range of the fault episodes, s.
    pub fault_onset_s: (f32, f32),
    /// Seed of the first rollout (rollout i flies `seed + i`) and of the training draws.
    pub seed: u64,
    /// Free-form provenance written into the calibration (the command line).
    pub provenance: String,
}

impl CalibrateConfig {
    /// Defaults (ours) for `method` on `sil`: 12 rollouts and no fallback rollouts, a third held
    /// out, a sample every second cycle, 60 epochs of batch 128 at lr 1e-3, k 3.2, 4 false-alarm
    /// episodes and 2 episodes per fault type with onsets in 10–30 s.
    pub fn new(method: Method, sil: SilConfig) -> Self {
        CalibrateConfig {
            method,
            sil,
            episodes: 12,
            fallback_episodes: 0,
            held_out_fraction: 1.0 / 3.0,
            sample_every: 2,
            epochs: 60,
            keep_overall_vae: false,
            batch_size: 128,
            learning_rate: 1e-3,
            k: models::detector::TauCalibration::PAPER_K,
            false_alarm_episodes: 4,
            fault_episodes: 2,
            fault_onset_s: (10.0, 30.0),
            seed: 1,
            provenance: String::new(),
        }
    }

    /// Checks every parameter and the plant configuration.
    pub fn validate(&self) -> Result<(), CalibrateError> {
        let bad = |field, reason: &str| {
            Err(CalibrateError::InvalidParameter {
                field,
                reason: reason.into(),
            })
        };
        if self.episodes < 2 {
            return bad(
                "episodes",
                "need at least 2 (a training and a held-out split)",
            );
        }
        if self.fallback_episodes == 1 {
            return bad(
                "fallback_episodes",
                "need 0 or at least 2 (a training and a held-out split)",
            );
        }
        if !(self.held_out_fraction > 0.0 && self.held_out_fraction < 1.0) {
            return bad("held_out_fraction", "must lie in (0, 1)");
        }
        if self.sample_every == 0 || self.epochs == 0 || self.batch_size == 0 {
            return bad("sample_every/epochs/batch_size", "must be positive");
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad("learning_rate", "must be positive and finite");
        }
        let (a, b) = self.fault_onset_s;
        if !(a.is_finite() && b.is_finite() && 0.0 <= a && a <= b) {
            return bad("fault_onset_s", "need 0 ≤ start ≤ end");
        }
        self.sil.env.validate()?;
        Ok(())
    }
}

/// Progress of a run, for a progress bar: `done` of `total` work units (episodes and epochs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Units done.
    pub done: usize,
    /// Units in all.
    pub total: usize,
    /// The phase.
    pub phase: &'static str,
}

/// Detection of one fault type on the fault episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectionRow {
    /// The fault type.
    pub kind: FaultKind,
    /// Episodes whose fault started before the episode ended.
    pub faults: usize,
    /// Of which detected (latched within the fault + 1 s, SPEC §4).
    pub detected: usize,
    /// Detection latencies of the detected ones, s.
    pub latencies_s: Vec<f32>,
}

impl DetectionRow {
    /// Mean latency of the detected faults, s.
    pub fn mean_latency_s(&self) -> Option<f32> {
        (!self.latencies_s.is_empty())
            .then(|| self.latencies_s.iter().sum::<f32>() / self.latencies_s.len() as f32)
    }
}

/// Everything a run measured and wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrateReport {
    /// The calibration written.
    pub calibration: DetectorCalibration,
    /// The weights file updated.
    pub weights_path: PathBuf,
    /// The agent config that file now carries (the channel VAEs added to one without them).
    pub agent_config: models::AgentConfig,
    /// The calibration file written.
    pub calibration_path: PathBuf,
    /// Training samples (z_perct).
    pub train_samples: usize,
    /// Held-out z_perct samples (rows of the encoder's width).
    pub held_out_z: Vec<Vec<f32>>,
    /// Held-out overall scores under the trained VAE, the data behind μ and σ.
    pub held_out_scores: Vec<f32>,
    /// Held-out channel latents, in `Channel` order (rows of the encoder's width).
    pub held_out_channel_z: Vec<[Vec<f32>; NUM_CHANNELS]>,
    /// Held-out channel scores (each channel's VAE on its latent), in `Channel` order.
    pub held_out_channel_scores: Vec<[f32; NUM_CHANNELS]>,
    /// The fit of the VAE on z_perct (no epochs with `keep_overall_vae`).
    pub overall_fit: VaeFit,
    /// The fit of the channel VAEs (the loss summed over the channels).
    pub channel_fit: VaeFit,
    /// False-alarm episodes flown.
    pub false_alarm_episodes: usize,
    /// Of which latched at least once.
    pub false_alarm_latched_episodes: usize,
    /// Cycles flown in the false-alarm episodes.
    pub false_alarm_cycles: usize,
    /// Of which latched.
    pub false_alarm_latched_cycles: usize,
    /// Detection per fault type.
    pub detection: Vec<DetectionRow>,
}

impl CalibrateReport {
    /// Latched cycles / cycles on nominal episodes.
    pub fn false_alarm_rate(&self) -> f32 {
        self.false_alarm_latched_cycles as f32 / self.false_alarm_cycles.max(1) as f32
    }
}

/// z_perct and each channel's latent of one sample.
#[derive(Debug, Clone)]
struct Sample {
    z: Vec<f32>,
    channels: [Vec<f32>; NUM_CHANNELS],
}

/// The encoder's input from a plant observation and the stack's navigation estimate (the same
/// conversion the learned pilot makes).
struct Encoding {
    lidar_dims: [usize; 4],
    camera_dims: [usize; 4],
    lidar: Vec<f32>,
    camera: Vec<f32>,
}

impl Encoding {
    fn new(agent: &Agent) -> Self {
        let (grid, cam, ch, _, _) = agent.encoder.input_shape();
        let lidar_dims = [1, grid[0], grid[1], grid[2]];
        let camera_dims = [1, cam[1], cam[0], ch];
        Encoding {
            lidar: vec![0.0; lidar_dims.iter().product()],
            camera: vec![0.0; camera_dims.iter().product()],
            lidar_dims,
            camera_dims,
        }
    }

    fn sample(
        &mut self,
        agent: &Agent,
        obs: &Observation,
        nav: &NavEstimate,
    ) -> Result<Option<Sample>, CalibrateError> {
        if !stack::bridge::fill_bulk(obs, &mut self.lidar, &mut self.camera) {
            return Ok(None);
        }
        let o = stack::bridge::model_observation(obs, nav, &self.lidar, &self.camera);
        let input = single_input(&o, &self.lidar_dims, &self.camera_dims, &Device::Cpu)?;
        let flat = |t: &Tensor| -> Result<Vec<f32>, CalibrateError> {
            Ok(t.detach().flatten_all()?.to_vec1::<f32>()?)
        };
        let latents = agent.encoder.latents(&input)?;
        let z = flat(&latents.z_perct)?;
        let per = &latents.z_channel;
        let channels = [
            flat(&per[0])?,
            flat(&per[1])?,
            flat(&per[2])?,
            flat(&per[3])?,
        ];
        let finite = z
            .iter()
            .chain(channels.iter().flatten())
            .all(|v| v.is_finite());
        Ok(finite.then_some(Sample { z, channels }))
    }
}

/// Runs the whole calibration; `progress` is called after each episode and epoch.
pub fn calibrate(
    cfg: &CalibrateConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<CalibrateReport, CalibrateError> {
    cfg.validate()?;
    let method = cfg.method;
    if method.has_frame_monitors() {
        return Err(CalibrateError::NoDetector {
            method: method.name(),
            reason: "its VAE is TA-PPO's; its monitors are calibrated by `monitor_cal::calibrate_monitors`".into(),
        });
    }
    if !method.has_fault_module() || !method.needs_weights() {
        return Err(CalibrateError::NoDetector {
            method: method.name(),
            reason: "only the learned methods with a fault module carry a VAE".into(),
        });
    }
    method.check_available(&cfg.sil.stack.weights_dir)?;
    let weights_path = method.weights_path(&cfg.sil.stack.weights_dir);
    let agent = Agent::load(&weights_path)?;
    if agent.vae.is_none() {
        return Err(CalibrateError::NoDetector {
            method: method.name(),
            reason: format!("the agent in {} has no VAE", weights_path.display()),
        });
    }
    // A file from before the channel VAEs gets them here; its other parameters are unchanged.
    let agent = match agent.channel_vaes {
        Some(_) => agent,
        None => agent.with_channel_vaes(cfg.seed)?,
    };
    // Invariant: checked above that the agent has a VAE.
    let vae = agent.vae.clone().expect("agent has a VAE");
    let overall_epochs = if cfg.keep_overall_vae { 0 } else { cfg.epochs };
    let total = cfg.episodes
        + cfg.fallback_episodes
        + overall_epochs
        + cfg.epochs
        + cfg.false_alarm_episodes
        + cfg.fault_episodes * FaultKind::ALL.len();
    let mut done = 0usize;
    let mut tick = |phase: &'static str| {
        done += 1;
        progress(Progress { done, total, phase });
    };

    // Nominal data: no scheduled fault, no per-step blackouts; π_θ's flights, then the
    // fallback controller's. Each group is split by episode, so both sides hold both regimes.
    let mut nominal = cfg.sil.clone();
    nominal.env.faults = FaultConfig::none();
    let mut enc = Encoding::new(&agent);
    let groups = [
        (method, cfg.episodes, 0),
        (Method::Mpc, cfg.fallback_episodes, FALLBACK_SEED_OFFSET),
    ];
    let (mut train, mut held_out) = (Vec::new(), Vec::new());
    let mut episodes: Vec<Vec<Sample>> = Vec::new();
    for (flown_by, count, offset) in groups {
        let first = episodes.len();
        for i in 0..count {
            episodes.push(rollout(
                flown_by,
                &agent,
                &mut enc,
                &nominal,
                cfg.seed + offset + i as u64,
                cfg.sample_every,
            )?);
            tick("nominal rollouts");
        }
        if count > 0 {
            let held =
                ((count as f32 * cfg.held_out_fraction).round() as usize).clamp(1, count - 1);
            train.extend(first..first + count - held);
            held_out.extend(first + count - held..first + count);
        }
    }
    let train: Vec<&Sample> = train.iter().flat_map(|&e| &episodes[e]).collect();
    let held_out: Vec<&Sample> = held_out.iter().flat_map(|&e| &episodes[e]).collect();
    if train.len() < 2 || held_out.len() < 2 {
        return Err(CalibrateError::InvalidParameter {
            field: "episodes",
            reason: format!(
                "{} training and {} held-out samples: fly longer or more episodes",
                train.len(),
                held_out.len()
            ),
        });
    }
    let z_dim = train[0].z.len();
    let stack = |rows: &[&Sample], pick: &dyn Fn(&Sample) -> &[f32]| -> Result<Tensor, _> {
        let data: Vec<f32> = rows.iter().flat_map(|s| pick(s).iter().copied()).collect();
        Tensor::from_vec(data, (rows.len(), z_dim), &Device::Cpu)
    };
    let fit = FitConfig {
        epochs: overall_epochs,
        batch_size: cfg.batch_size,
        learning_rate: cfg.learning_rate,
    };
    let mut rng = SplitMix64::new(cfg.seed ^ OVERALL_VAE_STREAM);
    let overall_fit = fit_vae(
        &vae,
        agent.store(),
        "vae",
        &stack(&train, &|s| &s.z)?,
        fit,
        &mut rng,
        &mut || tick("VAE training"),
    )?;
    // Invariant: `with_channel_vaes` above gave the agent its channel VAEs.
    let channel_vaes = agent.channel_vaes.as_ref().expect("channel VAEs added");
    let channels = |rows: &[&Sample]| -> Result<Tensor, CalibrateError> {
        let per: Vec<Tensor> = (0..NUM_CHANNELS)
            .map(|c| stack(rows, &|s| &s.channels[c]))
            .collect::<Result<_, _>>()?;
        Ok(Tensor::stack(&per, 0)?)
    };
    // Their own stream, so the overall VAE's draws are the ones it always had.
    let mut rng = SplitMix64::new(cfg.seed ^ CHANNEL_VAE_STREAM);
    let channel_fit = fit_vae(
        channel_vaes,
        agent.store(),
        ChannelVaes::PREFIX,
        &channels(&train)?,
        FitConfig {
            epochs: cfg.epochs,
            ..fit
        },
        &mut rng,
        &mut || tick("channel VAE training"),
    )?;

    // τ on the held-out split.
    let held_out_scores = vae.score(&stack(&held_out, &|s| &s.z)?)?.to_vec1::<f32>()?;
    let tau = models::detector::calibrate(&held_out_scores, cfg.k)?;
    let per_channel = channel_vaes
        .score(&channels(&held_out)?)?
        .to_vec2::<f32>()?;
    let mut channel_tau = [0.0f32; NUM_CHANNELS];
    for (tau_c, scores) in channel_tau.iter_mut().zip(&per_channel) {
        *tau_c = models::detector::calibrate(scores, cfg.k)?.tau_fault();
    }
    let held_out_channel_scores = (0..held_out.len())
        .map(|i| std::array::from_fn(|c| per_channel[c][i]))
        .collect();
    let (n, m) = cfg.sil.stack.core.latch.n_of_m();
    let calibration = DetectorCalibration {
        overall: tau,
        channel_tau,
        n,
        m,
        k_clear: cfg.sil.stack.core.latch.k_clear(),
        decide_on: fsw::latch::DecideOn::Overall,
        deciding_channels: [true; NUM_CHANNELS],
        held_out_samples: held_out.len(),
        provenance: cfg.provenance.clone(),
    };

    // Validate before writing either file, so a bad calibration leaves both untouched.
    let cal_path = method.calibration_path(&cfg.sil.stack.weights_dir);
    calibration.latch_config(&cal_path)?;
    let bytes = agent.to_bytes()?;
    write_atomic(&weights_path, &bytes).map_err(|source| CalibrationError::Io {
        path: weights_path.display().to_string(),
        source,
    })?;
    calibration.save(&cal_path)?;
    // Before the flights below load them: the manifest's digests follow the files.
    stack::manifest::record_files(method, &cfg.sil.stack.weights_dir).map_err(|source| {
        CalibrationError::Io {
            path: stack::manifest::manifest_path(&cfg.sil.stack.weights_dir, method)
                .display()
                .to_string(),
            source,
        }
    })?;

    // Evaluation with the new calibration armed.
    let mut fa = (0usize, 0usize, 0usize);
    for i in 0..cfg.false_alarm_episodes {
        let ep = run_episode(
            method,
            &nominal,
            cfg.seed + FALSE_ALARM_SEED_OFFSET + i as u64,
        )?;
        let latched = ep.rows.iter().filter(|r| r.latched).count();
        fa.0 += usize::from(latched > 0);
        fa.1 += ep.rows.len();
        fa.2 += latched;
        tick("false-alarm episodes");
    }
    let mut detection = Vec::with_capacity(FaultKind::ALL.len());
    for (k, kind) in FaultKind::ALL.into_iter().enumerate() {
        let mut sil = cfg.sil.clone();
        sil.env.faults = FaultConfig {
            onset_s: cfg.fault_onset_s,
            kinds: vec![kind],
            ..FaultConfig::evaluation()
        };
        let mut row = DetectionRow {
            kind,
            faults: 0,
            detected: 0,
            latencies_s: Vec::new(),
        };
        for i in 0..cfg.fault_episodes {
            let seed = cfg.seed + FAULT_SEED_OFFSET + (k * cfg.fault_episodes + i) as u64;
            let ep = run_episode(method, &sil, seed)?;
            let m = EpisodeMetrics::of(&ep, sil.env.dt_s);
            let reached = ep
                .reset
                .faults
                .first()
                .is_some_and(|f| f.onset_s < ep.rows.len() as f32 * sil.env.dt_s);
            row.faults += usize::from(reached);
            if let Some(l) = m.detection_latency_s {
                row.detected += 1;
                row.latencies_s.push(l);
            }
            tick("fault episodes");
        }
        detection.push(row);
    }
    Ok(CalibrateReport {
        calibration,
        weights_path,
        agent_config: agent.config().clone(),
        calibration_path: cal_path,
        train_samples: train.len(),
        held_out_z: held_out.iter().map(|s| s.z.clone()).collect(),
        held_out_channel_z: held_out.iter().map(|s| s.channels.clone()).collect(),
        held_out_scores,
        held_out_channel_scores,
        overall_fit,
        channel_fit,
        false_alarm_episodes: cfg.false_alarm_episodes,
        false_alarm_latched_episodes: fa.0,
        false_alarm_cycles: fa.1,
        false_alarm_latched_cycles: fa.2,
        detection,
    })
}

/// The plant reset to `seed`, its first observation, and `flown_by`'s stack released with the
/// plant's attitude, its detector unarmed (the calibrations' data flights).
pub(crate) fn unarmed_flight(
    flown_by: Method,
    cfg: &SilConfig,
    seed: u64,
) -> Result<(Env, Observation, FlightStack), CalibrateError> {
    let mut env = Env::new(cfg.env.clone())?;
    let (obs, _) = env.reset(seed);
    let truth0 = env
        .plant()
        .map(|p| p.vehicle_state())
        .ok_or(SimError::NotReset)?;
    let init = StackInit {
        initial_att_q_ib: truth0.att_q_ib,
    };
    let stack = FlightStack::with_arming(flown_by, &cfg.stack, &init, Arming::Unarmed)
        .map_err(SilError::from)?;
    Ok((env, obs, stack))
}

/// One nominal episode flown through `flown_by`'s stack with the detector unarmed; a sample of
/// `agent`'s z_perct and channel latents every `every` cycles, from the observation and
/// navigation estimate of that flight.
fn rollout(
    flown_by: Method,
    agent: &Agent,
    enc: &mut Encoding,
    cfg: &SilConfig,
    seed: u64,
    every: u32,
) -> Result<Vec<Sample>, CalibrateError> {
    let (mut env, mut obs, mut stack) = unarmed_flight(flown_by, cfg, seed)?;
    let mut out = Vec::new();
    for cycle in 0u32.. {
        let o = stack.step(&obs, u64::from(cycle) * u64::from(MAJOR_FRAME_US));
        if cycle % every == 0 {
            if let Some(s) = enc.sample(agent, &obs, &o.nav)? {
                out.push(s);
            }
        }
        let step = env.step(&o.command, o.fault_switch())?;
        obs = step.obs;
        if step.terminated || step.truncated {
            break;
        }
    }
    Ok(out)
}
