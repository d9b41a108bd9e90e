//! Calibration of the fused detector (`aeronav calibrate --method ta-ppo-fused`): nominal
//! flights with every monitor scoring but none armed → τ per channel = μ + k·σ of the held-out
//! episodes' scores (the paper's rule) → the ROC of each channel against fault flights → the
//! calibration file, deciding on the channels. The VAE's τ on z_perct is TA-PPO's own, read from
//! its calibration (the fused method flies TA-PPO's weights, VAE included).
//!
//! Nominal data is whole flights in every phase, flown by π_θ and by the MPC that MpcFallback
//! flies, each seed its own debris field and lighting. A channel's positives in the ROC are the
//! cycles of the fault flights at which that channel was faulted. Deterministic: seeded
//! episodes, split by episode, flown in parallel and gathered in seed order.

use std::path::PathBuf;

use fsw::icd::{Channel, MAJOR_FRAME_US, NUM_CHANNELS};
use fsw::latch::DecideOn;
use rayon::prelude::*;

use sim_harness::config::FaultConfig;
use sim_harness::faults::FaultKind;
use sim_harness::sil::executive::SilConfig;
use sim_harness::sil::SilError;
use stack::calibration::DetectorCalibration;
use stack::monitors::FrameMonitors;
use stack::{Method, MethodError};

use crate::calibrate::{
    unarmed_flight, CalibrateConfig, CalibrateError, Progress, FALLBACK_SEED_OFFSET,
};

/// Seed offset of the ROC's fault flights (apart from every other calibration seed).
pub const ROC_SEED_OFFSET: u64 = 4_000_000;
/// Channels that decide: a radiation spike is the environment (a forced one is drawn like the
/// natural ones, so no monitor can tell them apart); its score is reported, never latched on.
pub const DECIDING_CHANNELS: [bool; NUM_CHANNELS] = [true, true, true, false];
/// How each channel's τ is set from its scores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TauRule {
    /// μ + kσ of the held-out nominal scores (the paper's rule).
    Paper,
    /// The paper's τ, raised to the largest held-out nominal score: no false alarm on that data
    /// (the scores' upper tail is heavier than a Gaussian's).
    HeldOutMax,
    /// Where the channel's faulted scores lie clear of its nominal ones (their 5th percentile
    /// above the held-out maximum), the geometric mean of the two, so both sides keep the same
    /// ratio of margin; elsewhere [`TauRule::HeldOutMax`].
    #[default]
    Margin,
}

impl TauRule {
    /// Every rule, in option order.
    pub const ALL: [TauRule; 3] = [TauRule::Paper, TauRule::HeldOutMax, TauRule::Margin];

    /// The rule's name on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            TauRule::Paper => "paper",
            TauRule::HeldOutMax => "held-out-max",
            TauRule::Margin => "margin",
        }
    }

    /// τ of one channel's scores under this rule, `paper_tau` being μ + kσ.
    pub fn tau(self, paper_tau: f32, s: &ChannelScores) -> f32 {
        let nominal_max = finite_max(&s.nominal);
        let held = paper_tau.max(nominal_max);
        if self == TauRule::Paper {
            return paper_tau;
        }
        // A missing frame's score says nothing about where the monitor's statistic lies.
        let mut f: Vec<f32> = s
            .faulted
            .iter()
            .copied()
            .filter(|x| x.is_finite() && *x < stack::monitors::MISSING_SCORE)
            .collect();
        f.sort_by(f32::total_cmp);
        let q05 = f.get(f.len() / 20).copied();
        match (self, q05) {
            (TauRule::Margin, Some(q)) if q > held && held > 0.0 => (held * q).sqrt(),
            _ => held,
        }
    }
}

/// Thresholds per channel in the ROC sweep.
const ROC_POINTS: usize = 48;

/// One channel's scores: every cycle of the held-out nominal flights, and every faulted cycle
/// of the fault flights.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ChannelScores {
    /// Held-out nominal cycles.
    pub nominal: Vec<f32>,
    /// Cycles at which this channel was faulted.
    pub faulted: Vec<f32>,
}

/// One point of a channel's ROC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RocPoint {
    /// Threshold.
    pub tau: f32,
    /// Share of held-out nominal cycles above it.
    pub false_alarm: f64,
    /// Share of faulted cycles above it.
    pub detection: f64,
}

/// A channel's ROC and its operating points.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelRoc {
    /// The channel.
    pub channel: Channel,
    /// The sweep, τ ascending.
    pub points: Vec<RocPoint>,
    /// At the paper's τ = μ + kσ.
    pub paper: RocPoint,
    /// At the τ the calibration chose (its [`TauRule`]).
    pub chosen: RocPoint,
    /// The lowest τ above every held-out nominal score (no false alarm on that data).
    pub zero_false_alarm: RocPoint,
}

/// What a fused calibration measured and wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct MonitorReport {
    /// The calibration written.
    pub calibration: DetectorCalibration,
    /// The file written.
    pub calibration_path: PathBuf,
    /// Nominal flights (π_θ's, the MPC's).
    pub nominal_flights: (usize, usize),
    /// Fault flights behind the ROC.
    pub fault_flights: usize,
    /// Per channel, in `Channel` order.
    pub roc: Vec<ChannelRoc>,
    /// The rule that set τ.
    pub rule: TauRule,
}

/// One flight's per-cycle monitor scores and faulted channels.
type Flight = Vec<([f32; NUM_CHANNELS], [bool; NUM_CHANNELS])>;

/// Flies one episode with `flown_by`'s stack, its detector unarmed, and a set of monitors beside
/// it fed the same frames and the stack's navigation estimate.
fn fly(flown_by: Method, sil: &SilConfig, seed: u64) -> Result<Flight, CalibrateError> {
    let (mut env, mut obs, mut stack) = unarmed_flight(flown_by, sil, seed)?;
    let mut monitors = FrameMonitors::new(sil.env.dt_s);
    let mut out = Vec::new();
    // The channels faulted in `obs`: a step reports those of the frame it returns, so the reset
    // frame's are none.
    let mut faulted = [false; NUM_CHANNELS];
    for cycle in 0u32.. {
        let o = stack.step(&obs, u64::from(cycle) * u64::from(MAJOR_FRAME_US));
        out.push((monitors.score(&obs, &o.nav), faulted));
        let step = env.step(&o.command, o.fault_switch())?;
        faulted = step.info.faulted;
        obs = step.obs;
        if step.terminated || step.truncated {
            break;
        }
    }
    Ok(out)
}

fn fly_all(
    jobs: &[(Method, u64)],
    sil: &SilConfig,
    tick: &(dyn Fn(&'static str) + Sync),
    phase: &'static str,
) -> Result<Vec<Flight>, CalibrateError> {
    jobs.par_iter()
        .map(|&(m, seed)| {
            let f = fly(m, sil, seed);
            tick(phase);
            f
        })
        .collect()
}

/// The largest finite value of `v` (0 for none).
fn finite_max(v: &[f32]) -> f32 {
    v.iter()
        .copied()
        .filter(|x| x.is_finite())
        .fold(0.0f32, f32::max)
}

/// The ROC of one channel over a log-spaced sweep spanning its scores, with its points at the
/// paper's τ and at the τ chosen.
pub fn roc(channel: Channel, s: &ChannelScores, paper_tau: f32, tau: f32) -> ChannelRoc {
    let rate = |v: &[f32], t: f32| {
        v.iter().filter(|&&x| x.is_nan() || x > t).count() as f64 / v.len().max(1) as f64
    };
    let point = |t: f32| RocPoint {
        tau: t,
        false_alarm: rate(&s.nominal, t),
        detection: rate(&s.faulted, t),
    };
    let top = finite_max(&s.nominal).max(finite_max(&s.faulted)).max(tau);
    let bottom = (tau / 100.0).max(1e-6);
    let points = (0..ROC_POINTS)
        .map(|i| {
            let f = i as f32 / (ROC_POINTS - 1) as f32;
            point(bottom * (top / bottom).powf(f))
        })
        .collect();
    ChannelRoc {
        channel,
        points,
        paper: point(paper_tau),
        chosen: point(tau),
        zero_false_alarm: point(finite_max(&s.nominal)),
    }
}

/// Runs the fused calibration of `cfg.method` (a method with frame monitors).
pub fn calibrate_monitors(
    cfg: &CalibrateConfig,
    rule: TauRule,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<MonitorReport, CalibrateError> {
    cfg.validate()?;
    let method = cfg.method;
    let dir = &cfg.sil.stack.weights_dir;
    method.check_available(dir)?;
    // The VAE's τ is the one its weights were calibrated with.
    let vae_method = method.weights_method();
    let vae_path = vae_method.calibration_path(dir);
    let vae_cal = DetectorCalibration::load(&vae_path).map_err(|e| {
        CalibrateError::Sil(SilError::Method(MethodError::CalibrationInvalid {
            method: method.name(),
            path: vae_path.display().to_string(),
            reason: e.to_string(),
            command: vae_method.calibrate_command(dir),
        }))
    })?;

    let mut nominal = cfg.sil.clone();
    nominal.env.faults = FaultConfig::none();
    let groups = [
        (method, cfg.episodes, 0u64),
        (Method::Mpc, cfg.fallback_episodes, FALLBACK_SEED_OFFSET),
    ];
    let total = cfg.episodes + cfg.fallback_episodes + cfg.fault_episodes * FaultKind::ALL.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let tick = |phase: &'static str| {
        let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress(Progress {
            done: d,
            total,
            phase,
        });
    };

    let mut scores: [ChannelScores; NUM_CHANNELS] = Default::default();
    for (flown_by, count, offset) in groups {
        if count == 0 {
            continue;
        }
        let jobs: Vec<_> = (0..count)
            .map(|i| (flown_by, cfg.seed + offset + i as u64))
            .collect();
        let flights = fly_all(&jobs, &nominal, &tick, "nominal flights")?;
        let held =
            ((count as f32 * cfg.held_out_fraction).round() as usize).clamp(1, count.max(2) - 1);
        // Only the held-out episodes set τ: the monitors have nothing to train, and the same
        // split as the VAE's keeps the two calibrations comparable.
        for f in &flights[count - held..] {
            for (s, _) in f {
                for c in 0..NUM_CHANNELS {
                    scores[c].nominal.push(s[c]);
                }
            }
        }
    }
    if scores[0].nominal.len() < 2 {
        return Err(CalibrateError::InvalidParameter {
            field: "episodes",
            reason: "no held-out nominal cycles: fly more or longer episodes".into(),
        });
    }
    let mut paper_tau = [0.0f32; NUM_CHANNELS];
    for c in 0..NUM_CHANNELS {
        paper_tau[c] = models::detector::calibrate(&scores[c].nominal, cfg.k)?.tau_fault();
    }

    // Fault flights for the ROC: every kind, onsets over the configured range.
    let mut jobs_by_kind = Vec::new();
    for (k, kind) in FaultKind::ALL.into_iter().enumerate() {
        for i in 0..cfg.fault_episodes {
            jobs_by_kind.push((
                kind,
                cfg.seed + ROC_SEED_OFFSET + (k * cfg.fault_episodes + i) as u64,
            ));
        }
    }
    let flights: Vec<Flight> = jobs_by_kind
        .par_iter()
        .map(|&(kind, seed)| {
            let mut sil = cfg.sil.clone();
            sil.env.faults = FaultConfig {
                onset_s: cfg.fault_onset_s,
                kinds: vec![kind],
                ..FaultConfig::evaluation()
            };
            let f = fly(method, &sil, seed);
            tick("fault flights");
            f
        })
        .collect::<Result<_, _>>()?;
    for f in &flights {
        for (s, faulted) in f {
            for c in 0..NUM_CHANNELS {
                if faulted[c] {
                    scores[c].faulted.push(s[c]);
                }
            }
        }
    }
    let channel_tau: [f32; NUM_CHANNELS] =
        std::array::from_fn(|c| rule.tau(paper_tau[c], &scores[c]));
    if let Some(c) = Channel::ALL
        .iter()
        .find(|c| channel_tau[c.index()].partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater))
    {
        return Err(CalibrateError::InvalidParameter {
            field: "seconds",
            reason: format!(
                "every held-out nominal score of the {} monitor is 0, so it has no threshold: fly \
                 longer episodes (the gyro monitor scores from {} s on)",
                c.name(),
                stack::monitors::gyro::WARM_UP_CYCLES as f32 * cfg.sil.env.dt_s
            ),
        });
    }

    let (n, m) = cfg.sil.stack.core.latch.n_of_m();
    let calibration = DetectorCalibration {
        overall: vae_cal.overall,
        channel_tau,
        n,
        m,
        k_clear: cfg.sil.stack.core.latch.k_clear(),
        decide_on: DecideOn::Channels,
        deciding_channels: DECIDING_CHANNELS,
        held_out_samples: scores[0].nominal.len(),
        provenance: cfg.provenance.clone(),
    };
    let path = method.calibration_path(dir);
    calibration.save(&path)?;
    // The manifest's digests follow the file (stack::manifest).
    stack::manifest::record_files(method, dir).map_err(|source| {
        stack::calibration::CalibrationError::Io {
            path: stack::manifest::manifest_path(dir, method.weights_method())
                .display()
                .to_string(),
            source,
        }
    })?;
    let roc = Channel::ALL
        .iter()
        .map(|&c| {
            let i = c.index();
            roc(c, &scores[i], paper_tau[i], channel_tau[i])
        })
        .collect();
    Ok(MonitorReport {
        calibration,
        calibration_path: path,
        nominal_flights: (cfg.episodes, cfg.fallback_episodes),
        fault_flights: flights.len(),
        roc,
        rule,
    })
}
