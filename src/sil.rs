//! `aeronav sil`: the main job. A short SIL campaign with embedded defaults, a progress bar, a
//! Table-I-style summary on the terminal and a report folder (markdown, CSV, PNG figures).

use std::path::PathBuf;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use sim_harness::faults::FaultKind;
use sim_harness::sil::campaign::DEFAULT_WEIGHTS_DIR;
use sim_harness::sil::{report, run_campaign, CampaignConfig, Method, SilConfig, SilError};
use sim_harness::EnvConfig;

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
}

fn parse_kind(s: &str) -> Result<FaultKind, SilError> {
    FaultKind::ALL
        .iter()
        .copied()
        .find(|k| k.name() == s)
        .ok_or_else(|| SilError::InvalidParameter {
            field: "fault-type",
            reason: format!("`{s}` is not one of blackout, bias, noise, multi"),
        })
}

/// Builds the campaign configuration from the options.
pub fn config(args: &SilArgs) -> Result<CampaignConfig, SilError> {
    let env = match args.preset.as_str() {
        "train" => EnvConfig::train(),
        "paper" => EnvConfig::paper(),
        other => {
            return Err(SilError::InvalidParameter {
                field: "preset",
                reason: format!("`{other}` is not train or paper"),
            })
        }
    };
    let methods = match &args.methods {
        None => Method::ALL.to_vec(),
        Some(names) => names
            .iter()
            .map(|n| Method::parse(n.trim()))
            .collect::<Result<Vec<_>, _>>()?,
    };
    let mut sil = SilConfig::evaluation(env);
    sil.record_figures = true;
    Ok(CampaignConfig {
        methods,
        episodes: args.episodes,
        seed: args.seed,
        fault_kinds: args
            .fault_type
            .as_deref()
            .map(|k| parse_kind(k).map(|k| vec![k]))
            .transpose()?,
        sil,
        weights_dir: args.weights.clone(),
        parallel: !args.sequential,
    })
}

/// Runs the main job; returns the text to print.
pub fn run(args: &SilArgs) -> Result<(), SilError> {
    let cfg = config(args)?;
    cfg.validate()?;
    let flyable = cfg
        .methods
        .iter()
        .filter(|m| m.check_available(&cfg.weights_dir).is_ok())
        .count();
    let bar = ProgressBar::new((flyable * cfg.episodes) as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} episodes  {elapsed} (eta {eta}) {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    let result = run_campaign(&cfg, &|m: Method| {
        bar.set_message(m.name());
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    let threads = if cfg.parallel {
        rayon::current_num_threads().min(cfg.episodes)
    } else {
        1
    };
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
