//! Campaigns: every method over the same episode seeds, episodes in parallel (rayon), results in
//! seed order so that a campaign is a pure function of its configuration.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;

use super::error::SilError;
use super::executive::{run_episode, EpisodeResult, SilConfig};
use super::metrics::{EpisodeMetrics, MethodSummary};
use super::record;
use super::spec::flight_key;
use crate::faults::FaultKind;
use stack::method::{Method, MethodError};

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
    /// Of which read back from a store rather than flown by this run.
    pub reused: usize,
}

/// A whole campaign.
#[derive(Debug, Clone)]
pub struct CampaignResult {
    /// The configuration it ran.
    pub config: CampaignConfig,
    /// Per method, in the configured order.
    pub methods: Vec<MethodResult>,
}

impl CampaignResult {
    /// Episodes read back from the store instead of flown, over every method that flew.
    pub fn reused(&self) -> usize {
        self.methods
            .iter()
            .filter_map(|m| m.status.as_ref().ok())
            .map(|r| r.reused)
            .sum()
    }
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

impl CampaignConfig {
    /// The SIL configuration every episode flies (the campaign's fault kinds applied).
    pub fn effective_sil(&self) -> SilConfig {
        let mut sil = self.sil.clone();
        sil.stack.weights_dir = self.weights_dir.clone();
        if let Some(k) = &self.fault_kinds {
            sil.env.faults.kinds = k.clone();
        }
        sil
    }
}

impl MethodRun {
    /// Metrics and the table row of a method's episodes (in seed order).
    pub fn of(method: Method, episodes: Vec<EpisodeResult>, dt: f32) -> Self {
        let metrics: Vec<EpisodeMetrics> =
            episodes.iter().map(|e| EpisodeMetrics::of(e, dt)).collect();
        let summary = MethodSummary::of(method, &episodes, &metrics);
        MethodRun {
            summary,
            metrics,
            episodes,
            reused: 0,
        }
    }
}

/// Runs the campaign; `progress` is called once per finished episode (from any thread).
pub fn run_campaign(
    cfg: &CampaignConfig,
    progress: &(dyn Fn(Method) + Sync),
) -> Result<CampaignResult, SilError> {
    run_campaign_part(cfg, 0..cfg.episodes, None, progress)
}

/// Runs episodes `indices` of the campaign (a shard, or all of it). With a `store`, every
/// finished episode is written to `<store>/<method>/<seed>.{csv,json}` as soon as it lands, and
/// episodes already there under the same flight key are read back instead of flown again: a
/// killed run restarted with the same store picks up where it stopped.
pub fn run_campaign_part(
    cfg: &CampaignConfig,
    indices: Range<usize>,
    store: Option<&Path>,
    progress: &(dyn Fn(Method) + Sync),
) -> Result<CampaignResult, SilError> {
    cfg.validate()?;
    if indices.end > cfg.episodes || indices.start > indices.end {
        return Err(SilError::InvalidParameter {
            field: "shard",
            reason: format!(
                "episodes {}..{} outside 0..{}",
                indices.start, indices.end, cfg.episodes
            ),
        });
    }
    let sil = cfg.effective_sil();
    let mut methods = Vec::with_capacity(cfg.methods.len());
    for &method in &cfg.methods {
        if let Err(e) = method.check_available(&cfg.weights_dir) {
            methods.push(MethodResult {
                method,
                status: Err(e),
            });
            continue;
        }
        let key = flight_key(cfg, method);
        let dir = store.map(|s| s.join(method.name()));
        let reused = AtomicUsize::new(0);
        let fly = |i: usize| -> Result<EpisodeResult, SilError> {
            let seed = cfg.seed.wrapping_add(i as u64);
            let mut c = sil.clone();
            // Figures only for the first episode: they hold a LiDAR sweep and the debris field.
            c.record_figures = sil.record_figures && i == 0;
            if let Some(d) = &dir {
                // An unreadable record (edited, or from another format) is flown again.
                if let Ok(Some(done)) = record::read(d, seed) {
                    if done.key == key && (!c.record_figures || done.episode.figures.is_some()) {
                        reused.fetch_add(1, Ordering::Relaxed);
                        progress(method);
                        return Ok(done.episode);
                    }
                }
            }
            let r = run_episode(method, &c, seed)?;
            if let Some(d) = &dir {
                record::write(d, &r, &key)?;
            }
            progress(method);
            Ok(r)
        };
        let flown: Result<Vec<EpisodeResult>, SilError> = if cfg.parallel {
            indices.clone().into_par_iter().map(fly).collect()
        } else {
            indices.clone().map(fly).collect()
        };
        let episodes = match flown {
            Ok(e) => e,
            // A method that cannot fly (e.g. a detector without its calibration, found only when
            // the weights load) is skipped with its reason, like one without weights.
            Err(SilError::Method(e)) => {
                methods.push(MethodResult {
                    method,
                    status: Err(e),
                });
                continue;
            }
            Err(e) => return Err(e),
        };
        let mut run = MethodRun::of(method, episodes, sil.env.dt_s);
        run.reused = reused.into_inner();
        methods.push(MethodResult {
            method,
            status: Ok(run),
        });
    }
    Ok(CampaignResult {
        config: cfg.clone(),
        methods,
    })
}
