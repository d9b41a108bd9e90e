//! The report folder: a Table-I-style markdown table, CSVs (summary, per episode, telemetry of
//! every cycle) and the two figures.

use std::fmt::Write as _;
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::telemetry_parquet::ParquetTelemetry;
use sim_harness::sil::campaign::CampaignResult;
use sim_harness::sil::error::SilError;
use sim_harness::sil::metrics::{MethodSummary, Recovery};
use sim_harness::sil::telemetry::csv_header;

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.digits$}"))
}

/// The summary as a markdown table (one row per method that flew, skipped methods listed below).
pub fn markdown(result: &CampaignResult, threads: usize) -> String {
    let mut s = String::new();
    let c = &result.config;
    let _ = writeln!(
        s,
        "# SIL campaign\n\n{} episodes per method, seeds {}..{}, faults: {}.\n",
        c.episodes,
        c.seed,
        c.seed.wrapping_add(c.episodes as u64 - 1),
        c.fault_kinds.as_ref().map_or_else(
            || "all of F".to_string(),
            |k| k.iter().map(|k| k.name()).collect::<Vec<_>>().join(", ")
        )
    );
    s.push_str("| method | success % | recovery s (restricted mean / median) | unrecovered | collided before recovery | detection s (detected/faults) | back to Nominal s | collisions ≤ 2 s after fault | mean reward | latency p50 / p99 ms |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    let mut skipped = Vec::new();
    for m in &result.methods {
        match &m.status {
            Ok(run) => {
                let r: &MethodSummary = &run.summary;
                let det = if m.method.has_fault_module() {
                    format!(
                        "{} ({}/{})",
                        opt(r.mean_detection_s, 2),
                        r.detected,
                        r.faults_reached
                    )
                } else {
                    "no fault module".into()
                };
                let _ = writeln!(
                    s,
                    "| {} | {:.1} | {} / {} | {} | {} | {} | {} | {} | {:.1} | {:.2} / {:.2} |",
                    m.method.name(),
                    r.success_pct(),
                    opt(r.mean_recovery_s, 2),
                    opt(r.median_recovery_s, 2),
                    r.unrecovered,
                    r.collided_before_recovery,
                    det,
                    opt(r.mean_back_to_nominal_s, 2),
                    r.collisions_after_fault,
                    r.mean_reward,
                    r.latency_p50_ms,
                    r.latency_p99_ms
                );
            }
            Err(e) => skipped.push(format!("- `{}` skipped: {e}", m.method.name())),
        }
    }
    let _ = writeln!(
        s,
        "\nDecision latency: wall clock of one decision (sensor frame in → command out: navigation \
         filter, fault module, perception, π_safe, MPC, flight core), each decision on one thread, \
         {threads} episode(s) running at once on this CPU. Recovery and detection as SPEC §4 defines them \
         (docs/sil.md \"Recovery time\": the mean recovery is restricted, an unrecovered fault counted to its \
         episode's end)."
    );
    if !skipped.is_empty() {
        s.push('\n');
        for l in skipped {
            let _ = writeln!(s, "{l}");
        }
    }
    s
}

/// A fixed-width table for the terminal.
pub fn terminal_table(result: &CampaignResult) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<22} {:>8} {:>10} {:>7} {:>9} {:>11} {:>9} {:>10} {:>15}",
        "method",
        "success%",
        "recovery_s",
        "unrec",
        "coll_pre",
        "detect_s",
        "coll<=2s",
        "reward",
        "lat p50/p99 ms"
    );
    for m in &result.methods {
        match &m.status {
            Ok(run) => {
                let r = &run.summary;
                let _ = writeln!(
                    s,
                    "{:<22} {:>8.1} {:>10} {:>7} {:>9} {:>11} {:>9} {:>10.1} {:>7.2}/{:<7.2}",
                    m.method.name(),
                    r.success_pct(),
                    opt(r.mean_recovery_s, 2),
                    r.unrecovered,
                    r.collided_before_recovery,
                    if m.method.has_fault_module() {
                        opt(r.mean_detection_s, 2)
                    } else {
                        "-".into()
                    },
                    r.collisions_after_fault,
                    r.mean_reward,
                    r.latency_p50_ms,
                    r.latency_p99_ms
                );
            }
            Err(e) => {
                let _ = writeln!(s, "{:<22} skipped: {e}", m.method.name());
            }
        }
    }
    s
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> SilError + '_ {
    move |source| SilError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn write_file(path: &Path, body: &str) -> Result<(), SilError> {
    fs::write(path, body).map_err(io_err(path))
}

/// Summary CSV: one row per method that flew.
pub fn summary_csv(result: &CampaignResult) -> String {
    let mut s = String::from("method,episodes,successes,success_pct,faults_reached,recovered,mean_recovery_s,unrecovered,collided_before_recovery,detected,mean_detection_s,mean_back_to_nominal_s,collisions_after_fault,mean_reward,latency_p50_ms,latency_p99_ms,decisions\n");
    let o = |v: Option<f64>| v.map_or(String::new(), |x| x.to_string());
    for m in &result.methods {
        if let Ok(run) = &m.status {
            let r = &run.summary;
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                m.method.name(),
                r.episodes,
                r.successes,
                r.success_pct(),
                r.faults_reached,
                r.recovered,
                o(r.mean_recovery_s),
                r.unrecovered,
                r.collided_before_recovery,
                r.detected,
                o(r.mean_detection_s),
                o(r.mean_back_to_nominal_s),
                r.collisions_after_fault,
                r.mean_reward,
                r.latency_p50_ms,
                r.latency_p99_ms,
                r.decisions
            );
        }
    }
    s
}

/// Per-episode CSV.
pub fn episodes_csv(result: &CampaignResult) -> String {
    let mut s = String::from("method,seed,outcome,fault,onset_s,recovery,recovery_s,detection_s,back_to_nominal_s,collision_after_fault,reward,cycles,cycles_nominal,cycles_safehold,cycles_mpcfallback,onset_distance_m,final_approach_s\n");
    for m in &result.methods {
        let Ok(run) = &m.status else { continue };
        for e in &run.metrics {
            // recovery_s is the restricted time: an unrecovered fault counts to the episode's end.
            let rec = match e.recovery {
                Some(Recovery::Recovered(_)) => "recovered",
                Some(Recovery::Unrecovered) => "unrecovered",
                Some(Recovery::CollidedFirst) => "collided_first",
                Some(Recovery::FaultNotReached) => "fault_not_reached",
                None => "no_fault",
            };
            let rec_s = e.recovery_s.map_or(String::new(), |t| t.to_string());
            let o = |v: Option<f32>| v.map_or(String::new(), |x| x.to_string());
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                m.method.name(),
                e.seed,
                e.outcome.name(),
                e.fault.unwrap_or(""),
                o(e.onset_s),
                rec,
                rec_s,
                o(e.detection_latency_s),
                o(e.back_to_nominal_s),
                u8::from(e.collision_after_fault),
                e.reward,
                e.cycles,
                e.mode_cycles[1],
                e.mode_cycles[2],
                e.mode_cycles[3],
                o(e.onset_distance_m),
                o(e.final_approach_s)
            );
        }
    }
    s
}

/// Writes the telemetry of every cycle of every episode.
pub fn write_telemetry(result: &CampaignResult, path: &Path) -> Result<(), SilError> {
    let err = io_err(path);
    let mut w = BufWriter::new(File::create(path).map_err(&err)?);
    writeln!(w, "{}", csv_header()).map_err(&err)?;
    for m in &result.methods {
        let Ok(run) = &m.status else { continue };
        for ep in &run.episodes {
            for r in &ep.rows {
                writeln!(w, "{}", r.csv(m.method.name(), ep.seed)).map_err(&err)?;
            }
        }
    }
    w.flush().map_err(&err)
}

/// Writes the telemetry of every cycle of every episode as Parquet: the CSV's columns, typed
/// (`sim_harness::sil::telemetry_parquet`).
pub fn write_telemetry_parquet(result: &CampaignResult, path: &Path) -> Result<(), SilError> {
    sim_harness::sil::record::write_whole(path, |partial| {
        let mut w = ParquetTelemetry::create(partial)?;
        for m in &result.methods {
            let Ok(run) = &m.status else { continue };
            for ep in &run.episodes {
                w.episode(m.method.name(), ep.seed, &ep.rows)?;
            }
        }
        w.finish()
    })
}

/// The per-cycle telemetry's file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TelemetryFormat {
    /// `telemetry.parquet`: typed columns, compressed (about a quarter of the CSV's size).
    #[default]
    Parquet,
    /// `telemetry.csv`: the same columns as text.
    Csv,
}

impl TelemetryFormat {
    /// Reads `parquet` or `csv`.
    pub fn parse(name: &str) -> Result<Self, SilError> {
        match name {
            "parquet" => Ok(TelemetryFormat::Parquet),
            "csv" => Ok(TelemetryFormat::Csv),
            other => Err(SilError::InvalidParameter {
                field: "telemetry",
                reason: format!("`{other}` is not parquet or csv"),
            }),
        }
    }
}

/// Writes the whole report folder, the telemetry in `format`; returns the files written.
pub fn write_report(
    result: &CampaignResult,
    out: &Path,
    threads: usize,
    format: TelemetryFormat,
) -> Result<Vec<PathBuf>, SilError> {
    fs::create_dir_all(out).map_err(io_err(out))?;
    let mut files = Vec::new();
    let md = out.join("summary.md");
    write_file(&md, &markdown(result, threads))?;
    files.push(md);
    let csv = out.join("summary.csv");
    write_file(&csv, &summary_csv(result))?;
    files.push(csv);
    let eps = out.join("episodes.csv");
    write_file(&eps, &episodes_csv(result))?;
    files.push(eps);
    let tel = match format {
        TelemetryFormat::Parquet => {
            let tel = out.join("telemetry.parquet");
            write_telemetry_parquet(result, &tel)?;
            tel
        }
        TelemetryFormat::Csv => {
            let tel = out.join("telemetry.csv");
            write_telemetry(result, &tel)?;
            tel
        }
    };
    files.push(tel);
    files.extend(crate::plots::write_figures(result, out)?);
    files.extend(crate::budget::write(result, out)?);
    Ok(files)
}
