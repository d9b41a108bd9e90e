//! `aeronav sil`: the main job. A short SIL campaign with embedded defaults, a progress bar, a
//! Table-I-style summary on the terminal and a report folder (markdown, CSV, PNG figures).

use std::path::PathBuf;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use report::campaign as report;
use sim_harness::sil::campaign::DEFAULT_WEIGHTS_DIR;
use sim_harness::sil::shard::Shard;
use sim_harness::sil::spec::CampaignSpec;
use sim_harness::sil::{run_campaign, CampaignConfig, Method, SilError};

/// Options of `aeronav sil`.
#[derive(clap::Args, Debug, Clone)]
pub struct SilArgs {
    /// Episodes per method.
    #[arg(long, default_value_t = 4)]
    pub episodes: usize,
    /// Comma-separated methods (default: all; those without weights are skipped and say why).
    #[arg(long, value_delimiter = ',')]
    pub methods: Option<Vec<String>>,
    /// Seed of the first episode (episode i uses seed + i, the same for every method).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Restrict the scheduled fault to one kind: blackout, bias, noise, multi.
    #[arg(long)]
    pub fault_type: Option<String>,
    /// Plant sensor preset: train (fast) or paper (full resolution).
    #[arg(long, default_value = "train")]
    pub preset: String,
    /// Report folder.
    #[arg(long, default_value = "sil-report")]
    pub out: PathBuf,
    /// Directory of the weight files.
    #[arg(long, default_value = DEFAULT_WEIGHTS_DIR)]
    pub weights: PathBuf,
    /// Run episodes one at a time (decision latency then measured on a quiet machine).
    #[arg(long)]
    pub sequential: bool,
    /// Fly only shard k of n (0 <= k < n: a contiguous block of the episode indices) into the
    /// shard folder `--out`; `aeronav merge` builds the report from all n shards.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Episode length in decisions instead of the preset's 2400 (120 s), for quick runs.
    #[arg(long)]
    pub max_steps: Option<u32>,
    /// π_safe's law in SafeHold: station-keeping (the paper's: zero thrust, hold attitude) or
    /// velocity-nulling (also brakes the translation). Default: the SIL's.
    #[arg(long)]
    pub safe_law: Option<String>,
}

/// Options of `aeronav merge`.
#[derive(clap::Args, Debug, Clone)]
pub struct MergeArgs {
    /// The shard folders written by `aeronav sil --shard k/n --out <folder>`, all n of them.
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
    /// Report folder.
    #[arg(long, default_value = "sil-report")]
    pub out: PathBuf,
    /// Weights folder, if not the one the shards flew from.
    #[arg(long)]
    pub weights: Option<PathBuf>,
}

/// Merges shard folders into the report the unsharded campaign writes.
pub fn merge(args: &MergeArgs) -> Result<(), SilError> {
    let merged = sim_harness::sil::shard::merge(&args.shards, args.weights.as_deref())?;
    print!("{}", report::terminal_table(&merged.result));
    let files = report::write_report(&merged.result, &args.out, merged.threads)?;
    println!(
        "\nmerged {} shards of campaign {}; report written to {}:",
        merged.manifests.len(),
        merged
            .manifests
            .first()
            .map_or("", |m| m.campaign_hash.as_str()),
        args.out.display()
    );
    for f in files {
        println!("  {}", f.display());
    }
    Ok(())
}

/// The campaign as stated by the options.
pub fn spec(args: &SilArgs) -> CampaignSpec {
    let mut spec = CampaignSpec::new(args.episodes, args.seed);
    if let Some(m) = &args.methods {
        spec.methods = m.iter().map(|n| n.trim().to_string()).collect();
    }
    spec.fault_kinds = args.fault_type.as_ref().map(|k| vec![k.clone()]);
    spec.preset = args.preset.clone();
    spec.max_steps = args.max_steps;
    spec.safe_law = args.safe_law.clone();
    spec
}

/// Builds the campaign configuration from the options.
pub fn config(args: &SilArgs) -> Result<CampaignConfig, SilError> {
    spec(args).config(&args.weights, !args.sequential)
}

fn bar(len: u64) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} episodes  {elapsed} (eta {eta}) {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

fn threads(cfg: &CampaignConfig, episodes: usize) -> usize {
    if cfg.parallel {
        rayon::current_num_threads().min(episodes.max(1))
    } else {
        1
    }
}

fn run_shard(args: &SilArgs, shard: Shard) -> Result<(), SilError> {
    let cfg = config(args)?;
    let flyable = cfg
        .methods
        .iter()
        .filter(|m| m.check_available(&cfg.weights_dir).is_ok())
        .count();
    let range = shard.range(cfg.episodes);
    let bar = bar((flyable * range.len()) as u64);
    let started = Instant::now();
    let result = sim_harness::sil::shard::run_shard(
        &spec(args),
        &args.weights,
        !args.sequential,
        threads(&cfg, range.len()),
        shard,
        &args.out,
        &|m: Method| {
            bar.set_message(m.name());
            bar.inc(1);
        },
    )?;
    bar.finish_and_clear();
    print!("{}", report::terminal_table(&result));
    println!(
        "\nshard {shard}: episodes {}..{} of {} per method in {:.1} s, written to {}.\n\
         Merge all {} shards with `aeronav merge <shard folders...> --out <report folder>`.",
        range.start,
        range.end,
        cfg.episodes,
        started.elapsed().as_secs_f64(),
        args.out.display(),
        shard.n
    );
    Ok(())
}

/// Runs the main job; returns the text to print.
pub fn run(args: &SilArgs) -> Result<(), SilError> {
    if let Some(s) = &args.shard {
        return run_shard(args, Shard::parse(s)?);
    }
    let cfg = config(args)?;
    let flyable = cfg
        .methods
        .iter()
        .filter(|m| m.check_available(&cfg.weights_dir).is_ok())
        .count();
    let bar = bar((flyable * cfg.episodes) as u64);
    let started = Instant::now();
    let result = run_campaign(&cfg, &|m: Method| {
        bar.set_message(m.name());
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    let threads = threads(&cfg, cfg.episodes);
    print!("{}", report::terminal_table(&result));
    let files = report::write_report(&result, &args.out, threads)?;
    println!(
        "\n{} episodes in {:.1} s; report written to {}:",
        flyable * cfg.episodes,
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    for f in files {
        println!("  {}", f.display());
    }
    Ok(())
}
