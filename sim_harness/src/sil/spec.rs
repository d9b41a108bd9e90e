//! A campaign as the user states it ([`CampaignSpec`], what a shard manifest stores), the
//! configuration it builds, and the hashes that tell whether two runs flew the same campaign.
//!
//! The hashes are FNV-1a (64 bit) over the `Debug` form of the whole effective configuration
//! (plant, core, filter, MPC, π_safe, injections, fault kinds) plus the bytes of the method's
//! weight and calibration files and the digest of the flight code the binary was built from
//! ([`FLIGHT_CODE_DIGEST`]): a changed default or kernel in a newer binary, another preset or
//! other weights all give another key, so stale episodes are never reused or merged.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::campaign::CampaignConfig;
use super::error::SilError;
use super::executive::SilConfig;
use crate::config::EnvConfig;
use crate::faults::FaultKind;
use gnc::mpc::MpcConfig;
use gnc::safe::SafeMode;
use stack::method::Method;
use stack::{ExecClock, PilotRuntime, Precision};

pub use stack::manifest::fnv1a64;

/// A campaign in the user's terms (the CLI's options); serializable into shard manifests.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CampaignSpec {
    /// Method names, in report order.
    pub methods: Vec<String>,
    /// Episodes per method.
    pub episodes: usize,
    /// Seed of episode 0 (episode i flies seed + i).
    pub seed: u64,
    /// Restrict the scheduled fault to these kinds (names); `None`: all of F.
    pub fault_kinds: Option<Vec<String>>,
    /// Plant sensor preset: `train` or `paper`.
    pub preset: String,
    /// Shorter episodes than the preset's 120 s (quick runs, tests).
    pub max_steps: Option<u32>,
    /// Fault onset range, s, instead of U(10, 90) (quick runs, tests).
    pub fault_onset_s: Option<(f64, f64)>,
    /// Transient fault duration range, s, instead of U(2, 6).
    pub fault_duration_s: Option<(f64, f64)>,
    /// Keep the figure data of episode 0 (Fig. 1 and Fig. 4 of the report).
    pub record_figures: bool,
    /// π_safe's law by name (`station-keeping`, `velocity-nulling`); `None`: the SIL default.
    /// Absent from shard manifests written before the option existed, which flew the default.
    #[serde(default)]
    pub safe_law: Option<String>,
    /// Fly the ViT agents on the fixed-memory runtime (`StackConfig::fixed_memory_inference`).
    /// Written only when on, so a campaign without it keeps its hash and older manifests read.
    #[serde(default, skip_serializing_if = "is_false")]
    pub fixed_memory_inference: bool,
    /// With `fixed_memory_inference`, the encoder in int8 (`stack::Precision::Int8`). Written
    /// only when on.
    #[serde(default, skip_serializing_if = "is_false")]
    pub int8_inference: bool,
    /// Fly in real time: frames paced at 50 ms of wall time, the rate groups timed by the wall
    /// clock (`stack::ExecClock::Wall`), the MPC under its own time limit. Written only when on.
    #[serde(default, skip_serializing_if = "is_false")]
    pub realtime: bool,
}

fn is_false(b: &bool) -> bool {
    !*b
}

fn invalid(field: &'static str, reason: String) -> SilError {
    SilError::InvalidParameter { field, reason }
}

/// Parses a fault kind name.
pub fn parse_kind(s: &str) -> Result<FaultKind, SilError> {
    FaultKind::ALL
        .iter()
        .copied()
        .find(|k| k.name() == s)
        .ok_or_else(|| {
            invalid(
                "fault-type",
                format!("`{s}` is not one of blackout, bias, noise, multi"),
            )
        })
}

/// Parses π_safe's law name.
pub fn parse_safe_law(s: &str) -> Result<SafeMode, SilError> {
    SafeMode::ALL
        .iter()
        .copied()
        .find(|m| m.name() == s)
        .ok_or_else(|| {
            invalid(
                "safe-law",
                format!("`{s}` is not one of station-keeping, velocity-nulling"),
            )
        })
}

/// The plant preset by name.
pub fn preset(name: &str) -> Result<EnvConfig, SilError> {
    stack::SensorPreset::parse(name)
        .map(EnvConfig::for_preset)
        .map_err(|e| invalid("preset", e.to_string()))
}

impl CampaignSpec {
    /// The defaults of `aeronav sil`: every method, train sensors, figures on.
    pub fn new(episodes: usize, seed: u64) -> Self {
        CampaignSpec {
            methods: Method::names().into_iter().map(String::from).collect(),
            episodes,
            seed,
            fault_kinds: None,
            preset: "train".into(),
            max_steps: None,
            fault_onset_s: None,
            fault_duration_s: None,
            record_figures: true,
            safe_law: None,
            fixed_memory_inference: false,
            int8_inference: false,
            realtime: false,
        }
    }

    /// Builds (and validates) the campaign configuration.
    pub fn config(&self, weights_dir: &Path, parallel: bool) -> Result<CampaignConfig, SilError> {
        let mut env = preset(&self.preset)?;
        if let Some(n) = self.max_steps {
            env.max_steps = n;
        }
        let methods = self
            .methods
            .iter()
            .map(|n| Method::parse(n.trim()))
            .collect::<Result<Vec<_>, _>>()?;
        let mut sil = SilConfig::evaluation(env);
        let range = |r: (f64, f64), field| {
            let (a, b) = (r.0 as f32, r.1 as f32);
            if a.is_finite() && b.is_finite() && a >= 0.0 && a <= b {
                Ok((a, b))
            } else {
                Err(invalid(field, format!("{r:?} is not a range 0 <= a <= b")))
            }
        };
        if let Some(r) = self.fault_onset_s {
            sil.env.faults.onset_s = range(r, "fault-onset")?;
        }
        if let Some(r) = self.fault_duration_s {
            sil.env.faults.duration_s = range(r, "fault-duration")?;
        }
        sil.record_figures = self.record_figures;
        if let Some(law) = &self.safe_law {
            sil.stack.safe.mode = parse_safe_law(law)?;
        }
        sil.stack.pilot_runtime = match (self.fixed_memory_inference, self.int8_inference) {
            (false, false) => PilotRuntime::Candle,
            (true, false) => PilotRuntime::FixedMemory(Precision::F32),
            (true, true) => PilotRuntime::FixedMemory(Precision::Int8),
            (false, true) => {
                return Err(invalid(
                    "int8",
                    "int8 inference is the fixed-memory runtime's (fixed_memory_inference)".into(),
                ))
            }
        };
        if self.realtime {
            if parallel {
                return Err(invalid(
                    "realtime",
                    "a real-time run flies one episode at a time (sequential)".into(),
                ));
            }
            sil.stack.clock = ExecClock::Wall;
            // The MPC's own deadline binds again: under the wall clock a slow solve is late.
            sil.stack.mpc.time_limit_s = MpcConfig::default().time_limit_s;
        }
        let cfg = CampaignConfig {
            methods,
            episodes: self.episodes,
            seed: self.seed,
            fault_kinds: self
                .fault_kinds
                .as_ref()
                .map(|ks| ks.iter().map(|k| parse_kind(k)).collect())
                .transpose()?,
            sil,
            weights_dir: weights_dir.to_path_buf(),
            parallel,
        };
        cfg.validate()?;
        Ok(cfg)
    }
}

/// Digest of the files a method loads (weights, calibration), `absent` for each that is not
/// there; empty for methods that need none.
fn weights_digest(method: Method, dir: &Path) -> String {
    if !method.needs_weights() {
        return String::new();
    }
    [method.weights_path(dir), method.calibration_path(dir)]
        .iter()
        .map(|p| match std::fs::read(p) {
            Ok(b) => format!("{:016x}", fnv1a64(&b)),
            Err(_) => "absent".into(),
        })
        .collect::<Vec<_>>()
        .join("-")
}

/// Digest of the flight code this binary was built from: the sources of `fsw`, `gnc`, `models`
/// and this crate and the locked dependency versions (`build.rs`). Part of every
/// First seed of the results page's campaign (`aeronav paper`'s default): episode i of every
/// method flies seed `RESULTS_SEED_BASE + i`. Fixed, so pages of different builds pair by seed;
/// nothing that ships is chosen on these seeds.
pub const RESULTS_SEED_BASE: u64 = 500_000;

/// First seed of the detection benchmark (`aeronav detect-eval`'s default): fault flight i flies
/// `DETECTION_SEED_BASE + i`, fault-free flight i `DETECTION_SEED_BASE + 100 000 + i`. No
/// calibration, selection or results-page flight uses these seeds.
pub const DETECTION_SEED_BASE: u64 = 700_000;

/// First seed of the selection flights that choose what ships (`train::select`): episode i flies
/// `SELECTION_SEED_BASE + i`, a training seed (bit 62 set, as the trainers' episode seeds are),
/// so selection never sees an evaluation seed.
pub const SELECTION_SEED_BASE: u64 = (1 << 62) | (0x005E_1EC7 << 20);

const _: () = assert!(SELECTION_SEED_BASE & (1 << 62) != 0 && SELECTION_SEED_BASE > 1 << 62);
const _: () = assert!(RESULTS_SEED_BASE < 1 << 62);

/// [`flight_key`], so episodes flown by another build are flown again, never reused.
pub const FLIGHT_CODE_DIGEST: &str = env!("AERONAV_FLIGHT_CODE_DIGEST");

/// The key of one method's flights under `cfg`: equal keys fly identical episodes per seed.
pub fn flight_key(cfg: &CampaignConfig, method: Method) -> String {
    flight_key_for_code(cfg, method, FLIGHT_CODE_DIGEST)
}

/// [`flight_key`] as a build with flight-code digest `code` computes it.
pub fn flight_key_for_code(cfg: &CampaignConfig, method: Method, code: &str) -> String {
    let mut sil = cfg.effective_sil();
    // Where the files live and whether figures are kept do not change a flight.
    sil.stack.weights_dir = Default::default();
    sil.record_figures = false;
    let text = format!(
        "{sil:?}|{}|{}|{code}",
        method.name(),
        weights_digest(method, &cfg.weights_dir)
    );
    format!("{:016x}", fnv1a64(text.as_bytes()))
}

/// The hash of the whole campaign: its methods' keys, episode count and seeds.
pub fn campaign_hash(cfg: &CampaignConfig) -> String {
    let keys: Vec<String> = cfg.methods.iter().map(|&m| flight_key(cfg, m)).collect();
    let text = format!(
        "{}|{}|{}|{}",
        cfg.episodes,
        cfg.seed,
        cfg.sil.record_figures,
        keys.join(",")
    );
    format!("{:016x}", fnv1a64(text.as_bytes()))
}
