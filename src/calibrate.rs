//! `aeronav calibrate`: trains a learned method's VAE fault detector and its per-channel VAEs on
//! nominal rollouts, sets τ = μ + 3.2σ on held-out data, writes the VAEs into the weights file and
//! the calibration beside it, then measures the false-alarm rate and the detection latency per
//! fault type.

use std::path::{Path, PathBuf};

use crate::calibrate_monitors::io_err;
use ::train::calibrate::{calibrate, CalibrateConfig, CalibrateError, CalibrateReport};
use indicatif::{ProgressBar, ProgressStyle};
use report::paper::{file_digest, manifest_path, set_manifest_field};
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
    /// Directory the weights are read from (with their manifest).
    #[arg(long, default_value = DEFAULT_WEIGHTS_DIR)]
    pub weights: PathBuf,
    /// Run folder the calibrated files are written to: the weights file (the VAEs are written
    /// into it), `<method>.calibration.json` and the manifest, copied there from `--weights`
    /// first. The shipped files are rewritten only by `--out models/weights`.
    #[arg(long, default_value = "target/calibrate-out")]
    pub out: PathBuf,
    /// Nominal rollouts (a third held out for τ).
    #[arg(long, default_value_t = 12)]
    pub episodes: usize,
    /// Seed of the first rollout and of the training draws.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// More nominal rollouts flown by the MPC that MpcFallback flies, so that τ and the VAE
    /// also know the fallback's own flight (0 or at least 2).
    #[arg(long, default_value_t = 0)]
    pub fallback_episodes: usize,
    /// Length of every episode, s of simulated time.
    #[arg(long, default_value_t = 60)]
    pub seconds: u32,
    /// Passes over the training split.
    #[arg(long, default_value_t = 60)]
    pub epochs: usize,
    /// Fit only the per-channel VAEs: the VAE on z_perct keeps the file's weights (τ_fault is
    /// measured again on the held-out split).
    #[arg(long)]
    pub keep_overall_vae: bool,
    /// Separate nominal episodes for the false-alarm rate.
    #[arg(long, default_value_t = 4)]
    pub false_alarm_episodes: usize,
    /// Fault episodes per fault type for the detection latency.
    #[arg(long, default_value_t = 2)]
    pub fault_episodes: usize,
    /// Sensor suite: `train` (2° LiDAR, 96×80 camera; what the shipped `small` networks were
    /// trained on) or `paper` (SPEC §3's full resolution). `--preset` is read as this flag.
    #[arg(long, alias = "preset", default_value = "train")]
    pub sensors: String,
    /// Page whose generated section receives the results; unless given, `docs/detector.md` when
    /// `--out` is the shipped folder (the page describes the shipped calibration), none otherwise.
    #[arg(long)]
    pub doc: Option<PathBuf>,
    /// Print the results only, write no page.
    #[arg(long)]
    pub no_doc: bool,
    /// How the fused detector's per-channel τ is set: `paper` (μ + 3.2σ), `held-out-max`, or
    /// `margin` (between the nominal and faulted scores where they separate). Only for
    /// `ta-ppo-fused`.
    #[arg(long, default_value = "margin")]
    pub tau_rule: String,
}

/// Runs the command.
pub fn run(args: &CalibrateArgs) -> Result<(), CalibrateError> {
    let cfg = config(args)?;
    stage_run_folder(cfg.method, &args.weights, &args.out)?;
    let doc = doc_page(args);
    if cfg.method.has_frame_monitors() {
        let rule = ::train::monitor_cal::TauRule::ALL
            .into_iter()
            .find(|r| r.name() == args.tau_rule)
            .ok_or_else(|| CalibrateError::InvalidParameter {
                field: "tau-rule",
                reason: format!(
                    "`{}` is not one of paper, held-out-max, margin",
                    args.tau_rule
                ),
            })?;
        let (table, files) = crate::calibrate_monitors::run(&cfg, rule)?;
        print!("{table}");
        for f in files {
            println!("wrote {}", f.display());
        }
        if let Some(doc) = &doc {
            write_section_between(
                doc,
                &table,
                crate::calibrate_monitors::BEGIN,
                crate::calibrate_monitors::END,
            )
            .map_err(io_err(doc))?;
            println!("results written to {}", doc.display());
        }
        return Ok(());
    }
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
    let manifest = manifest_path(&args.out, cfg.method);
    let run = aeronav::config_file::invocation_record();
    let record = calibration_record(&report, &run, &crate::paper::utc_now());
    if set_manifest_field(&manifest, MANIFEST_CALIBRATION, record)? {
        println!("calibration recorded in {}", manifest.display());
    }
    // The manifest describes the file: a calibration that added the channel VAEs changed its
    // config.
    let agent_config = serde_json::to_value(&report.agent_config).map_err(|e| {
        CalibrateError::Model(models::ModelError::Config(format!(
            "the agent config does not serialize: {e}"
        )))
    })?;
    set_manifest_field(&manifest, MANIFEST_CONFIG, agent_config)?;
    let table = render(&report, &cfg.provenance, &cfg);
    print!("{table}");
    if let Some(doc) = &doc {
        write_section(doc, &table).map_err(io_err(doc))?;
        println!("results written to {}", doc.display());
    }
    println!("calibrated files in {}", args.out.display());
    Ok(())
}

/// The page the results go to: `--doc`, else the detector page when the shipped folder is
/// calibrated, else none; `--no-doc` writes none.
fn doc_page(args: &CalibrateArgs) -> Option<PathBuf> {
    if args.no_doc {
        return None;
    }
    args.doc.clone().or_else(|| {
        (args.out == Path::new(DEFAULT_WEIGHTS_DIR)).then(|| PathBuf::from("docs/detector.md"))
    })
}

/// Copies the files calibration reads and rewrites (the weights' owner's weights and manifest)
/// from `weights` into the run folder `out`, so that the source folder is never written; nothing
/// to do when they are the same folder. A file the source lacks is not copied (the calibration
/// then fails on it as it would in place, or goes without a manifest).
fn stage_run_folder(method: Method, weights: &Path, out: &Path) -> Result<(), CalibrateError> {
    let same = match (weights.canonicalize(), out.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => weights == out,
    };
    if same {
        return Ok(());
    }
    std::fs::create_dir_all(out).map_err(io_err(out))?;
    let owner = method.weights_method();
    let mut files = vec![owner.weights_path(weights), manifest_path(weights, owner)];
    if owner != method {
        // The fused calibration also reads the owner's own calibration (its VAE's τ).
        files.push(owner.calibration_path(weights));
    }
    for from in files {
        let Some(name) = from.file_name() else {
            continue;
        };
        if from.is_file() {
            let to = out.join(name);
            std::fs::copy(&from, &to).map_err(io_err(&to))?;
        }
    }
    Ok(())
}

/// The field of `<method>.manifest.json` that `aeronav calibrate` owns.
const MANIFEST_CALIBRATION: &str = "calibration";
/// The manifest's copy of the weights file's agent config, which calibration keeps current.
const MANIFEST_CONFIG: &str = "config";

/// The manifest's record of a calibration: the run record (`aeronav calibrate --config
/// <manifest>#calibration.run` reads it back), the build and the
/// date, what it measured, and FNV-1a 64 of the weights as calibrated (the VAE is written into
/// them) and of the calibration file, so that a reader can tell whether the files beside the
/// manifest are the ones this calibration wrote (the campaign's `evaluation` field carries the
/// same two digests of the files that flew).
fn calibration_record(
    r: &CalibrateReport,
    run: &serde_json::Value,
    date: &str,
) -> serde_json::Value {
    let c = &r.calibration;
    let detected: serde_json::Map<String, serde_json::Value> = r
        .detection
        .iter()
        .map(|d| {
            let v = serde_json::json!({ "faults_reached": d.faults, "detected": d.detected });
            (d.kind.name().to_string(), v)
        })
        .collect();
    serde_json::json!({
        "run": run,
        "commit": format!("{} (the binary's build)", env!("AERONAV_BUILD_COMMIT")),
        "date": date,
        "weights_fnv1a64": file_digest(&r.weights_path),
        "calibration_fnv1a64": file_digest(&r.calibration_path),
        "tau_fault": c.tau_fault(),
        "held_out_samples": c.held_out_samples,
        "false_alarm_episodes": r.false_alarm_episodes,
        "false_alarm_latched_cycles_pct": 100.0 * r.false_alarm_rate(),
        "detection": detected,
    })
}

fn config(args: &CalibrateArgs) -> Result<CalibrateConfig, CalibrateError> {
    let method = Method::parse(&args.method)?;
    let env = stack::SensorPreset::parse(&args.sensors)
        .map(EnvConfig::for_preset)
        .map_err(|e| CalibrateError::InvalidParameter {
            field: "sensors",
            reason: e.to_string(),
        })?;
    let mut sil = SilConfig::evaluation(env);
    sil.env.max_steps = args.seconds.saturating_mul(fsw::icd::GNC_RATE_HZ);
    sil.stack.weights_dir = args.out.clone();
    let mut cfg = CalibrateConfig::new(method, sil);
    cfg.episodes = args.episodes;
    cfg.fallback_episodes = args.fallback_episodes;
    cfg.seed = args.seed;
    cfg.epochs = args.epochs;
    cfg.keep_overall_vae = args.keep_overall_vae;
    cfg.false_alarm_episodes = args.false_alarm_episodes;
    cfg.fault_episodes = args.fault_episodes;
    // Onsets in the first half, at least 10 s in (SPEC's U(10, 90) s needs 120 s episodes).
    let s = args.seconds as f32;
    cfg.fault_onset_s = (10.0f32.min(s / 4.0), (s / 2.0).max(10.0f32.min(s / 4.0)));
    cfg.provenance = format!(
        "aeronav calibrate --method {} --weights {} --out {} --episodes {}{} --seed {} --seconds {} --epochs {} --false-alarm-episodes {} --fault-episodes {} --sensors {}",
        method.name(),
        args.weights.display(),
        args.out.display(),
        args.episodes,
        if args.fallback_episodes > 0 {
            format!(" --fallback-episodes {}", args.fallback_episodes)
        } else {
            String::new()
        },
        args.seed,
        args.seconds,
        args.epochs,
        args.false_alarm_episodes,
        args.fault_episodes,
        args.sensors
    );
    if method.has_frame_monitors() {
        cfg.provenance += &format!(" --tau-rule {}", args.tau_rule);
    }
    if args.keep_overall_vae {
        cfg.provenance += " --keep-overall-vae";
    }
    Ok(cfg)
}

fn render(r: &CalibrateReport, command: &str, cfg: &CalibrateConfig) -> String {
    let c = &r.calibration;
    let mut s = String::new();
    s += &format!("Command: `{command}`\n\n");
    s += &format!(
        "Calibration of `{}`: {} training and {} held-out z_perct samples; VAE loss (fixed noise) {:.4} → {:.4} over {} epochs, the channel VAEs' (summed) {:.4} → {:.4}; μ {:.4}, σ {:.4}, τ_fault = μ + {}σ = {:.4}; channel τ (LiDAR, RGB-D, IMU, radiation) {:.4}, {:.4}, {:.4}, {:.4}; latch {} of {}, {} clean to clear.\n\n",
        cfg.method.name(),
        r.train_samples,
        c.held_out_samples,
        r.overall_fit.loss_before,
        r.overall_fit.loss_after,
        r.overall_fit.epoch_loss.len(),
        r.channel_fit.loss_before,
        r.channel_fit.loss_after,
        c.overall.mu,
        c.overall.sigma,
        c.overall.k,
        c.tau_fault(),
        c.channel_tau[0],
        c.channel_tau[1],
        c.channel_tau[2],
        c.channel_tau[3],
        c.n,
        c.m,
        c.k_clear,
    );
    if cfg.fallback_episodes > 0 {
        s += &format!(
            "Nominal rollouts: {} flown by π_θ, {} by the MPC that MpcFallback flies.\n\n",
            cfg.episodes, cfg.fallback_episodes
        );
    }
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
    write_section_between(path, body, BEGIN, END)
}

/// [`write_section`] between the markers `begin` and `end`.
pub fn write_section_between(
    path: &Path,
    body: &str,
    begin: &str,
    end: &str,
) -> std::io::Result<()> {
    let old = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(e),
    };
    let section = format!("{begin}\n{body}{end}\n");
    let new = match (old.find(begin), old.find(end)) {
        (Some(a), Some(b)) if a < b => {
            let rest = old[b + end.len()..].trim_start_matches('\n');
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
    use ::train::vae_fit::VaeFit;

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

    /// CLI-002: calibration writes into a run folder by default: the weights' owner's files are
    /// copied there and the source folder is not written; the detector page is written by
    /// default only when the shipped folder is calibrated.
    #[test]
    fn cli_002_calibration_stages_a_run_folder_and_leaves_the_source() {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            args: CalibrateArgs,
        }
        let parse = |extra: &[&str]| {
            let mut argv = vec!["calibrate", "--method", "ta-ppo-fused"];
            argv.extend_from_slice(extra);
            Cli::parse_from(argv).args
        };
        let a = parse(&[]);
        assert_eq!(a.out, PathBuf::from("target/calibrate-out"));
        assert_eq!(doc_page(&a), None);
        let shipped = parse(&["--out", DEFAULT_WEIGHTS_DIR]);
        assert_eq!(doc_page(&shipped), Some(PathBuf::from("docs/detector.md")));
        assert_eq!(
            doc_page(&parse(&["--out", DEFAULT_WEIGHTS_DIR, "--no-doc"])),
            None
        );

        let root = std::env::temp_dir().join(format!("aeronav-cli-002-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let (src, out) = (root.join("src"), root.join("run"));
        std::fs::create_dir_all(&src).unwrap();
        let owner = Method::TaPpo;
        let names = [
            owner.weights_path(&src),
            manifest_path(&src, owner),
            owner.calibration_path(&src),
        ];
        for (k, f) in names.iter().enumerate() {
            std::fs::write(f, format!("file {k}")).unwrap();
        }
        let listing = |d: &Path| {
            let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(d)
                .unwrap()
                .map(|e| {
                    let e = e.unwrap();
                    let name = e.file_name().to_string_lossy().into_owned();
                    (name, std::fs::read(e.path()).unwrap())
                })
                .collect();
            v.sort();
            v
        };
        let before = listing(&src);
        stage_run_folder(Method::TaPpoFused, &src, &out).unwrap();
        assert_eq!(listing(&src), before, "the source folder is untouched");
        assert_eq!(
            listing(&out),
            before,
            "the run folder holds copies of the owner's files"
        );
        // The same folder twice: nothing copied onto itself.
        stage_run_folder(Method::TaPpo, &src, &src).unwrap();
        assert_eq!(listing(&src), before);
        let _ = std::fs::remove_dir_all(&root);
    }

    /// SIL-056: `aeronav calibrate` records itself in the method's manifest: run record, build,
    /// date, τ, detections, and the digests of the weights and calibration files it wrote; every
    /// training field is kept, and a method without a manifest gets none.
    #[test]
    fn sil_056_the_manifest_records_the_calibration() {
        use ::train::calibrate::DetectionRow;
        use fsw::latch::TauCalibration;
        use sim_harness::sil::spec::fnv1a64;
        use stack::calibration::DetectorCalibration;
        let dir = std::env::temp_dir().join(format!("aeronav-cal-rec-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (w, c) = (
            dir.join("ta-ppo.safetensors"),
            dir.join("ta-ppo.calibration.json"),
        );
        std::fs::write(&w, b"weights").unwrap();
        std::fs::write(&c, b"calibration").unwrap();
        let report = CalibrateReport {
            calibration: DetectorCalibration {
                overall: TauCalibration {
                    mu: 2.0,
                    sigma: 0.5,
                    k: 3.2,
                },
                channel_tau: [1.0; 4],
                n: 3,
                m: 5,
                k_clear: 20,
                decide_on: fsw::latch::DecideOn::Overall,
                deciding_channels: [true; 4],
                held_out_samples: 40,
                provenance: "aeronav calibrate ...".into(),
            },
            weights_path: w.clone(),
            agent_config: models::AgentConfig::ta_ppo(models::Preset::Small),
            calibration_path: c.clone(),
            train_samples: 80,
            held_out_z: Vec::new(),
            held_out_scores: Vec::new(),
            held_out_channel_z: Vec::new(),
            held_out_channel_scores: Vec::new(),
            overall_fit: VaeFit {
                loss_before: 1.0,
                epoch_loss: Vec::new(),
                loss_after: 0.5,
            },
            channel_fit: VaeFit {
                loss_before: 2.0,
                epoch_loss: Vec::new(),
                loss_after: 1.0,
            },
            false_alarm_episodes: 2,
            false_alarm_latched_episodes: 1,
            false_alarm_cycles: 200,
            false_alarm_latched_cycles: 10,
            detection: vec![DetectionRow {
                kind: sim_harness::faults::FaultKind::Blackout,
                faults: 2,
                detected: 1,
                latencies_s: vec![0.4],
            }],
        };
        let manifest = manifest_path(&dir, Method::TaPpo);
        let run = aeronav::config_file::run_record(
            &["aeronav", "calibrate", "--method", "ta-ppo"].map(std::ffi::OsString::from),
        );
        let record = || calibration_record(&report, &run, "today");
        assert!(!set_manifest_field(&manifest, MANIFEST_CALIBRATION, record()).unwrap());
        assert!(!manifest.exists(), "no manifest, none written");
        std::fs::write(&manifest, r#"{"method": "ta-ppo", "shipped_seed": 1}"#).unwrap();
        assert!(set_manifest_field(&manifest, MANIFEST_CALIBRATION, record()).unwrap());
        let doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
        assert_eq!(doc["method"], "ta-ppo");
        assert_eq!(doc["shipped_seed"], 1);
        let cal = &doc[MANIFEST_CALIBRATION];
        assert_eq!(cal["run"]["subcommand"], "calibrate");
        assert_eq!(cal["run"]["config"]["method"], "ta-ppo");
        assert_eq!(cal["date"], "today");
        assert_eq!(
            cal["weights_fnv1a64"],
            format!("{:016x}", fnv1a64(b"weights"))
        );
        assert_eq!(
            cal["calibration_fnv1a64"],
            format!("{:016x}", fnv1a64(b"calibration"))
        );
        let near =
            |v: &serde_json::Value, want: f64| v.as_f64().is_some_and(|x| (x - want).abs() < 1e-5);
        assert!(near(&cal["tau_fault"], 3.6), "{}", cal["tau_fault"]);
        assert!(near(&cal["false_alarm_latched_cycles_pct"], 5.0));
        assert_eq!(cal["detection"]["blackout"]["detected"], 1);
        assert!(cal["commit"].as_str().is_some_and(|s| !s.is_empty()));
        std::fs::write(&manifest, "[1, 2]").unwrap();
        assert!(set_manifest_field(&manifest, MANIFEST_CALIBRATION, record()).is_err());
        assert_eq!(std::fs::read_to_string(&manifest).unwrap(), "[1, 2]");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
