//! Campaigns: every method over the same episode seeds, episodes in parallel (rayon), results in
//! seed order so that a campaign is a pure function of its configuration.

use std::path::PathBuf;

use rayon::prelude::*;

use super::error::SilError;
use super::executive::{run_episode, EpisodeResult, SilConfig};
use super::method::{Method, MethodError};
use super::metrics::{EpisodeMetrics, MethodSummary};
use crate::faults::FaultKind;

/// Where weights live, relative to the workspace root.
pub const DEFAULT_WEIGHTS_DIR: &str = "models/weights";

/// A campaign.
#[derive(Debug, Clone, PartialEq)]
pub struct CampaignConfig {
    /// Methods, in report order.
    pub methods: Vec<Method>,
    /// Episodes per method.
    pub episodes: usize,
    /// Seed of the first episode; episode `i` uses `seed + i`.
    pub seed: u64,
    /// Restrict the scheduled fault to these kinds (`None`: all of F).
    pub fault_kinds: Option<Vec<FaultKind>>,
    /// Plant, core and controllers.
    pub sil: SilConfig,
    /// Directory of the weight files.
    pub weights_dir: PathBuf,
    /// Run episodes concurrently on rayon's pool (each decision stays single-threaded).
    pub parallel: bool,
}

/// One method's part of a campaign.
#[derive(Debug, Clone)]
pub struct MethodResult {
    /// The method.
    pub method: Method,
    /// Its figures, or why it was skipped.
    pub status: Result<MethodRun, MethodError>,
}

/// A method that flew.
#[derive(Debug, Clone)]
pub struct MethodRun {
    /// Table row.
    pub summary: MethodSummary,
    /// Per-episode figures, in seed order.
    pub metrics: Vec<EpisodeMetrics>,
    /// The episodes, in seed order.
    pub episodes: Vec<EpisodeResult>,
}

/// A whole campaign.
#[derive(Debug, Clone)]
pub struct CampaignResult {
    /// The configuration it ran.
    pub config: CampaignConfig,
    /// Per method, in the configured order.
    pub methods: Vec<MethodResult>,
}

impl CampaignConfig {
    /// Checks the parameters that come from users.
    pub fn validate(&self) -> Result<(), SilError> {
        let bad = |field, reason: &str| {
            Err(SilError::InvalidParameter {
                field,
                reason: reason.into(),
            })
        };
        if self.methods.is_empty() {
            return bad("methods", "no method given");
        }
        if self.episodes == 0 || self.episodes > 100_000 {
            return bad("episodes", "must be in 1..=100000");
        }
        if matches!(&self.fault_kinds, Some(k) if k.is_empty()) {
            return bad("fault_kinds", "empty set of fault kinds");
        }
        self.sil.env.validate()?;
        Ok(())
    }

    /// The seeds every method flies.
    pub fn seeds(&self) -> Vec<u64> {
        (0..self.episodes as u64)
            .map(|i| self.seed.wrapping_add(i))
            .collect()
    }
}

/// Runs the campaign; `progress` is called once per finished episode (from any thread).
pub fn run_campaign(
    cfg: &CampaignConfig,
    progress: &(dyn Fn(Method) + Sync),
) -> Result<CampaignResult, SilError> {
    cfg.validate()?;
    let mut sil = cfg.sil.clone();
    sil.weights_dir = cfg.weights_dir.clone();
    if let Some(k) = &cfg.fault_kinds {
        sil.env.faults.kinds = k.clone();
    }
    let seeds = cfg.seeds();
    let mut methods = Vec::with_capacity(cfg.methods.len());
    for &method in &cfg.methods {
        if let Err(e) = method.check_available(&cfg.weights_dir) {
            methods.push(MethodResult {
                method,
                status: Err(e),
            });
            continue;
        }
        let fly = |(i, &seed): (usize, &u64)| {
            let mut c = sil.clone();
            // Figures only for the first episode: they hold a LiDAR sweep and the debris field.
            c.record_figures = sil.record_figures && i == 0;
            let r = run_episode(method, &c, seed);
            progress(method);
            r
        };
        let episodes: Vec<EpisodeResult> = if cfg.parallel {
            seeds
                .par_iter()
                .enumerate()
                .map(fly)
                .collect::<Result<_, _>>()?
        } else {
            seeds
                .iter()
                .enumerate()
                .map(fly)
                .collect::<Result<_, _>>()?
        };
        let dt = sil.env.dt_s;
        let metrics: Vec<EpisodeMetrics> =
            episodes.iter().map(|e| EpisodeMetrics::of(e, dt)).collect();
        let summary = MethodSummary::of(method, &episodes, &metrics);
        methods.push(MethodResult {
            method,
            status: Ok(MethodRun {
                summary,
                metrics,
                episodes,
            }),
        });
    }
    Ok(CampaignResult {
        config: cfg.clone(),
        methods,
    })
}
