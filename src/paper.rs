//! `aeronav paper`: the evaluation of every method and ablation that has weights, on one set of
//! seeds, written up as `docs/results.md` with the paper's figures beside ours.
//!
//! Resumable: every finished episode is kept under `--work` (`<work>/episodes/<method>/<seed>`),
//! and a restart reads those back instead of flying them again.

use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use report::paper::{self, PaperInputs, Provenance};
use sim_harness::sil::campaign::{run_campaign_part, DEFAULT_WEIGHTS_DIR};
use sim_harness::sil::spec::CampaignSpec;
use sim_harness::sil::{Method, SilError};

/// Options of `aeronav paper`.
#[derive(clap::Args, Debug, Clone)]
pub struct PaperArgs {
    /// Evaluation episodes per method (the results page's 100, so a plain `aeronav paper`
    /// remakes the page as it stands; the paper's evaluation is 500).
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Comma-separated methods (default: all; those without weights are listed as such).
    #[arg(long, value_delimiter = ',')]
    pub methods: Option<Vec<String>>,
    /// Seed of the first episode (the results page's fixed base; what ships is chosen on
    /// separate selection seeds).
    #[arg(long, default_value_t = sim_harness::sil::spec::RESULTS_SEED_BASE)]
    pub seed: u64,
    /// Sensor suite: `train` (2° LiDAR, 96×80 camera; what the shipped `small` networks were
    /// trained on) or `paper` (SPEC §3's full resolution). `--preset` is read as this flag.
    #[arg(long, alias = "preset", default_value = "train")]
    pub sensors: String,
    /// Run folder: finished episodes are kept here and skipped on restart.
    #[arg(long, default_value = "target/paper-run")]
    pub work: PathBuf,
    /// The results page.
    #[arg(long, default_value = "docs/results.md")]
    pub out: PathBuf,
    /// Folder of the figures (Fig. 1, Fig. 4; Fig. 3 is read from here).
    #[arg(long, default_value = "docs/figures")]
    pub figures: PathBuf,
    /// Directory of the weight files and their manifests.
    #[arg(long, default_value = DEFAULT_WEIGHTS_DIR)]
    pub weights: PathBuf,
    /// Latency bench page to read the breakdown from.
    #[arg(long, default_value = "docs/latency.md")]
    pub latency: PathBuf,
    /// Reliability page to read the radiation-upset table from.
    #[arg(long, default_value = "docs/reliability.md")]
    pub reliability: PathBuf,
    /// Episode length in decisions instead of 2400 (120 s), for quick runs and tests.
    #[arg(long)]
    pub max_steps: Option<u32>,
    /// π_safe's law in SafeHold: station-keeping (the paper's: zero thrust, hold attitude) or
    /// velocity-nulling (also brakes the translation); station-keeping unless given.
    #[arg(long)]
    pub safe_law: Option<String>,
    /// Also write each learned method's figures into the `evaluation` field of its
    /// `<weights>/<method>.manifest.json` (every other field kept). Off by default, so that a
    /// quick run never overwrites the shipped manifests' figures with a few episodes' worth.
    #[arg(long)]
    pub write_manifests: bool,
}

/// The machine, in words, for a figure's provenance.
pub(crate) fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let load = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|t| t.split_whitespace().next().map(String::from))
        .unwrap_or_else(|| "?".into());
    format!(
        "{cpu}, {cores} cores available, load average {load} at the start (a shared machine), {} rayon threads",
        rayon::current_num_threads()
    )
}

/// Now, in UTC to the minute.
pub(crate) fn utc_now() -> String {
    Command::new("date")
        .args(["-u", "+%Y-%m-%d %H:%M UTC"])
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default()
}

/// Runs the evaluation and writes the results page; returns the files written.
pub fn run(args: &PaperArgs) -> Result<Vec<PathBuf>, SilError> {
    let mut spec = CampaignSpec::new(args.episodes, args.seed);
    if let Some(m) = &args.methods {
        spec.methods = m.iter().map(|n| n.trim().to_string()).collect();
    }
    spec.preset = args.sensors.clone();
    spec.max_steps = args.max_steps;
    spec.safe_law = args.safe_law.clone();
    let cfg = spec.config(&args.weights, true)?;
    let flyable: Vec<Method> = cfg
        .methods
        .iter()
        .copied()
        .filter(|m| m.check_available(&cfg.weights_dir).is_ok())
        .collect();
    let bar = ProgressBar::new((flyable.len() * cfg.episodes) as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} episodes  {elapsed} (eta {eta}) {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let machine = machine();
    // The code that flies is the binary's, not whatever the checkout holds when the run starts
    // (a campaign outlives commits; a worktree's binary can run from another checkout).
    let commit = format!("{} (the binary's build)", env!("AERONAV_BUILD_COMMIT"));
    let started = Instant::now();
    let store = args.work.join("episodes");
    let ticks = AtomicUsize::new(0);
    let result = run_campaign_part(&cfg, 0..cfg.episodes, Some(&store), &|m: Method| {
        ticks.fetch_add(1, Ordering::Relaxed);
        bar.set_message(m.name());
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    let fig4 = match paper::fig4_method(&result) {
        Some(m) => Some(paper::fig4_episode(
            m,
            &cfg.effective_sil(),
            cfg.seed,
            paper::FIG4_ONSETS_S,
        )?),
        None => None,
    };
    let wall_s = started.elapsed().as_secs_f64();
    let reused = result.reused();
    let cmdline: Vec<String> = std::env::args().collect();
    let latency_md = std::fs::read_to_string(&args.latency).ok();
    let reliability_md = std::fs::read_to_string(&args.reliability).ok();
    let inputs = PaperInputs {
        result: &result,
        threads: rayon::current_num_threads().min(cfg.episodes),
        fig4: fig4.as_ref(),
        weights_dir: &args.weights,
        latency_md,
        reliability_md,
        fig3_present: args.figures.join("fig3_convergence.png").is_file(),
        provenance: Provenance {
            machine,
            commit,
            commands: vec![
                format!(
                    "cargo run --release -- {}   # this page, Figs. 1 and 4",
                    cmdline.get(1..).unwrap_or_default().join(" ")
                ),
                "cargo run -p aeronav-models --release --example latency   # the latency table"
                    .into(),
                "cargo run -p aeronav-sim --release --example seu   # the radiation-upset table"
                    .into(),
            ],
            wall_s,
            flown: ticks.load(Ordering::Relaxed) - reused,
            reused,
            date: utc_now(),
        },
    };
    let mut files = paper::write_results(&inputs, &args.out, &args.figures)?;
    if args.write_manifests {
        let invocation = aeronav::config_file::invocation_record();
        files.extend(paper::write_manifest_evaluations(&inputs, &invocation)?);
    }
    println!(
        "{} episodes ({} flown now, {} read back from {}) in {wall_s:.1} s",
        ticks.load(Ordering::Relaxed),
        inputs.provenance.flown,
        reused,
        store.display()
    );
    Ok(files)
}
