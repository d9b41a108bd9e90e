//! Sharded campaigns: `aeronav sil --shard k/n` flies a contiguous block of the episode indices
//! into a shard folder, `aeronav merge` reads every shard back and builds exactly the campaign
//! result (and so the report) the unsharded run builds.
//!
//! Shard `k` of `n` (0 ≤ k < n) flies episode indices `⌊kN/n⌋ .. ⌊(k+1)N/n⌋` of every method, so
//! the shards tile `0..N` without overlap and differ in size by at most one. A shard folder holds
//! `shard.json` (the campaign spec, its hash, the shard, which methods flew, complete or not)
//! and `episodes/<method>/<seed>.{csv,json}` ([`super::record`]): the telemetry of every cycle
//! and everything else the metrics and figures need, including every decision's latency, so the
//! merged latency percentiles are computed over all decisions, not averaged over shards.
//! Re-running a shard into the same folder resumes it.

use std::fs;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::campaign::{run_campaign_part, CampaignConfig, CampaignResult, MethodResult, MethodRun};
use super::error::SilError;
use super::record;
use super::spec::{campaign_hash, flight_key, CampaignSpec};
use stack::method::{Method, MethodError};

/// Format tag of `shard.json`.
pub const SHARD_FORMAT: &str = "aeronav-shard/2";
/// The manifest's file name in a shard folder.
pub const MANIFEST: &str = "shard.json";
/// The episode records' folder in a shard folder.
pub const EPISODES: &str = "episodes";

/// One of `n` equal parts of a campaign's episode indices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "RawShard")]
pub struct Shard {
    /// Index, `0..n`.
    pub k: usize,
    /// Number of shards, ≥ 1.
    pub n: usize,
}

fn invalid(reason: String) -> SilError {
    SilError::InvalidParameter {
        field: "shard",
        reason,
    }
}

/// A shard as a file spells it, checked by [`Shard::new`] before it becomes one (a manifest
/// edited to `n = 2⁶²` must not size an allocation).
#[derive(Deserialize)]
struct RawShard {
    k: usize,
    n: usize,
}

impl TryFrom<RawShard> for Shard {
    type Error = SilError;
    fn try_from(r: RawShard) -> Result<Shard, SilError> {
        Shard::new(r.k, r.n)
    }
}

/// Most shards a campaign splits into (far above any cluster's array size; keeps `k · N`
/// within `usize` for any campaign of up to 2⁴⁰ episodes).
pub const MAX_SHARDS: usize = 1 << 20;

impl Shard {
    /// The whole campaign as one shard.
    pub const WHOLE: Shard = Shard { k: 0, n: 1 };

    /// Checks `k < n` and `1 ≤ n ≤` [`MAX_SHARDS`].
    pub fn new(k: usize, n: usize) -> Result<Shard, SilError> {
        if n == 0 {
            return Err(invalid("n must be at least 1 (k/n with 0 <= k < n)".into()));
        }
        if n > MAX_SHARDS {
            return Err(invalid(format!("n = {n}: at most {MAX_SHARDS} shards")));
        }
        if k >= n {
            return Err(invalid(format!(
                "k = {k} is not below n = {n}: shards are numbered 0..{n}, e.g. 0/{n} .. {}/{n}",
                n - 1
            )));
        }
        Ok(Shard { k, n })
    }

    /// Parses `k/n` (as Slurm's `$SLURM_ARRAY_TASK_ID/$N` or Kubernetes' `$JOB_COMPLETION_INDEX/$N`).
    pub fn parse(s: &str) -> Result<Shard, SilError> {
        let (k, n) = s
            .split_once('/')
            .ok_or_else(|| invalid(format!("`{s}` is not k/n (e.g. 3/10)")))?;
        let num = |v: &str, what: &str| {
            v.trim()
                .parse::<usize>()
                .map_err(|_| invalid(format!("`{s}`: {what} `{v}` is not a non-negative integer")))
        };
        Shard::new(num(k, "k")?, num(n, "n")?)
    }

    /// The episode indices of this shard in a campaign of `episodes` (contiguous block).
    pub fn range(self, episodes: usize) -> Range<usize> {
        (self.k * episodes / self.n)..((self.k + 1) * episodes / self.n)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.k, self.n)
    }
}

/// `shard.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardManifest {
    /// [`SHARD_FORMAT`].
    pub format: String,
    /// [`campaign_hash`] of the campaign.
    pub campaign_hash: String,
    /// The campaign as stated.
    pub spec: CampaignSpec,
    /// Which shard.
    pub shard: Shard,
    /// Its episode indices.
    pub episodes: Range<usize>,
    /// Weights folder the shard flew from.
    pub weights_dir: String,
    /// Methods that flew (the others were skipped: no weights or not wired).
    pub flew: Vec<String>,
    /// Episodes it ran at once (decision latency depends on it).
    pub threads: usize,
    /// Every episode is on disk.
    pub complete: bool,
    /// `aeronav-sim` version that flew it.
    pub version: String,
    /// FNV-1a 64 (hex) of the manifest with this field empty: an edited manifest (a shard
    /// marked complete, a method added to `flew`) fails it when read.
    pub digest: String,
}

impl ShardManifest {
    /// The digest of every other field: what `digest` must hold.
    pub fn digest_of(&self) -> Result<String, serde_json::Error> {
        let blank = ShardManifest {
            digest: String::new(),
            ..self.clone()
        };
        let text = serde_json::to_string(&blank)?;
        Ok(format!("{:016x}", super::spec::fnv1a64(text.as_bytes())))
    }
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> SilError + '_ {
    move |source| SilError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn bad(path: &Path, reason: impl Into<String>) -> SilError {
    SilError::Record {
        path: path.display().to_string(),
        reason: reason.into(),
    }
}

/// Reads a shard folder's manifest.
pub fn read_manifest(dir: &Path) -> Result<ShardManifest, SilError> {
    let p = dir.join(MANIFEST);
    let text = fs::read_to_string(&p).map_err(io(&p))?;
    parse_manifest(&text, &p)
}

/// Validates a shard manifest's text; `path` only names it in errors.
pub fn parse_manifest(text: &str, path: &Path) -> Result<ShardManifest, SilError> {
    let m: ShardManifest = serde_json::from_str(text).map_err(|e| bad(path, e.to_string()))?;
    if m.format != SHARD_FORMAT {
        return Err(bad(path, format!("format `{}` unknown", m.format)));
    }
    Shard::new(m.shard.k, m.shard.n).map_err(|e| bad(path, e.to_string()))?;
    if m.digest_of().map_err(|e| bad(path, e.to_string()))? != m.digest {
        return Err(bad(
            path,
            "digest differs: the manifest was changed after it was written",
        ));
    }
    Ok(m)
}

/// Writes a shard folder's manifest, sealed with its digest, whole or not at all
/// ([`super::record::write_whole`]).
pub fn write_manifest(dir: &Path, m: &ShardManifest) -> Result<(), SilError> {
    let p = dir.join(MANIFEST);
    let sealed = ShardManifest {
        digest: m.digest_of().map_err(|e| bad(&p, e.to_string()))?,
        ..m.clone()
    };
    let text = serde_json::to_string_pretty(&sealed).map_err(|e| bad(&p, e.to_string()))?;
    super::record::write_whole(&p, |tmp| fs::write(tmp, text).map_err(io(tmp)))
}

/// Flies shard `shard` of the campaign `spec` into the folder `dir` (resuming what is there).
pub fn run_shard(
    spec: &CampaignSpec,
    weights_dir: &Path,
    parallel: bool,
    threads: usize,
    shard: Shard,
    dir: &Path,
    progress: &(dyn Fn(Method) + Sync),
) -> Result<CampaignResult, SilError> {
    let cfg = spec.config(weights_dir, parallel)?;
    if shard.n > cfg.episodes {
        return Err(invalid(format!(
            "{} shards for {} episodes: some shards would be empty",
            shard.n, cfg.episodes
        )));
    }
    let hash = campaign_hash(&cfg);
    if dir.join(MANIFEST).is_file() {
        let old = read_manifest(dir)?;
        if old.campaign_hash != hash || old.shard != shard {
            return Err(invalid(format!(
                "{} holds shard {} of campaign {}, not shard {shard} of campaign {hash}; use another folder",
                dir.display(),
                old.shard,
                old.campaign_hash
            )));
        }
    }
    fs::create_dir_all(dir).map_err(io(dir))?;
    let mut manifest = ShardManifest {
        format: SHARD_FORMAT.into(),
        campaign_hash: hash,
        spec: spec.clone(),
        shard,
        episodes: shard.range(cfg.episodes),
        weights_dir: weights_dir.display().to_string(),
        flew: Vec::new(),
        threads,
        complete: false,
        version: env!("CARGO_PKG_VERSION").into(),
        digest: String::new(),
    };
    write_manifest(dir, &manifest)?;
    let result = run_campaign_part(
        &cfg,
        manifest.episodes.clone(),
        Some(&dir.join(EPISODES)),
        progress,
    )?;
    manifest.flew = result
        .methods
        .iter()
        .filter(|m| m.status.is_ok())
        .map(|m| m.method.name().to_string())
        .collect();
    manifest.complete = true;
    write_manifest(dir, &manifest)?;
    Ok(result)
}

/// Why a method that the shards skipped cannot fly, as the unsharded run would report it: the
/// weights check, or else the error of loading them for one (one-cycle) episode.
fn skip_reason(cfg: &CampaignConfig, method: Method) -> Result<MethodError, SilError> {
    if let Err(e) = method.check_available(&cfg.weights_dir) {
        return Ok(e);
    }
    let mut sil = cfg.effective_sil();
    sil.env.max_steps = 1;
    sil.record_figures = false;
    match super::executive::run_episode(method, &sil, cfg.seed) {
        Err(SilError::Method(e)) => Ok(e),
        Err(e) => Err(e),
        Ok(_) => Err(SilError::Merge(format!(
            "`{}` flies with these weights but the shards skipped it",
            method.name()
        ))),
    }
}

/// A merged campaign.
pub struct Merged {
    /// The campaign, as the unsharded run would have returned it.
    pub result: CampaignResult,
    /// Episodes run at once (the largest over the shards).
    pub threads: usize,
    /// The shards' manifests, by shard index.
    pub manifests: Vec<ShardManifest>,
}

/// Merges complete shard folders of one campaign. Refuses shards of different campaigns
/// (configuration hash), incomplete shards, a shard given twice and missing shards.
/// `weights_dir` overrides the folder the shards flew from (the merge re-checks the weights'
/// digests, which are part of the hash).
pub fn merge(dirs: &[PathBuf], weights_dir: Option<&Path>) -> Result<Merged, SilError> {
    let first = dirs
        .first()
        .ok_or_else(|| SilError::Merge("no shard folder given".into()))?;
    let mut shards: Vec<(ShardManifest, PathBuf)> = Vec::with_capacity(dirs.len());
    for d in dirs {
        let m = read_manifest(d)?;
        if !m.complete {
            return Err(SilError::Merge(format!(
                "{} (shard {}) is incomplete: run it again to finish it",
                d.display(),
                m.shard
            )));
        }
        shards.push((m, d.clone()));
    }
    let base = shards[0].0.clone();
    for (m, d) in &shards[1..] {
        if m.campaign_hash != base.campaign_hash || m.spec != base.spec {
            return Err(SilError::Merge(format!(
                "{} is campaign {} but {} is campaign {}: different configurations",
                d.display(),
                m.campaign_hash,
                first.display(),
                base.campaign_hash
            )));
        }
        if m.shard.n != base.shard.n {
            return Err(SilError::Merge(format!(
                "{} is one of {} shards, {} one of {}",
                d.display(),
                m.shard.n,
                first.display(),
                base.shard.n
            )));
        }
        if m.flew != base.flew {
            return Err(SilError::Merge(format!(
                "{} flew {:?}, {} flew {:?}",
                d.display(),
                m.flew,
                first.display(),
                base.flew
            )));
        }
    }
    let n = base.shard.n;
    // n ≤ MAX_SHARDS: every manifest's shard passed Shard::new when it was read.
    let mut by_k: Vec<Option<usize>> = vec![None; n];
    for (i, (m, d)) in shards.iter().enumerate() {
        if let Some(j) = by_k[m.shard.k] {
            return Err(SilError::Merge(format!(
                "shard {} given twice: {} and {} overlap",
                m.shard,
                shards[j].1.display(),
                d.display()
            )));
        }
        by_k[m.shard.k] = Some(i);
    }
    let missing: Vec<String> = (0..n)
        .filter(|&k| by_k[k].is_none())
        .map(|k| format!("{k}/{n}"))
        .collect();
    if !missing.is_empty() {
        return Err(SilError::Merge(format!(
            "missing shard(s) {}",
            missing.join(", ")
        )));
    }
    let wdir = weights_dir.map_or_else(|| PathBuf::from(&base.weights_dir), Path::to_path_buf);
    let cfg: CampaignConfig = base.spec.config(&wdir, false)?;
    let hash = campaign_hash(&cfg);
    if hash != base.campaign_hash {
        return Err(SilError::Merge(format!(
            "the shards are campaign {}, this binary with weights {} builds campaign {hash}: \
             merge with the binary and weights that flew them",
            base.campaign_hash,
            wdir.display()
        )));
    }
    // Shard k's folder, in order (every entry is set: none is missing, checked above).
    let order: Vec<&(ShardManifest, PathBuf)> = by_k
        .iter()
        .map(|i| &shards[i.unwrap_or_default()])
        .collect();
    for (k, (m, d)) in order.iter().enumerate() {
        let want = Shard { k, n }.range(cfg.episodes);
        if m.episodes != want {
            return Err(SilError::Merge(format!(
                "{} holds episodes {:?}, shard {k}/{n} should hold {want:?}",
                d.display(),
                m.episodes
            )));
        }
    }
    let mut methods = Vec::with_capacity(cfg.methods.len());
    for &method in &cfg.methods {
        if !base.flew.iter().any(|f| f == method.name()) {
            methods.push(MethodResult {
                method,
                status: Err(skip_reason(&cfg, method)?),
            });
            continue;
        }
        let key = flight_key(&cfg, method);
        let mut episodes = Vec::with_capacity(cfg.episodes);
        for (m, d) in &order {
            let dir = d.join(EPISODES).join(method.name());
            for i in m.episodes.clone() {
                let seed = cfg.seed.wrapping_add(i as u64);
                let stored = record::read(&dir, seed)?.ok_or_else(|| {
                    SilError::Merge(format!(
                        "{}: episode {i} (seed {seed}) of {} is missing",
                        d.display(),
                        method.name()
                    ))
                })?;
                if stored.key != key {
                    return Err(SilError::Merge(format!(
                        "{}: episode seed {seed} of {} was flown under another configuration",
                        d.display(),
                        method.name()
                    )));
                }
                episodes.push(stored.episode);
            }
        }
        methods.push(MethodResult {
            method,
            status: Ok(MethodRun::of(method, episodes, cfg.sil.env.dt_s)),
        });
    }
    let threads = shards.iter().map(|(m, _)| m.threads).max().unwrap_or(1);
    Ok(Merged {
        result: CampaignResult {
            config: cfg,
            methods,
        },
        threads,
        manifests: order.iter().map(|(m, _)| m.clone()).collect(),
    })
}
