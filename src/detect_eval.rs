//! `aeronav detect-eval`: the detection benchmark. Fault flights (every fault type, onsets over
//! the whole flight) and fault-free flights of each method on seeds that no calibration,
//! selection or results page uses; per fault type the detection rate, latency, attribution and
//! early latches, and the false latches of the fault-free flights, printed and written to the
//! detector page. Episodes are stored under `--work` as they land, so a stopped run resumes.

use std::path::PathBuf;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use report::detection::{markdown, MethodDetection};
use sim_harness::config::FaultConfig;
use sim_harness::sil::campaign::{run_campaign_part, CampaignConfig, DEFAULT_WEIGHTS_DIR};
use sim_harness::sil::spec::{CampaignSpec, DETECTION_SEED_BASE};
use sim_harness::sil::{Method, SilError};
use stack::calibration::DetectorCalibration;

/// Markers of this command's section of the detector page.
const BEGIN: &str = "<!-- aeronav detect-eval: begin -->";
const END: &str = "<!-- aeronav detect-eval: end -->";
/// Seed offset of the fault-free flights from `--seed`.
pub const NOMINAL_SEED_OFFSET: u64 = 100_000;

/// Options of `aeronav detect-eval`.
#[derive(clap::Args, Debug, Clone)]
pub struct DetectEvalArgs {
    /// Methods with a fault module, comma-separated.
    #[arg(long, default_value = "ta-ppo,ta-ppo-fused")]
    pub methods: String,
    /// Fault flights per method (fault types drawn uniformly, onsets U(10, 90) s).
    #[arg(long, default_value_t = 200)]
    pub fault_episodes: usize,
    /// Fault-free flights per method.
    #[arg(long, default_value_t = 50)]
    pub nominal_episodes: usize,
    /// Seed of the first fault flight; the fault-free flights start 100 000 later.
    #[arg(long, default_value_t = DETECTION_SEED_BASE)]
    pub seed: u64,
    /// Directory of the weight and calibration files.
    #[arg(long, default_value = DEFAULT_WEIGHTS_DIR)]
    pub weights: PathBuf,
    /// Sensor suite: `train` (2° LiDAR, 96×80 camera; what the shipped `small` networks were
    /// trained on) or `paper` (SPEC §3's full resolution). `--preset` is read as this flag.
    #[arg(long, alias = "preset", default_value = "train")]
    pub sensors: String,
    /// Where flown episodes are kept (resume).
    #[arg(long, default_value = "target/detect-eval")]
    pub work: PathBuf,
    /// Page whose generated section receives the tables.
    #[arg(long, default_value = "docs/detector.md")]
    pub doc: PathBuf,
    /// Print only, write no page.
    #[arg(long)]
    pub no_doc: bool,
}

fn campaign(
    args: &DetectEvalArgs,
    episodes: usize,
    seed: u64,
    faults: bool,
) -> Result<CampaignConfig, SilError> {
    let mut spec = CampaignSpec::new(episodes, seed);
    spec.methods = args
        .methods
        .split(',')
        .map(|m| m.trim().to_string())
        .collect();
    spec.preset = args.sensors.clone();
    spec.record_figures = false;
    let mut cfg = spec.config(&args.weights, true)?;
    if !faults {
        cfg.sil.env.faults = FaultConfig::none();
    }
    Ok(cfg)
}

/// Runs the benchmark.
pub fn run(args: &DetectEvalArgs) -> Result<(), SilError> {
    let faults = campaign(args, args.fault_episodes, args.seed, true)?;
    let nominal = campaign(
        args,
        args.nominal_episodes,
        args.seed + NOMINAL_SEED_OFFSET,
        false,
    )?;
    for &m in &faults.methods {
        if !m.has_fault_module() {
            return Err(SilError::InvalidParameter {
                field: "methods",
                reason: format!("`{}` has no fault module to benchmark", m.name()),
            });
        }
        m.check_available(&args.weights)?;
    }
    let n = faults.methods.len() * (args.fault_episodes + args.nominal_episodes);
    let bar = ProgressBar::new(n as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} episodes  {elapsed} (eta {eta}) {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    let tick = |m: Method| {
        bar.set_message(m.name());
        bar.inc(1);
    };
    let fr = run_campaign_part(
        &faults,
        0..faults.episodes,
        Some(&args.work.join("faults")),
        &tick,
    )?;
    let nr = run_campaign_part(
        &nominal,
        0..nominal.episodes,
        Some(&args.work.join("nominal")),
        &tick,
    )?;
    bar.finish_and_clear();
    let dt = faults.sil.env.dt_s;
    let mut results = Vec::new();
    for (f, n) in fr.methods.iter().zip(&nr.methods) {
        let (Ok(fr), Ok(nr)) = (&f.status, &n.status) else {
            let why = f.status.as_ref().err().or(n.status.as_ref().err());
            return Err(SilError::InvalidParameter {
                field: "methods",
                reason: format!(
                    "`{}` did not fly: {}",
                    f.method.name(),
                    why.map_or(String::new(), |e| e.to_string())
                ),
            });
        };
        let latch = latch_of(f.method, &faults)?;
        results.push(MethodDetection::of(
            f.method,
            &latch,
            &fr.episodes,
            &nr.episodes,
            dt,
        ));
    }
    let command = format!(
        "aeronav detect-eval --methods {} --fault-episodes {} --nominal-episodes {} --seed {} --sensors {}",
        args.methods, args.fault_episodes, args.nominal_episodes, args.seed, args.sensors
    );
    let body = format!(
        "Command: `{command}` ({} fault and {} fault-free flights per method, seeds {}–{} and {}–{}; build {}; {:.0} s on this machine).\n\n{}",
        args.fault_episodes,
        args.nominal_episodes,
        args.seed,
        args.seed + args.fault_episodes as u64 - 1,
        args.seed + NOMINAL_SEED_OFFSET,
        args.seed + NOMINAL_SEED_OFFSET + args.nominal_episodes as u64 - 1,
        env!("AERONAV_BUILD_COMMIT"),
        started.elapsed().as_secs_f64(),
        markdown(&results)
    );
    print!("{body}");
    if !args.no_doc {
        crate::calibrate::write_section_between(&args.doc, &body, BEGIN, END).map_err(|e| {
            SilError::InvalidParameter {
                field: "doc",
                reason: format!("cannot write {}: {e}", args.doc.display()),
            }
        })?;
        println!("results written to {}", args.doc.display());
    }
    Ok(())
}

/// The latch `method` flies with: its calibration's, or the core's default for a method without
/// a calibration file (the frame-health monitor).
fn latch_of(method: Method, cfg: &CampaignConfig) -> Result<fsw::latch::LatchConfig, SilError> {
    if !method.needs_weights() {
        return Ok(cfg.sil.stack.core.latch);
    }
    let path = method.calibration_path(&cfg.weights_dir);
    DetectorCalibration::load(&path)
        .and_then(|c| c.latch_config(&path))
        .map_err(|e| SilError::InvalidParameter {
            field: "calibration",
            reason: e.to_string(),
        })
}
