//! `aeronav calibrate --method ta-ppo-fused`: the fused detector's per-channel τ from nominal
//! flights, its ROC as a CSV and a PNG beside the calibration, and the table on the detector
//! page.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use ::train::calibrate::{CalibrateConfig, CalibrateError};
use ::train::monitor_cal::{calibrate_monitors, ChannelRoc, MonitorReport, TauRule};
use indicatif::{ProgressBar, ProgressStyle};
use stack::calibration::{write_atomic, CalibrationError};

/// Markers of this command's section of the detector page.
pub const BEGIN: &str = "<!-- aeronav calibrate ta-ppo-fused: begin -->";
/// End marker.
pub const END: &str = "<!-- aeronav calibrate ta-ppo-fused: end -->";

/// A file of the calibration commands' own (pages, ROC files, run folder copies) that could not
/// be written.
pub(crate) fn io_err(path: &Path) -> impl Fn(std::io::Error) -> CalibrateError + '_ {
    move |source| {
        CalibrateError::Calibration(CalibrationError::Io {
            path: path.display().to_string(),
            source,
        })
    }
}

/// Runs the fused calibration and writes its ROC files; returns the page section.
pub fn run(cfg: &CalibrateConfig, rule: TauRule) -> Result<(String, Vec<PathBuf>), CalibrateError> {
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len}  {elapsed} (eta {eta}) {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let report = calibrate_monitors(cfg, rule, &|p| {
        bar.set_length(p.total as u64);
        bar.set_position(p.done as u64);
        bar.set_message(p.phase);
    })?;
    bar.finish_and_clear();
    let stem = report.calibration_path.with_extension("");
    let csv = stem.with_extension("roc.csv");
    write_atomic(&csv, roc_csv(&report.roc).as_bytes()).map_err(io_err(&csv))?;
    let png = stem.with_extension("roc.png");
    let curves: Vec<_> = report
        .roc
        .iter()
        .map(|r| report::plots::RocCurve {
            name: r.channel.name(),
            points: r
                .points
                .iter()
                .map(|p| (p.false_alarm, p.detection))
                .collect(),
            chosen: (r.chosen.false_alarm, r.chosen.detection),
        })
        .collect();
    report::plots::roc(
        &curves,
        &format!(
            "{}: per-cycle ROC of the frame monitors (dot: calibrated tau)",
            cfg.method.name()
        ),
        &png,
    )
    .map_err(CalibrateError::Sil)?;
    Ok((
        render(&report, cfg),
        vec![report.calibration_path.clone(), csv, png],
    ))
}

/// `channel,tau,false_alarm_rate,detection_rate`, every sweep point of every channel.
pub fn roc_csv(roc: &[ChannelRoc]) -> String {
    let mut s = String::from("channel,tau,false_alarm_rate,detection_rate\n");
    for r in roc {
        for p in &r.points {
            let _ = writeln!(
                s,
                "{},{},{},{}",
                r.channel.name(),
                p.tau,
                p.false_alarm,
                p.detection
            );
        }
    }
    s
}

fn render(r: &MonitorReport, cfg: &CalibrateConfig) -> String {
    let c = &r.calibration;
    let mut s = format!("Command: `{}`\n\n", cfg.provenance);
    let _ = writeln!(
        s,
        "Calibration of `{}`: {} held-out nominal cycles from {} π_θ and {} MPC flights ({:.0} % of each held out), {} fault flights for the ROC; τ per channel by the `{}` rule (the paper's μ + {}σ beside it); the latch decides on LiDAR, RGB-D and IMU ({} of {} cycles, {} clean to clear); the VAE's τ_fault {:.4} is TA-PPO's and decides nothing.\n",
        cfg.method.name(),
        c.held_out_samples,
        r.nominal_flights.0,
        r.nominal_flights.1,
        100.0 * cfg.held_out_fraction,
        r.fault_flights,
        r.rule.name(),
        cfg.k,
        c.n,
        c.m,
        c.k_clear,
        c.tau_fault(),
    );
    s += "| channel | monitor score | μ + kσ | its false alarms / detection (cycles) | τ chosen | its false alarms / detection | largest held-out nominal score |\n";
    s += "|---|---|---:|---:|---:|---:|---:|\n";
    let units = [
        "median abs. second difference of a ray's range over 3 sweeps, m",
        "clipped mean abs. luminance second difference",
        "gyro–reference-vector residual slope, σ",
        "dose excursion, 5 % units",
    ];
    for (roc, unit) in r.roc.iter().zip(units) {
        let pct = |x: f64| format!("{:.2} %", 100.0 * x);
        let _ = writeln!(
            s,
            "| {} | {} | {:.4} | {} / {} | {:.4} | {} / {} | {:.4} |",
            roc.channel.name(),
            unit,
            roc.paper.tau,
            pct(roc.paper.false_alarm),
            pct(roc.paper.detection),
            roc.chosen.tau,
            pct(roc.chosen.false_alarm),
            pct(roc.chosen.detection),
            roc.zero_false_alarm.tau,
        );
    }
    s
}
