//! `aeronav`: the command-line front end of the AeroNav flight core.

use aeronav::config_file;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod calibrate;
mod calibrate_monitors;
#[cfg(test)]
mod config_file_tests;
mod detect_eval;
mod paper;
mod replay;
mod scenario;
mod sil;
mod train;
mod train_sac;

/// See models::heap: candle allocates per op, and glibc's mmap per large block cost training a
/// quarter of its CPU time.
#[global_allocator]
static HEAP: models::heap::Heap = models::heap::Heap;

#[derive(Parser, Debug)]
#[command(
    name = "aeronav",
    version,
    about = "AeroNav: fault-tolerant learned navigation flight core"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Read this command's flags from a TOML file: each key a flag (`episodes = 100`,
    /// `seeds = [1, 2]`, `obs-norm = true`); a flag also given on the command line keeps the
    /// command line's value.
    #[arg(long, global = true, value_name = "FILE.toml")]
    config: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the scripted fault scenario through the flight core and print the mode timeline.
    Scenario {
        /// Seed of the detector-score noise.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Write one telemetry row per GNC cycle to this file: Parquet if it ends in `.parquet`,
        /// else CSV (the columns of `aeronav sil`'s telemetry that the core has).
        #[arg(long)]
        telemetry: Option<PathBuf>,
    },
    /// The main job: a SIL campaign of the flight software against the plant, every method by
    /// name on the same seeds, with a summary table and a report folder.
    Sil(sil::SilArgs),
    /// Merge the shard folders of a sharded campaign (`aeronav sil --shard k/n`) into the
    /// report the unsharded campaign writes.
    Merge(sil::MergeArgs),
    /// The paper's Tables I and II and Figs. 1, 3 and 4 regenerated from our runs: evaluates
    /// every method that has weights on one set of seeds (resumable) and writes docs/results.md.
    Paper(paper::PaperArgs),
    /// Calibrate a learned method's VAE fault detector: nominal rollouts, VAE training,
    /// τ = μ + 3.2σ on held-out data, then false-alarm rate and detection latency per fault type.
    Calibrate(calibrate::CalibrateArgs),
    /// The detection benchmark: fault and fault-free flights of the methods with a fault module
    /// on seeds nothing else uses; detection rate, latency, attribution and false latches.
    DetectEval(detect_eval::DetectEvalArgs),
    /// Fly one SIL episode again and write it as an MCAP file for Foxglove: the 3-D scene,
    /// LiDAR, camera, command, mode, anomaly scores against τ and fault events.
    Replay(replay::ReplayArgs),
    /// Train SAC-CNN on the training plant (MPC warm start, then SAC) and write its weights.
    TrainSac(train_sac::TrainSacArgs),
    /// Train a PPO method (BC warm start from the MPC teacher, then PPO), or a side job:
    /// teacher data, timesteps-to-800 statistics, the convergence figure, the throughput bench.
    Train(Box<train::TrainArgs>),
}

fn main() -> ExitCode {
    // Before any thread exists (it writes the environment); see models::threads.
    models::threads::pin_thread_count();
    models::threads::elementwise_on_caller();
    models::heap::keep_freed_pages();
    // The file's flags are spliced in before clap sees the command line (config_file).
    let args = match config_file::expand(std::env::args_os().collect()) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    config_file::set_invocation(&args);
    let cli = Cli::parse_from(args);
    if let Some(path) = &cli.config {
        // Only a `--config` that `expand` could not read as one reaches clap (not UTF-8).
        eprintln!(
            "error: cannot read {} as a config file name",
            path.display()
        );
        return ExitCode::from(2);
    }
    match cli.command {
        Command::Scenario { seed, telemetry } => {
            let report = match scenario::run(&scenario::Script::standard(), seed) {
                Ok(r) => r,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::FAILURE;
                }
            };
            print!("{}", scenario::render(&report));
            if let Some(path) = telemetry {
                if let Err(e) = scenario::write_telemetry(&path, &report) {
                    eprintln!("error: {e}");
                    return ExitCode::FAILURE;
                }
                println!("telemetry written to {}", path.display());
            }
            ExitCode::SUCCESS
        }
        Command::Train(args) => done(train::run(&args)),
        Command::Sil(args) => done(sil::run(&args)),
        Command::Merge(args) => done(sil::merge(&args)),
        Command::Calibrate(args) => done(calibrate::run(&args)),
        Command::Paper(args) => done(paper::run(&args).map(|files| {
            for f in files {
                println!("  {}", f.display());
            }
        })),
        Command::TrainSac(args) => done(train_sac::run(&args)),
        Command::DetectEval(args) => done(detect_eval::run(&args)),
        Command::Replay(args) => done(replay::run(&args)),
    }
}

fn done<E: std::fmt::Display>(r: Result<(), E>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
