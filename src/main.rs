//! `aeronav`: the command-line front end of the AeroNav flight core.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod scenario;
mod sil;
mod train;

#[derive(Parser)]
#[command(
    name = "aeronav",
    version,
    about = "AeroNav: fault-tolerant learned navigation flight core"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the scripted fault scenario through the flight core and print the mode timeline.
    Scenario {
        /// Seed of the detector-score noise.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Write one telemetry row per GNC cycle to this CSV file.
        #[arg(long)]
        telemetry: Option<PathBuf>,
    },
    /// The main job: a SIL campaign of the flight software against the plant, every method by
    /// name on the same seeds, with a summary table and a report folder.
    Sil(sil::SilArgs),
    /// Train a PPO method (BC warm start from the MPC teacher, then PPO), or a side job:
    /// teacher data, timesteps-to-800 statistics, the convergence figure, the throughput bench.
    Train(train::TrainArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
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
                if let Err(e) = write_csv(&path, &report) {
                    eprintln!("error: cannot write {}: {e}", path.display());
                    return ExitCode::FAILURE;
                }
                println!("telemetry written to {}", path.display());
            }
            ExitCode::SUCCESS
        }
        Command::Train(args) => match train::run(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
        Command::Sil(args) => match sil::run(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
    }
}

fn write_csv(path: &PathBuf, report: &scenario::ScenarioReport) -> std::io::Result<()> {
    let mut w = BufWriter::new(File::create(path)?);
    writeln!(w, "{}", scenario::CSV_HEADER)?;
    for f in &report.telemetry {
        writeln!(w, "{}", scenario::csv_row(f))?;
    }
    w.flush()
}
