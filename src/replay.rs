//! `aeronav replay`: one SIL episode flown again and written as an MCAP file for Foxglove
//! (the `replay` crate; docs/replay.md).

use std::path::PathBuf;

use sim_harness::sil::campaign::DEFAULT_WEIGHTS_DIR;
use sim_harness::sil::spec::{CampaignSpec, RESULTS_SEED_BASE};

/// Options of `aeronav replay`.
#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    /// The method to fly (as `aeronav sil --methods` names it).
    #[arg(long, default_value = "ta-ppo")]
    pub method: String,
    /// The episode's seed (the results page's episodes are 500000 onwards).
    #[arg(long, default_value_t = RESULTS_SEED_BASE)]
    pub seed: u64,
    /// Restrict the scheduled fault to one kind (default: any of F, as the campaigns draw).
    #[arg(long)]
    pub fault_type: Option<String>,
    /// Sensor suite: `train` (2° LiDAR, 96×80 camera; what the shipped networks were trained
    /// on) or `paper` (SPEC §3's full resolution).
    #[arg(long, alias = "preset", default_value = "train")]
    pub sensors: String,
    /// Folder of the weight files.
    #[arg(long, default_value = DEFAULT_WEIGHTS_DIR)]
    pub weights: PathBuf,
    /// Stop the episode after this many cycles.
    #[arg(long)]
    pub max_steps: Option<u32>,
    /// The MCAP file to write (default: target/replay/<method>-<seed>.mcap).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Flies the episode and writes its replay; prints where it went.
pub fn run(args: &ReplayArgs) -> Result<(), Box<dyn std::error::Error>> {
    let mut spec = CampaignSpec::new(1, args.seed);
    spec.methods = vec![args.method.trim().to_string()];
    spec.fault_kinds = args.fault_type.as_ref().map(|k| vec![k.clone()]);
    spec.preset = args.sensors.clone();
    spec.max_steps = args.max_steps;
    let cfg = spec.config(&args.weights, false)?;
    let method = cfg.methods[0];
    method.check_available(&cfg.weights_dir)?;
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("target/replay").join(format!("{}-{}.mcap", method.name(), args.seed))
    });
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    }
    eprintln!("flying {} on seed {} ...", method.name(), args.seed);
    let r = replay::record(method, &cfg.effective_sil(), args.seed, &out)?;
    println!(
        "{}: {} cycles, {}, {} messages, {:.1} MB -> {}",
        method.name(),
        r.episode.rows.len(),
        r.episode.outcome.name(),
        r.messages,
        r.bytes as f64 / 1e6,
        out.display()
    );
    Ok(())
}
