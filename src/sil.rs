//! `aeronav sil`: the main job. A short SIL campaign with embedded defaults, a progress bar, a
//! Table-I-style summary on the terminal and a report folder (markdown, CSV, PNG figures).

use std::path::PathBuf;
use std::time::Instant;

use ::report::budget as report_budget;
use indicatif::{ProgressBar, ProgressStyle};
use report::campaign as report;
use sim_harness::sil::campaign::run_campaign_part;
use sim_harness::sil::campaign::DEFAULT_WEIGHTS_DIR;
use sim_harness::sil::shard::Shard;
use sim_harness::sil::spec::CampaignSpec;
use sim_harness::sil::{CampaignConfig, Method, SilError};

/// Options of `aeronav sil`.
#[derive(clap::Args, Debug, Clone)]
pub struct SilArgs {
    /// Episodes per method.
    #[arg(long, default_value_t = 4)]
    pub episodes: usize,
    /// Comma-separated methods (default: all; those without weights are skipped and say why):
    /// mpc, mpc-fdir (the MPC with the frame-health fault detection, isolation and recovery),
    /// ppo-cnn, sac-cnn, ta-ppo, ta-ppo-fused (ta-ppo's policy with the frame-monitor detector),
    /// and the ablations ta-ppo-no-vit, ta-ppo-no-lstm, ta-ppo-no-vit-no-lstm and ta-ppo-no-fdrm
    /// (no Fault Detection & Recovery Module: no detector, no failsafe switch).
    #[arg(long, value_delimiter = ',')]
    pub methods: Option<Vec<String>>,
    /// Seed of the first episode (episode i uses seed + i, the same for every method).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Restrict the scheduled fault to one kind: blackout, bias, noise, multi.
    #[arg(long)]
    pub fault_type: Option<String>,
    /// Sensor suite: `train` (2° LiDAR, 96×80 camera; what the shipped `small` networks were
    /// trained on) or `paper` (SPEC §3's full resolution). `--preset` is read as this flag.
    #[arg(long, alias = "preset", default_value = "train")]
    pub sensors: String,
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
    /// Episode length in decisions instead of the sensor suite's 2400 (120 s), for quick runs.
    #[arg(long)]
    pub max_steps: Option<u32>,
    /// π_safe's law in SafeHold: station-keeping (the paper's: zero thrust, hold attitude; the
    /// default) or velocity-nulling (also brakes the translation).
    #[arg(long)]
    pub safe_law: Option<String>,
    /// Fly the ViT agents (ta-ppo and the ablations with a ViT) on the fixed-memory runtime: its
    /// buffers sized at init, no heap allocation per decision, within 1e-5 of the default candle
    /// runtime but not its bits (docs/latency.md). The CNN agents and SAC fly candle either way.
    #[arg(long)]
    pub fixed_memory: bool,
    /// With the ViT agents on the fixed-memory runtime (implies --fixed-memory), hold the
    /// encoder's dense weights in int8, the activations quantized per row and the products summed
    /// in i32 (the paper's INT8 row; its speed and error against f32 in docs/latency.md).
    #[arg(long)]
    pub int8: bool,
    /// Fly in real time: one episode at a time, each 50 ms frame in 50 ms of wall time, the
    /// flight core timing its rate groups (perception, GNC, housekeeping) by the wall clock
    /// against their budgets; a perception run past its budget is an inference overrun that the
    /// mode table handles (SafeHold). Ends with the latency budget report (budget.md, budget.png).
    /// An episode takes its flight time (120 s at full length: see --max-steps).
    #[arg(long)]
    pub realtime: bool,
    /// The per-cycle telemetry's format: `parquet` (typed, compressed columns:
    /// telemetry.parquet) or `csv` (the same columns as text: telemetry.csv).
    #[arg(long, default_value = "parquet")]
    pub telemetry: String,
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
    /// The per-cycle telemetry's format: `parquet` or `csv` (as `aeronav sil --telemetry`).
    #[arg(long, default_value = "parquet")]
    pub telemetry: String,
}

/// Merges shard folders into the report the unsharded campaign writes.
pub fn merge(args: &MergeArgs) -> Result<(), SilError> {
    let format = report::TelemetryFormat::parse(&args.telemetry)?;
    let merged = sim_harness::sil::shard::merge(&args.shards, args.weights.as_deref())?;
    print!("{}", report::terminal_table(&merged.result));
    let files = report::write_report(&merged.result, &args.out, merged.threads, format)?;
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
    spec.preset = args.sensors.clone();
    spec.max_steps = args.max_steps;
    spec.safe_law = args.safe_law.clone();
    spec.fixed_memory_inference = args.fixed_memory || args.int8;
    spec.int8_inference = args.int8;
    spec.realtime = args.realtime;
    spec
}

/// Whether episodes fly in parallel (never in real time: each needs a quiet machine).
fn parallel(args: &SilArgs) -> bool {
    !(args.sequential || args.realtime)
}

/// Builds the campaign configuration from the options: a method named twice, or seeds that
/// would wrap past 2⁶⁴ − 1, are refused before anything flies (SIL-084).
pub fn config(args: &SilArgs) -> Result<CampaignConfig, SilError> {
    let cfg = spec(args).config(&args.weights, parallel(args))?;
    check_campaign(&cfg)?;
    Ok(cfg)
}

/// A campaign the CLI flies: no method twice, no seed past 2⁶⁴ − 1.
pub fn check_campaign(cfg: &CampaignConfig) -> Result<(), SilError> {
    for (i, m) in cfg.methods.iter().enumerate() {
        if cfg.methods[..i].contains(m) {
            return Err(SilError::InvalidParameter {
                field: "methods",
                reason: format!("`{}` is named twice", m.name()),
            });
        }
    }
    if cfg.seed.checked_add(cfg.episodes as u64 - 1).is_none() {
        return Err(SilError::InvalidParameter {
            field: "seed",
            reason: format!(
                "seeds {}.. for {} episodes would pass 2^64 - 1 and wrap",
                cfg.seed, cfg.episodes
            ),
        });
    }
    Ok(())
}

/// Creates `dir` and proves it writable before a campaign flies, so results are never lost to an
/// unwritable report folder at the end (SIL-085).
pub fn check_writable(dir: &std::path::Path) -> Result<(), SilError> {
    let fail = |e: std::io::Error| SilError::InvalidParameter {
        field: "out",
        reason: format!("cannot write the report folder {}: {e}", dir.display()),
    };
    std::fs::create_dir_all(dir).map_err(fail)?;
    let probe = dir.join(".aeronav-write-probe");
    std::fs::write(&probe, b"").map_err(fail)?;
    std::fs::remove_file(&probe).map_err(fail)
}

/// An error when no requested method flew, naming why each was skipped (SIL-083): a campaign
/// that flew nothing must not look like a result.
pub fn check_something_flew(result: &sim_harness::sil::CampaignResult) -> Result<(), SilError> {
    if result.methods.iter().any(|m| m.status.is_ok()) {
        return Ok(());
    }
    let why: Vec<String> = result
        .methods
        .iter()
        .filter_map(|m| {
            m.status
                .as_ref()
                .err()
                .map(|e| format!("{}: {e}", m.method.name()))
        })
        .collect();
    Err(SilError::InvalidParameter {
        field: "methods",
        reason: format!("no requested method flew ({})", why.join("; ")),
    })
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
    if args.realtime {
        return Err(SilError::InvalidParameter {
            field: "realtime",
            reason: "a real-time run is not sharded: its figure is each episode's timing, which \
                     the shard records do not keep"
                .into(),
        });
    }
    let cfg = config(args)?;
    check_writable(&args.out)?;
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
        parallel(args),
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
/// The folder under `--out` where a plain `aeronav sil` keeps its finished episodes.
pub const EPISODE_STORE: &str = "episodes";

pub fn run(args: &SilArgs) -> Result<(), SilError> {
    if let Some(s) = &args.shard {
        return run_shard(args, Shard::parse(s)?);
    }
    let cfg = config(args)?;
    // Before anything flies: a misspelt format is no reason to lose a campaign.
    let format = report::TelemetryFormat::parse(&args.telemetry)?;
    check_writable(&args.out)?;
    let flyable = cfg
        .methods
        .iter()
        .filter(|m| m.check_available(&cfg.weights_dir).is_ok())
        .count();
    let bar = bar((flyable * cfg.episodes) as u64);
    let started = Instant::now();
    // Every finished episode lands in the report folder's store as it finishes, so a run that
    // is killed (Ctrl-C) and started again with the same command flies only what is missing
    // (the flight key keeps episodes of another configuration or build from being reused).
    let store = args.out.join(EPISODE_STORE);
    // A real-time episode's figure is its timing, which a stored episode does not keep.
    let store = (!args.realtime).then_some(store.as_path());
    let result = run_campaign_part(&cfg, 0..cfg.episodes, store, &|m: Method| {
        bar.set_message(m.name());
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    check_something_flew(&result)?;
    let reused = result.reused();
    if let (true, Some(store)) = (reused > 0, store) {
        println!(
            "{reused} episode(s) read back from {} (an earlier run of this campaign)",
            store.display()
        );
    }
    let threads = threads(&cfg, cfg.episodes);
    print!("{}", report::terminal_table(&result));
    if let Some(table) = report_budget::markdown(&result) {
        println!("\nLatency budget (wall clock):\n{table}");
    }
    let files = report::write_report(&result, &args.out, threads, format)?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        sil: SilArgs,
    }

    fn args(extra: &[&str]) -> SilArgs {
        let mut v = vec!["aeronav"];
        v.extend_from_slice(extra);
        Cli::parse_from(v).sil
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("aeronav-cli-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// SIL-083: a campaign in which no requested method flies (here: no weights in the folder)
    /// is an error that names why each was skipped, not an empty report and exit 0.
    #[test]
    fn sil_083_a_campaign_that_flew_nothing_is_an_error() {
        let empty = tmp("noweights");
        std::fs::create_dir_all(&empty).unwrap();
        let out = tmp("out83");
        let quick = |methods: &str| {
            args(&[
                "--methods",
                methods,
                "--episodes",
                "1",
                "--max-steps",
                "4",
                "--weights",
                empty.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ])
        };
        let e = run(&quick("ta-ppo,ppo-cnn")).expect_err("nothing flew");
        let text = e.to_string();
        assert!(text.contains("no requested method flew"), "{text}");
        assert!(
            text.contains("ta-ppo") && text.contains("ppo-cnn"),
            "{text}"
        );
        // A campaign in which one method flies is a result.
        run(&quick("mpc,ta-ppo")).expect("mpc flies, ta-ppo is skipped");
        let _ = std::fs::remove_dir_all(&empty);
        let _ = std::fs::remove_dir_all(&out);
    }

    /// SIL-088: a plain campaign keeps each finished episode in `<out>/episodes` as it lands, so
    /// the same command after an interruption flies only the missing episodes: here the first
    /// episode's record is read back (not rewritten) and the deleted second one is flown again.
    #[test]
    fn sil_088_an_interrupted_plain_campaign_resumes() {
        let out = tmp("out88");
        let a = args(&[
            "--methods",
            "mpc",
            "--episodes",
            "2",
            "--seed",
            "88",
            "--max-steps",
            "4",
            "--out",
            out.to_str().unwrap(),
        ]);
        run(&a).expect("flies");
        let store = out.join(EPISODE_STORE).join("mpc");
        let (_, first) = sim_harness::sil::record::paths(&store, 88);
        let (second_csv, second) = sim_harness::sil::record::paths(&store, 89);
        let stamp = std::fs::metadata(&first).unwrap().modified().unwrap();
        // As if the run had been killed before the second episode landed.
        std::fs::remove_file(&second).unwrap();
        std::fs::remove_file(&second_csv).unwrap();
        run(&a).expect("resumes");
        assert_eq!(
            std::fs::metadata(&first).unwrap().modified().unwrap(),
            stamp,
            "the stored episode was read back, not flown again"
        );
        assert!(second.is_file(), "the missing episode was flown");
        let _ = std::fs::remove_dir_all(&out);
    }

    /// SIL-084: a method named twice and seeds that would wrap past 2⁶⁴ − 1 are refused before
    /// anything flies.
    #[test]
    fn sil_084_duplicate_methods_and_wrapping_seeds_are_refused() {
        let e = config(&args(&["--methods", "mpc,mpc-fdir,mpc"])).expect_err("duplicate");
        assert!(e.to_string().contains("`mpc` is named twice"), "{e}");
        let max = u64::MAX.to_string();
        let e = config(&args(&["--seed", &max, "--episodes", "2"])).expect_err("wraps");
        assert!(e.to_string().contains("wrap"), "{e}");
        assert!(config(&args(&["--seed", &max, "--episodes", "1"])).is_ok());
    }

    /// SIL-085: an unwritable report folder is found before the campaign flies.
    #[test]
    fn sil_085_an_unwritable_report_folder_is_refused_before_flight() {
        let file = tmp("plainfile");
        std::fs::write(&file, b"not a folder").unwrap();
        let out = file.join("report");
        let started = Instant::now();
        let e = run(&args(&[
            "--methods",
            "mpc",
            "--episodes",
            "50",
            "--out",
            out.to_str().unwrap(),
        ]))
        .expect_err("cannot write under a file");
        assert!(
            e.to_string().contains("cannot write the report folder"),
            "{e}"
        );
        // Refused at once: 50 full episodes would take minutes.
        assert!(started.elapsed().as_secs() < 10);
        let _ = std::fs::remove_file(&file);
    }
}
