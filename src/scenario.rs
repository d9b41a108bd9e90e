//! A scripted fault scenario through the flight core, without a plant: detector scores drawn
//! around the calibration, faults that raise them, an inference overrun, a failed MPC solve and
//! ground commands at fixed times. It exercises every mode and prints the mode timeline.
//!
//! This is the main job until the SIL executive (`aeronav sil`) exists; it stays as the quickest
//! way to see the mode logic work.

use std::cell::Cell;
use std::fmt::Write as _;
use std::path::Path;

use fsw::events::EventKind;
use fsw::icd::{
    opcode, ActuatorCommand, CycleInputs, GroundCommandWire, InferenceStatus, MpcStatus,
    TelemetryFrame, GNC_RATE_HZ, MAJOR_FRAME_US, NUM_CHANNELS,
};
use fsw::latch::{LatchConfig, LatchConfigError, TauCalibration};
use fsw::modes::ModeConfig;
use fsw::rate_groups::Clock;
use fsw::{CoreConfig, FlightCore, Mode};
use report::telemetry_parquet::{Cell as PqCell, Kind, ParquetTable};
use sim_harness::sil::SilError;

/// A fault the script injects: detector scores rise on `channel` from `onset_s` to `clear_s`.
#[derive(Debug, Clone, Copy)]
pub struct ScriptedFault {
    /// Name for the report.
    pub name: &'static str,
    /// Channel index whose score rises.
    pub channel: usize,
    /// Onset, seconds.
    pub onset_s: f64,
    /// Clear, seconds.
    pub clear_s: f64,
    /// Mean score during the fault, in σ above μ.
    pub severity_sigma: f32,
}

/// What the scenario does and when.
#[derive(Debug, Clone)]
pub struct Script {
    /// Length, seconds.
    pub duration_s: f64,
    /// Detector calibration (μ, σ, k).
    pub calibration: TauCalibration,
    /// Faults, in time order.
    pub faults: Vec<ScriptedFault>,
    /// Policy inference overruns over [start, end) seconds.
    pub overrun: (f64, f64),
    /// Times at which one MPC solve runs out of time.
    pub mpc_timeouts_s: Vec<f64>,
    /// Ground commands: (time s, opcode, arg).
    pub ground: Vec<(f64, u8, u8)>,
}

impl Script {
    /// The default script (ours): 120 s, a 4 s LiDAR noise fault at 20 s, an overrun at 40 s, a
    /// long IMU bias fault at 55 s (both faults escalate to the MPC), an MPC timeout at 62 s,
    /// ground inhibit at 95 s and resume at 100 s.
    pub fn standard() -> Self {
        Script {
            duration_s: 120.0,
            calibration: TauCalibration {
                mu: 1.0,
                sigma: 0.5,
                k: TauCalibration::PAPER_K,
            },
            faults: vec![
                ScriptedFault {
                    name: "lidar noise",
                    channel: 0,
                    onset_s: 20.0,
                    clear_s: 24.0,
                    severity_sigma: 8.0,
                },
                ScriptedFault {
                    name: "imu bias",
                    channel: 2,
                    onset_s: 55.0,
                    clear_s: 70.0,
                    severity_sigma: 6.0,
                },
            ],
            overrun: (40.0, 40.15),
            mpc_timeouts_s: vec![62.0],
            ground: vec![(95.0, opcode::INHIBIT, 0), (100.0, opcode::RESUME, 0)],
        }
    }
}

/// One line of the mode timeline.
#[derive(Debug, Clone, PartialEq)]
pub struct TimelineEntry {
    /// Time of the change, seconds.
    pub t_s: f64,
    /// GNC cycle.
    pub cycle: u32,
    /// Mode before.
    pub from: Mode,
    /// Mode after.
    pub to: Mode,
    /// Trigger name.
    pub trigger: String,
}

/// Detection figures for one scripted fault.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// The fault's name.
    pub fault: &'static str,
    /// Latch time minus onset, seconds; `None` if never latched.
    pub latency_s: Option<f64>,
    /// Latch clear minus fault clear, seconds.
    pub clear_after_s: Option<f64>,
    /// Channel the core attributed the fault to.
    pub attributed: Option<&'static str>,
}

/// Everything the scenario produced.
#[derive(Debug, Clone)]
pub struct ScenarioReport {
    /// Mode changes in order.
    pub timeline: Vec<TimelineEntry>,
    /// Per-fault detection figures.
    pub detections: Vec<Detection>,
    /// One telemetry frame per cycle.
    pub telemetry: Vec<TelemetryFrame>,
    /// Events raised (including those read out every cycle).
    pub events: usize,
}

/// Errors of the scenario command.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The calibration or debounce is invalid.
    #[error("invalid fault-latch configuration: {0:?}")]
    Latch(LatchConfigError),
}

/// Deterministic noise for the scripted scores (xorshift64* and Box-Muller): the scenario must be
/// the same on every machine, so no OS entropy.
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
        ((x >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    fn gauss(&mut self) -> f32 {
        let (u1, u2) = (self.uniform(), self.uniform());
        ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
    }
}

/// Simulated flight clock: one major frame per step, plus a small fixed execution time per group.
struct StepClock(Cell<u64>);

impl Clock for StepClock {
    fn now_us(&self) -> u64 {
        let t = self.0.get();
        self.0.set(t + 250);
        t
    }
}

/// Runs `script` with detector noise seeded by `seed`.
pub fn run(script: &Script, seed: u64) -> Result<ScenarioReport, ScenarioError> {
    let cal = script.calibration;
    // Per-channel thresholds from the same calibration: the channel scores share its scale here.
    let latch = LatchConfig::new(cal, [cal.tau_fault(); NUM_CHANNELS], 3, 5, 20)
        .map_err(ScenarioError::Latch)?;
    let cfg = CoreConfig {
        latch,
        modes: ModeConfig::DEFAULT,
    };
    let mut core = FlightCore::new(cfg);
    let clock = StepClock(Cell::new(0));
    let mut noise = Noise(seed.max(1));
    let cycles = (script.duration_s * f64::from(GNC_RATE_HZ)).round() as u32;
    let dt = f64::from(MAJOR_FRAME_US) * 1e-6;

    let mut timeline = Vec::new();
    let mut telemetry = Vec::with_capacity(cycles as usize);
    let mut latches: Vec<(u32, Option<&'static str>)> = Vec::new();
    let mut clears: Vec<u32> = Vec::new();
    let mut events = 0;

    for cycle in 0..cycles {
        let t = f64::from(cycle) * dt;
        let mut inputs = CycleInputs {
            time_us: u64::from(cycle) * u64::from(MAJOR_FRAME_US),
            scores_fresh: true,
            ..CycleInputs::default()
        };
        let mut channel = [0.0f32; NUM_CHANNELS];
        for c in channel.iter_mut() {
            *c = cal.mu + cal.sigma * noise.gauss();
        }
        let mut overall = cal.mu + cal.sigma * noise.gauss();
        for f in &script.faults {
            if t >= f.onset_s && t < f.clear_s {
                let s = cal.mu + cal.sigma * (f.severity_sigma + noise.gauss());
                overall = overall.max(s);
                channel[f.channel] = s;
            }
        }
        inputs.scores.overall = overall;
        inputs.scores.channel = channel;

        let c = &mut inputs.controllers;
        c.policy = ActuatorCommand::from_array([0.4, 0.05, -0.05, 0.0, 0.0, 0.02]);
        c.policy_status = if t >= script.overrun.0 && t < script.overrun.1 {
            InferenceStatus::Overrun as u8
        } else {
            InferenceStatus::Ok as u8
        };
        c.safe = ActuatorCommand::from_array([0.0, 0.0, 0.0, -0.01, 0.0, 0.01]);
        c.mpc = ActuatorCommand::from_array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let timed_out = script
            .mpc_timeouts_s
            .iter()
            .any(|&ts| (t - ts).abs() < dt / 2.0);
        c.mpc_status = if timed_out {
            MpcStatus::OutOfTime as u8
        } else {
            MpcStatus::Solved as u8
        };
        if let Some(&(_, op, arg)) = script.ground.iter().find(|g| (t - g.0).abs() < dt / 2.0) {
            inputs.ground = GroundCommandWire { opcode: op, arg };
        }

        core.step(&clock, &inputs, &mut ());
        // Invariant: `step` writes one telemetry frame per call.
        telemetry.push(*core.latest_telemetry().expect("frame written by step"));
        while let Some(ev) = core.pop_event() {
            events += 1;
            match ev.kind {
                EventKind::ModeChanged(tr) => timeline.push(TimelineEntry {
                    t_s: f64::from(ev.cycle) * dt,
                    cycle: ev.cycle,
                    from: tr.from,
                    to: tr.to,
                    trigger: format!("{:?}", tr.trigger),
                }),
                EventKind::FaultLatched { channel, .. } => {
                    latches.push((ev.cycle, channel.map(|c| c.name())))
                }
                EventKind::FaultCleared { .. } => clears.push(ev.cycle),
                _ => {}
            }
        }
    }

    let detections = script
        .faults
        .iter()
        .map(|f| {
            let onset = (f.onset_s / dt).round() as u32;
            let clear = (f.clear_s / dt).round() as u32;
            let latch = latches.iter().find(|(c, _)| *c >= onset && *c < clear);
            let cleared = clears.iter().find(|&&c| c >= clear);
            Detection {
                fault: f.name,
                latency_s: latch.map(|(c, _)| f64::from(c - onset) * dt),
                clear_after_s: cleared.map(|&c| f64::from(c - clear) * dt),
                attributed: latch.and_then(|(_, ch)| *ch),
            }
        })
        .collect();

    Ok(ScenarioReport {
        timeline,
        detections,
        telemetry,
        events,
    })
}

/// The report as text: the mode timeline and the detection table.
pub fn render(report: &ScenarioReport) -> String {
    let mut s = String::new();
    // Writing into a String cannot fail.
    let _ = writeln!(s, "Mode timeline");
    let _ = writeln!(
        s,
        "{:>8}  {:>6}  {:<12} {:<12} trigger",
        "t [s]", "cycle", "from", "to"
    );
    for e in &report.timeline {
        let _ = writeln!(
            s,
            "{:>8.2}  {:>6}  {:<12} {:<12} {}",
            e.t_s,
            e.cycle,
            e.from.name(),
            e.to.name(),
            e.trigger
        );
    }
    let _ = writeln!(s, "\nFault detection");
    let _ = writeln!(
        s,
        "{:<12} {:>14} {:>22} {:>12}",
        "fault", "latency [s]", "clear after fault [s]", "attributed"
    );
    let opt = |x: Option<f64>| x.map_or("-".to_owned(), |v| format!("{v:.2}"));
    for d in &report.detections {
        let _ = writeln!(
            s,
            "{:<12} {:>14} {:>22} {:>12}",
            d.fault,
            opt(d.latency_s),
            opt(d.clear_after_s),
            d.attributed.unwrap_or("-")
        );
    }
    let mut share = [0usize; 5];
    for f in &report.telemetry {
        share[usize::from(f.mode)] += 1;
    }
    let n = report.telemetry.len().max(1) as f64;
    let _ = writeln!(s, "\nTime in mode");
    for m in Mode::ALL {
        let _ = writeln!(
            s,
            "{:<12} {:>6.1} %",
            m.name(),
            100.0 * share[m as usize] as f64 / n
        );
    }
    let _ = writeln!(
        s,
        "\n{} cycles, {} events",
        report.telemetry.len(),
        report.events
    );
    s
}

/// Header of the telemetry CSV: the SIL telemetry's column names (`sim_harness::sil::telemetry`)
/// for the same quantities, and the core's attribution, which only this one has.
pub const CSV_HEADER: &str = "cycle,t_s,mode,source,latched,attributed_channel,score,tau,\
score_lidar,score_rgbd,score_imu,score_radiation,cmd_fx,cmd_fy,cmd_fz,cmd_tx,cmd_ty,cmd_tz";

/// The telemetry's Parquet columns: [`CSV_HEADER`]'s names, each typed as the SIL telemetry
/// types the same column (`report::telemetry_parquet::columns`).
pub fn parquet_columns() -> Vec<(String, Kind)> {
    CSV_HEADER
        .split(',')
        .map(|name| {
            let kind = match name {
                "cycle" => Kind::Unsigned(32),
                "mode" => Kind::Text,
                "source" | "attributed_channel" => Kind::Unsigned(8),
                "latched" => Kind::Bool,
                _ => Kind::F32,
            };
            (name.to_string(), kind)
        })
        .collect()
}

/// One telemetry frame's cells, in [`parquet_columns`] order.
fn parquet_cells(f: &TelemetryFrame) -> Vec<PqCell<'static>> {
    let mode = Mode::try_from(f.mode).map_or("?", |m| m.name());
    let mut v = vec![
        PqCell::Unsigned(f.cycle),
        PqCell::F32((f.time_us as f64 * 1e-6) as f32),
        PqCell::Text(mode),
        PqCell::Unsigned(u32::from(f.source)),
        PqCell::Bool(f.fault_latched),
        PqCell::Unsigned(u32::from(f.attributed_channel)),
        PqCell::F32(f.scores.overall),
        PqCell::F32(f.tau),
    ];
    v.extend(f.scores.channel.map(PqCell::F32));
    v.extend(f.command.to_array().map(PqCell::F32));
    v
}

/// Writes the run's telemetry to `path`, whole or not at all: Parquet if its name ends in
/// `.parquet`, else CSV.
pub fn write_telemetry(path: &Path, report: &ScenarioReport) -> Result<(), SilError> {
    sim_harness::sil::record::write_whole(path, |partial| {
        if path.extension().is_some_and(|e| e == "parquet") {
            let mut t = ParquetTable::create(partial, &parquet_columns())?;
            for f in &report.telemetry {
                t.row(&parquet_cells(f))?;
            }
            return t.finish();
        }
        let mut csv = String::from(CSV_HEADER);
        csv.push('\n');
        for f in &report.telemetry {
            csv.push_str(&csv_row(f));
            csv.push('\n');
        }
        std::fs::write(partial, csv).map_err(|source| SilError::Io {
            path: partial.display().to_string(),
            source,
        })
    })
}

/// One telemetry frame as a CSV row matching [`CSV_HEADER`].
pub fn csv_row(f: &TelemetryFrame) -> String {
    let a = f.command.to_array();
    let sc = f.scores.channel;
    let mode = Mode::try_from(f.mode).map_or("?", |m| m.name());
    format!(
        "{},{:.3},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        f.cycle,
        f.time_us as f64 * 1e-6,
        mode,
        f.source,
        u8::from(f.fault_latched),
        f.attributed_channel,
        f.scores.overall,
        f.tau,
        sc[0],
        sc[1],
        sc[2],
        sc[3],
        a[0],
        a[1],
        a[2],
        a[3],
        a[4],
        a[5]
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// CLI-006: the scenario's telemetry (the core's telemetry frames, as the C ABI gives them)
    /// shares the SIL telemetry's schema: every column but the core's own attribution is a
    /// column of `aeronav sil`'s telemetry, of the same Parquet type; each row has one value per
    /// column; the Parquet file reads back with the parquet crate's reader, a row per cycle, and
    /// the CSV file has the header and a line per cycle.
    #[test]
    fn cli_006_scenario_telemetry_shares_the_sil_schema() {
        let sil = report::telemetry_parquet::columns();
        let cols = parquet_columns();
        let names: Vec<&str> = cols.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, CSV_HEADER.split(',').collect::<Vec<_>>());
        for (name, kind) in &cols {
            match sil.iter().find(|(n, _)| n == name) {
                Some((_, k)) => assert_eq!(k, kind, "{name}"),
                None => assert_eq!(name, "attributed_channel"),
            }
        }
        let r = run(&Script::standard(), 7).expect("valid script");
        assert!(r.telemetry.iter().all(|f| {
            csv_row(f).split(',').count() == cols.len() && parquet_cells(f).len() == cols.len()
        }));
        let dir = std::env::temp_dir().join(format!("aeronav-scenario-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("tmp dir");
        let pq = dir.join("telemetry.parquet");
        write_telemetry(&pq, &r).expect("Parquet written");
        let file = std::fs::File::open(&pq).expect("open");
        let reader = parquet::file::serialized_reader::SerializedFileReader::new(file)
            .expect("a Parquet file");
        let rows: Vec<_> = reader
            .into_iter()
            .collect::<Result<_, _>>()
            .expect("rows read");
        assert_eq!(rows.len(), r.telemetry.len());
        let csv = dir.join("telemetry.csv");
        write_telemetry(&csv, &r).expect("CSV written");
        let text = std::fs::read_to_string(&csv).expect("read");
        assert_eq!(text.lines().next(), Some(CSV_HEADER));
        assert_eq!(text.lines().count(), r.telemetry.len() + 1);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The standard script visits every mode in the designed order and is deterministic.
    #[test]
    fn standard_script_visits_every_mode() {
        let r = run(&Script::standard(), 7).expect("valid script");
        let modes: Vec<(Mode, Mode)> = r.timeline.iter().map(|e| (e.from, e.to)).collect();
        use Mode::*;
        assert_eq!(
            modes,
            [
                (Boot, Nominal),
                // The 4 s LiDAR fault outlasts the 1 s escalation: the MPC flies its rest.
                (Nominal, SafeHold),
                (SafeHold, MpcFallback),
                (MpcFallback, Nominal),
                // The overrun lasts under the dwell: back to Nominal from SafeHold.
                (Nominal, SafeHold),
                (SafeHold, Nominal),
                (Nominal, SafeHold),
                (SafeHold, MpcFallback),
                (MpcFallback, SafeHold),
                (SafeHold, Nominal),
                (Nominal, Passive),
                (Passive, SafeHold),
                (SafeHold, Nominal),
            ]
        );
        for d in &r.detections {
            let lat = d.latency_s.expect("every scripted fault is detected");
            assert!((0.0..0.5).contains(&lat), "{}: latency {lat}", d.fault);
        }
        assert_eq!(r.detections[0].attributed, Some("lidar"));
        assert_eq!(r.detections[1].attributed, Some("imu"));
        let again = run(&Script::standard(), 7).expect("valid script");
        assert_eq!(render(&r), render(&again));
    }
}
