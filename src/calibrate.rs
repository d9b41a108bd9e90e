//! `aeronav calibrate`: trains a learned method's VAE fault detector on nominal rollouts, sets
//! τ = μ + 3.2σ on held-out data, writes the VAE into the weights file and the calibration
//! beside it, then measures the false-alarm rate and the detection latency per fault type.

use std::path::{Path, PathBuf};

use indicatif::{ProgressBar, ProgressStyle};
use sim_harness::sil::calibrate::{calibrate, CalibrateConfig, CalibrateError, CalibrateReport};
use sim_harness::sil::campaign::DEFAULT_WEIGHTS_DIR;
use sim_harness::sil::{Method, SilConfig};
use sim_harness::EnvConfig;

/// Markers of the generated section of the detector page; text outside them is kept.
const BEGIN: &str = "<!-- aeronav calibrate: begin -->";
const END: &str = "<!-- aeronav calibrate: end -->";

/// Options of `aeronav calibrate`.
#[derive(clap::Args, Debug, Clone)]
pub struct CalibrateArgs {
    /// The method whose VAE is calibrated (ta-ppo, ta-ppo-no-vit, ta-ppo-no-lstm,
    /// ta-ppo-no-vit-no-lstm).
    #[arg(long)]
    pub method: String,
    /// Directory of the weight files; `<method>.safetensors` is updated in place and
    /// `<method>.calibration.json` written beside it.
    #[arg(long, default_value = DEFAULT_WEIGHTS_DIR)]
    pub weights: PathBuf,
    /// Nominal rollouts (a third held out for τ).
    #[arg(long, default_value_t = 12)]
    pub episodes: usize,
    /// Seed of the first rollout and of the training draws.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Length of every episode, s of simulated time.
    #[arg(long, default_value_t = 60)]
    pub seconds: u32,
    /// Passes over the training split.
    #[arg(long, default_value_t = 60)]
    pub epochs: usize,
    /// Separate nominal episodes for the false-alarm rate.
    #[arg(long, default_value_t = 4)]
    pub false_alarm_episodes: usize,
    /// Fault episodes per fault type for the detection latency.
    #[arg(long, default_value_t = 2)]
    pub fault_episodes: usize,
    /// Plant sensor preset: train (matches `small` weights) or paper.
    #[arg(long, default_value = "train")]
    pub preset: String,
    /// Page whose generated section receives the results.
    #[arg(long, default_value = "docs/detector.md")]
    pub doc: PathBuf,
    /// Print the results only, write no page.
    #[arg(long)]
    pub no_doc: bool,
}

/// Runs the command.
pub fn run(args: &CalibrateArgs) -> Result<(), CalibrateError> {
    let cfg = config(args)?;
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len}  {elapsed} (eta {eta}) {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let report = calibrate(&cfg, &|p| {
        bar.set_length(p.total as u64);
        bar.set_position(p.done as u64);
        bar.set_message(p.phase);
    })?;
    bar.finish_and_clear();
    let table = render(&report, &cfg.provenance, &cfg);
    print!("{table}");
    if !args.no_doc {
        write_section(&args.doc, &table).map_err(|source| {
            CalibrateError::Calibration(sim_harness::sil::calibration::CalibrationError::Io {
                path: args.doc.display().to_string(),
                source,
            })
        })?;
        println!("results written to {}", args.doc.display());
    }
    Ok(())
}

fn config(args: &CalibrateArgs) -> Result<CalibrateConfig, CalibrateError> {
    let method = Method::parse(&args.method)?;
    let env = match args.preset.as_str() {
        "train" => EnvConfig::train(),
        "paper" => EnvConfig::paper(),
        other => {
            return Err(CalibrateError::InvalidParameter {
                field: "preset",
                reason: format!("`{other}` is not train or paper"),
            })
        }
    };
    let mut sil = SilConfig::evaluation(env);
    sil.env.max_steps = args.seconds.saturating_mul(fsw::icd::GNC_RATE_HZ);
    sil.weights_dir = args.weights.clone();
    let mut cfg = CalibrateConfig::new(method, sil);
    cfg.episodes = args.episodes;
    cfg.seed = args.seed;
    cfg.epochs = args.epochs;
    cfg.false_alarm_episodes = args.false_alarm_episodes;
    cfg.fault_episodes = args.fault_episodes;
    // Onsets in the first half, at least 10 s in (SPEC's U(10, 90) s needs 120 s episodes).
    let s = args.seconds as f32;
    cfg.fault_onset_s = (10.0f32.min(s / 4.0), (s / 2.0).max(10.0f32.min(s / 4.0)));
    cfg.provenance = format!(
        "aeronav calibrate --method {} --weights {} --episodes {} --seed {} --seconds {} --epochs {} --false-alarm-episodes {} --fault-episodes {} --preset {}",
        method.name(),
        args.weights.display(),
        args.episodes,
        args.seed,
        args.seconds,
        args.epochs,
        args.false_alarm_episodes,
        args.fault_episodes,
        args.preset
    );
    Ok(cfg)
}

fn render(r: &CalibrateReport, command: &str, cfg: &CalibrateConfig) -> String {
    let c = &r.calibration;
    let mut s = String::new();
    s += &format!("Command: `{command}`\n\n");
    s += &format!(
        "Calibration of `{}`: {} training and {} held-out z_perct samples; VAE loss (fixed noise) {:.4} → {:.4} over {} epochs; μ {:.4}, σ {:.4}, τ_fault = μ + {}σ = {:.4}; channel τ (LiDAR, RGB-D, IMU, radiation) {:.4}, {:.4}, {:.4}, {:.4}; latch {} of {}, {} clean to clear.\n\n",
        cfg.method.name(),
        r.train_samples,
        c.held_out_samples,
        r.loss_before,
        r.loss_after,
        r.epoch_loss.len(),
        c.mu,
        c.sigma,
        c.k,
        c.tau_fault(),
        c.channel_tau[0],
        c.channel_tau[1],
        c.channel_tau[2],
        c.channel_tau[3],
        c.n,
        c.m,
        c.k_clear,
    );
    s += &format!(
        "False alarms on {} separate nominal episodes: {} of {} cycles latched ({:.2} %), {} episode(s) with a latch.\n\n",
        r.false_alarm_episodes,
        r.false_alarm_latched_cycles,
        r.false_alarm_cycles,
        100.0 * r.false_alarm_rate(),
        r.false_alarm_latched_episodes
    );
    s += "| fault type | faults reached | detected | mean latency s | max latency s |\n";
    s += "|---|---|---|---|---|\n";
    for d in &r.detection {
        let fmt = |v: Option<f32>| v.map_or("—".to_string(), |x| format!("{x:.2}"));
        let max = d.latencies_s.iter().copied().reduce(f32::max);
        s += &format!(
            "| {} | {} | {} | {} | {} |\n",
            d.kind.name(),
            d.faults,
            d.detected,
            fmt(d.mean_latency_s()),
            fmt(max)
        );
    }
    s
}

/// Replaces the generated section of `path` (or appends one), keeping the rest of the page.
fn write_section(path: &Path, body: &str) -> std::io::Result<()> {
    let old = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(e),
    };
    let section = format!("{BEGIN}\n{body}{END}\n");
    let new = match (old.find(BEGIN), old.find(END)) {
        (Some(a), Some(b)) if a < b => {
            let rest = old[b + END.len()..].trim_start_matches('\n');
            let gap = if rest.is_empty() { "" } else { "\n" };
            format!("{}{section}{gap}{rest}", &old[..a])
        }
        _ => format!("{old}{}{section}", if old.is_empty() { "" } else { "\n" }),
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(path, new)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SIL-055: the command rewrites only its section of the detector page, and appends one to
    /// a page without it.
    #[test]
    fn sil_055_doc_section_replaced_text_around_kept() {
        let dir = std::env::temp_dir().join(format!("aeronav-doc-{}", std::process::id()));
        let path = dir.join("detector.md");
        let _ = std::fs::remove_dir_all(&dir);
        write_section(&path, "first\n").unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            format!("{BEGIN}\nfirst\n{END}\n")
        );
        std::fs::write(&path, format!("# head\n\n{BEGIN}\nold\n{END}\n\n## tail\n")).unwrap();
        write_section(&path, "new\n").unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            format!("# head\n\n{BEGIN}\nnew\n{END}\n\n## tail\n")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
