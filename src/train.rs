//! `aeronav train`: the command line of the PPO trainer (`train::ppo::job`), its side jobs
//! (teacher data, statistics, the convergence figure, the throughput benchmark) and the progress
//! bars. The training itself lives in the `aeronav-train` crate. See docs/training.md.

use std::path::PathBuf;

use ::train::diag_plot::plot_diagnostics;
use ::train::ppo::bench;
use ::train::ppo::job::{run_job, JobEnd, PpoJob};
use ::train::ppo::probe::read_probe_log;
use ::train::ppo::{EncoderTraining, PpoSizes};
use ::train::progress::Reporter;
use ::train::report::{read_curve, read_log, timesteps_to, REWARD_THRESHOLD};
use ::train::teacher::{Approach, ProximityWeight, TeacherConfig};
use ::train::{Result, TrainError};
use indicatif::{ProgressBar, ProgressStyle};
use sim_harness::sil::Method;

mod side;
use side::{run_perception, run_plot, run_teacher, write_bench};

/// Options of `aeronav train`.
#[derive(clap::Args, Debug, Clone)]
#[command(args_conflicts_with_subcommands = true)]
pub struct TrainArgs {
    /// Side jobs: teacher data, statistics, figures, benchmark.
    #[command(subcommand)]
    pub action: Option<Action>,
    /// Method to train: ta-ppo, ppo-cnn, ta-ppo-no-vit, ta-ppo-no-lstm, ta-ppo-no-fdrm,
    /// ta-ppo-no-vit-no-lstm.
    #[arg(long)]
    pub method: Option<String>,
    /// Network size: `small` (48 tokens, 2 encoder layers, d 64: what trains on this CPU, on the
    /// `train` sensors) or `paper` (186 tokens, the paper's encoder, on the `paper` sensors).
    /// `--preset` is read as this flag.
    #[arg(long, alias = "preset", default_value = "small")]
    pub network: String,
    /// Teacher data for the behaviour-cloning warm start (`aeronav train teacher`); none: no BC.
    #[arg(long)]
    pub teacher: Option<PathBuf>,
    /// Behaviour-cloning epochs.
    #[arg(long, default_value_t = 4)]
    pub bc_epochs: usize,
    /// Skip BC and DAgger and start PPO from the encoder and actor of this imitation result
    /// (`<runs>/<method>-seed<k>/imitation.safetensors` of a method with the same encoder):
    /// the imitation phase only trains the encoder and actor, and they start bit-identical in
    /// every method of one encoder family (TRN-024), so it is the same computation.
    #[arg(long, conflicts_with = "teacher")]
    pub imitation_from: Option<PathBuf>,
    /// Standardize the BC loss per action component (inverse label variance).
    #[arg(long)]
    pub bc_standardize: bool,
    /// Normalize the unscaled inputs (LiDAR hit counts, RGB-D) with running statistics
    /// (`models::obs_norm`): set to the BC data's before each cloning fit, merged with every
    /// PPO rollout after its update, saved in the weights. An `--imitation-from` file must
    /// have been trained with it too.
    #[arg(long)]
    pub obs_norm: bool,
    /// Asymmetric actor-critic: the critic reads z and the simulator's privileged state (the
    /// goal, the nearest fragments, the time left: `train::privileged`); the actor, which
    /// flies, still reads the sensors alone. The critic is not part of the imitation, so it
    /// goes with `--imitation-from` too.
    #[arg(long)]
    pub asymmetric_critic: bool,
    /// Weigh the BC samples whose estimated goal distance is under this radius (m) by
    /// `--bc-near-goal-weight` (the final approach; none: every sample weighs the same).
    #[arg(long, requires = "bc_near_goal_weight")]
    pub bc_near_goal_m: Option<f32>,
    /// Weight of the near-goal BC samples relative to the others (before normalizing the mean
    /// weight to 1).
    #[arg(long, requires = "bc_near_goal_m")]
    pub bc_near_goal_weight: Option<f32>,
    /// Weigh the BC samples whose LiDAR sweep has a return under this range (m) by
    /// `--bc-near-obstacle-weight` (the avoidance manoeuvres; multiplies the near-goal weight).
    #[arg(long, requires = "bc_near_obstacle_weight")]
    pub bc_near_obstacle_m: Option<f32>,
    /// Weight of the near-obstacle BC samples relative to the others (before normalizing).
    #[arg(long, requires = "bc_near_obstacle_m")]
    pub bc_near_obstacle_weight: Option<f32>,
    /// DAgger rounds after the BC warm start (0: none): the policy flies, the MPC teacher
    /// labels its states, BC again on the aggregate.
    #[arg(long, default_value_t = 0)]
    pub dagger_rounds: usize,
    /// Episodes the policy flies per DAgger round.
    #[arg(long, default_value_t = 8)]
    pub dagger_episodes: usize,
    /// Label every n-th decision of a DAgger flight.
    #[arg(long, default_value_t = 4)]
    pub dagger_stride: usize,
    /// BC epochs over the aggregate after each DAgger round.
    #[arg(long, default_value_t = 2)]
    pub dagger_epochs: usize,
    /// σ of the exploration added to the policy's mean command in DAgger flights.
    #[arg(long, default_value_t = 0.1)]
    pub dagger_sigma: f32,
    /// PPO environment timesteps per seed.
    #[arg(long, default_value_t = 4096)]
    pub timesteps: u64,
    /// PPO rollouts at the start that train the critic alone (the policy stays the imitation
    /// result while the value function catches up); their steps count toward --timesteps.
    #[arg(long, default_value_t = 0)]
    pub critic_warmup_iters: u64,
    /// β of a KL penalty toward the policy the PPO phase started from (the imitation result,
    /// `<runs>/<method>-seed<k>/imitation.safetensors`): the PPO loss gains β·KL(π_θ ‖ π₀) over
    /// each minibatch's states. Needs an imitation phase (--teacher or --imitation-from).
    #[arg(long)]
    pub kl_to_start: Option<f64>,
    /// The KL anchor's weight per action component (force x, y, z, torque x, y, z;
    /// comma-separated): β·Σⱼ wⱼ·KLⱼ. `0,0,0,1,1,1` holds the torque commands, whose policy
    /// gradient is mostly noise, and leaves the force free. Needs --kl-to-start.
    #[arg(long, value_delimiter = ',')]
    pub kl_weights: Option<Vec<f64>>,
    /// The sensor-noise scale the PPO phase's curriculum starts from (the plant's: 0.2, ramping
    /// to 1.0 over 5·10⁵ timesteps, so a 10,240-step fine-tuning flies at ~0.22). 1.0: the
    /// PPO phase flies at the evaluation's noise throughout. The imitation phase is not changed.
    #[arg(long)]
    pub ppo_noise_start: Option<f32>,
    /// What trains the encoder in the PPO phase: `both` (policy and value losses, the paper's
    /// shared encoder), `policy-only` (the critic reads z detached) or `frozen` (neither; the
    /// update reuses the rollout's z).
    #[arg(long, default_value = "both")]
    pub encoder_training: String,
    /// Divide each reward by the running standard deviation of the discounted return (SB3
    /// VecNormalize's reward normalization), so the value target stays O(1).
    #[arg(long)]
    pub normalize_returns: bool,
    /// Every this many PPO iterations, split the encoder's gradient into its value and policy
    /// parts in the log (one extra backward pass; 0: never).
    #[arg(long, default_value_t = 10)]
    pub grad_split_every: u64,
    /// Every this many PPO iterations (and at the start and the end), fly the deterministic
    /// policy on --probe-episodes fixed plant episodes at full noise; written beside the log as
    /// `<method>-seed<k>.probe.csv`. 0: never.
    #[arg(long, default_value_t = 0)]
    pub probe_every: u64,
    /// Episodes of each probe.
    #[arg(long, default_value_t = 16)]
    pub probe_episodes: usize,
    /// PPO environments in parallel (the shipped runs': 2).
    #[arg(long)]
    pub ppo_envs: Option<usize>,
    /// PPO steps per environment per rollout (128).
    #[arg(long)]
    pub ppo_steps: Option<usize>,
    /// PPO epochs per rollout (2).
    #[arg(long)]
    pub ppo_epochs: Option<usize>,
    /// PPO minibatch size, samples (128).
    #[arg(long)]
    pub ppo_minibatch: Option<usize>,
    /// PPO learning rate at the start, annealed to 0 (1e-4).
    #[arg(long)]
    pub ppo_lr: Option<f64>,
    /// PPO's discount γ (the paper's 0.99: a 5 s horizon at 20 Hz, over which a collision
    /// costs only the progress it forgoes within those 5 s).
    #[arg(long)]
    pub ppo_gamma: Option<f32>,
    /// α_f (ours): the PPO phase's reward also charges this once on a collision or on leaving
    /// the workspace (`sim_harness::reward`). Off: the paper's equation (4), which charges a
    /// collision only the proximity penalty and the progress it forgoes.
    #[arg(long)]
    pub failure_penalty: Option<f32>,
    /// α_s (ours): the PPO phase's reward also pays this once on reaching the goal. Off: the
    /// paper's equation (4), under which the last 0.5 m of a success is worth 5 points, no more
    /// than any other 0.5 m of progress, so a policy that stops short loses almost nothing.
    #[arg(long)]
    pub success_bonus: Option<f32>,
    /// The actor's exploration σ at the PPO start, one value or one per action component
    /// (force x, y, z, torque x, y, z; comma-separated). The imitation's is 0.3 for each, ten
    /// times the spread of the clone's torque commands over the states it flies. A resumed run
    /// keeps its checkpoint's σ.
    #[arg(long, value_delimiter = ',')]
    pub ppo_init_std: Option<Vec<f32>>,
    /// Choose the weights to ship by flying them: each seed's final weights and the policy
    /// its PPO phase started from fly this many SIL episodes (detector unarmed, the
    /// evaluation's faults, on training seeds) and the most successful ships. 0: ship the seed
    /// with the best final training reward.
    #[arg(long, default_value_t = 0)]
    pub select_episodes: usize,
    /// Seeds (one run each).
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub seeds: Vec<u64>,
    /// Where the trained weights, manifest and logs go. The shipped files are rewritten only
    /// when this names their folder: `--out models/weights`.
    #[arg(long, default_value = "target/train-out")]
    pub out: PathBuf,
    /// Checkpoints and per-seed weights.
    #[arg(long, default_value = "target/train-runs")]
    pub runs: PathBuf,
    /// Start over even if a checkpoint exists.
    #[arg(long)]
    pub fresh: bool,
    /// Stop (after checkpointing) once this many PPO iterations of a seed are done in this call
    /// (to test resuming).
    #[arg(long)]
    pub stop_after: Option<u64>,
}

/// Side jobs.
#[derive(clap::Subcommand, Debug, Clone)]
pub enum Action {
    /// Fly the MPC teacher on privileged state and write its replay data.
    Teacher {
        /// Episodes.
        #[arg(long, default_value_t = 8)]
        episodes: usize,
        /// Keep every n-th decision.
        #[arg(long, default_value_t = 4)]
        stride: usize,
        /// Decisions per episode at most.
        #[arg(long, default_value_t = 2400)]
        max_steps: u32,
        /// σ of the command perturbation.
        #[arg(long, default_value_t = 0.2)]
        sigma: f32,
        /// Seed.
        #[arg(long, default_value_t = 11)]
        seed: u64,
        /// Output file.
        #[arg(long, default_value = "models/weights/teacher/mpc-teacher.json")]
        out: PathBuf,
        /// The teacher MPC's final approach: exponential (sac-cnn's teacher) or
        /// constant-deceleration (the SIL MPC's default, the PPO methods' teacher). Recorded in
        /// the file; DAgger labels with the same.
        #[arg(long, default_value = "exponential", value_parser = parse_approach)]
        approach: Approach,
    },
    /// Print "timesteps to 800 mean reward" of each log.
    Stats {
        /// Log files.
        logs: Vec<PathBuf>,
    },
    /// Write the Fig. 3-style convergence plot from the logs in a folder (<method>-seed<k>.csv).
    Plot {
        /// Folder of logs.
        #[arg(long, default_value = "models/weights/logs")]
        logs: PathBuf,
        /// Output PNG.
        #[arg(long, default_value = "docs/figures/fig3_convergence.png")]
        out: PathBuf,
    },
    /// Write the diagnostics figure of one PPO log: success (rollouts and probe), losses,
    /// explained variance, gradient norms per parameter group, KL and clip fraction, action σ.
    Diagnose {
        /// The log (`<method>-seed<k>.csv`); its probe log beside it is read if present.
        log: PathBuf,
        /// Output PNG (default: the log's path with `.diagnostics.png`).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Is the policy's collision rate perception-limited? The teacher MPC flies the same plant
    /// episodes avoiding the LiDAR returns, and again seeing only the policy's LiDAR grid
    /// (occupied 3.125 m cells), beside the policy's deterministic flights.
    Perception {
        /// The policy's weights.
        #[arg(long, default_value = "models/weights/ta-ppo.safetensors")]
        weights: PathBuf,
        /// Episodes per arm (the same reset seeds for each).
        #[arg(long, default_value_t = 48)]
        episodes: usize,
        /// Seed of the episodes' reset seeds.
        #[arg(long, default_value_t = 76)]
        seed: u64,
    },
    /// PPO end-to-end environment steps per second (rollout + update) with the small preset.
    Bench {
        /// Method, or comma-separated methods (one row each).
        #[arg(long, default_value = "ta-ppo")]
        method: String,
        /// PPO iterations to time (after one warm-up).
        #[arg(long, default_value_t = 2)]
        iterations: u64,
        /// Ways of training the encoder to time, comma-separated (both, policy-only, frozen):
        /// one row per method and way.
        #[arg(long, default_value = "both")]
        encoder_training: String,
        /// Also write the table into this Markdown file, between its
        /// `<!-- throughput-table:begin -->` and `<!-- throughput-table:end -->` markers
        /// (docs/training.md has them).
        #[arg(long)]
        write: Option<PathBuf>,
    },
}

fn preset(name: &str) -> Result<models::Preset> {
    match name {
        "small" => Ok(models::Preset::Small),
        "paper" => Ok(models::Preset::Paper),
        o => Err(TrainError::Config(format!(
            "--network `{o}` is not small or paper"
        ))),
    }
}

/// Parses a teacher approach's name (`aeronav train teacher`, `aeronav train-sac`).
pub(crate) fn parse_approach(s: &str) -> std::result::Result<Approach, String> {
    Approach::ALL
        .into_iter()
        .find(|a| a.name() == s)
        .ok_or_else(|| {
            let names: Vec<_> = Approach::ALL.iter().map(|a| a.name()).collect();
            format!("`{s}` is not one of {}", names.join(", "))
        })
}

/// Parses `--encoder-training`'s value.
fn parse_encoder_training(name: &str) -> Result<EncoderTraining> {
    EncoderTraining::parse(name).ok_or_else(|| {
        TrainError::Config(format!(
            "--encoder-training {name}: one of both, policy-only, frozen"
        ))
    })
}

fn method(name: &str) -> Result<Method> {
    Method::parse(name).map_err(|e| TrainError::Config(e.to_string()))
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let b = ProgressBar::new(len);
    b.set_style(
        ProgressStyle::with_template(&format!(
            "{{bar:40}} {{pos}}/{{len}} {what}  {{elapsed}} (eta {{eta}}) {{msg}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    b
}

/// A job's progress as indicatif bars, one per phase; lines print above the bar (plainly when
/// the output is not a terminal).
#[derive(Default)]
struct Bars(std::sync::Mutex<Option<ProgressBar>>);

impl Bars {
    fn with(&self, f: impl FnOnce(&ProgressBar)) {
        // A poisoned lock only means a panic elsewhere already ends the run; keep drawing.
        let guard = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(b) = guard.as_ref() {
            f(b);
        }
    }
}

impl Reporter for Bars {
    fn phase(&self, what: &str, total: u64, done: u64) {
        let b = bar(total, what);
        b.set_position(done);
        let mut guard = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(old) = guard.replace(b) {
            old.finish_and_clear();
        }
    }
    fn advance(&self, by: u64, message: &str) {
        self.with(|b| {
            b.inc(by);
            if !message.is_empty() {
                b.set_message(message.to_string());
            }
        });
    }
    fn position(&self, done: u64, message: &str) {
        self.with(|b| {
            b.set_position(done);
            b.set_message(message.to_string());
        });
    }
    fn end_phase(&self) {
        let mut guard = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(b) = guard.take() {
            b.finish_and_clear();
        }
    }
    fn line(&self, text: &str) {
        let guard = self.0.lock().unwrap_or_else(|e| e.into_inner());
        match guard.as_ref() {
            // A hidden bar (output not a terminal) prints nothing of its own.
            Some(b) if !b.is_hidden() => b.println(text),
            _ => println!("{text}"),
        }
    }
}

fn proximity(radius_m: Option<f32>, weight: Option<f32>) -> Option<ProximityWeight> {
    Some(ProximityWeight {
        radius_m: radius_m?,
        weight: weight?,
    })
}

/// The job the flags describe.
fn job(args: &TrainArgs, method: Method) -> Result<PpoJob> {
    Ok(PpoJob {
        method,
        preset: preset(&args.network)?,
        teacher: args.teacher.clone(),
        bc_epochs: args.bc_epochs,
        imitation_from: args.imitation_from.clone(),
        bc_standardize: args.bc_standardize,
        obs_norm: args.obs_norm,
        asymmetric_critic: args.asymmetric_critic,
        near_goal: proximity(args.bc_near_goal_m, args.bc_near_goal_weight),
        near_obstacle: proximity(args.bc_near_obstacle_m, args.bc_near_obstacle_weight),
        dagger_rounds: args.dagger_rounds,
        dagger_episodes: args.dagger_episodes,
        dagger_stride: args.dagger_stride,
        dagger_epochs: args.dagger_epochs,
        dagger_sigma: args.dagger_sigma,
        timesteps: args.timesteps,
        critic_warmup_iters: args.critic_warmup_iters,
        kl_to_start: args.kl_to_start,
        kl_weights: args.kl_weights.clone(),
        ppo_noise_start: args.ppo_noise_start,
        failure_penalty: args.failure_penalty,
        success_bonus: args.success_bonus,
        ppo_init_std: args.ppo_init_std.clone(),
        encoder_training: parse_encoder_training(&args.encoder_training)?,
        normalize_returns: args.normalize_returns,
        grad_split_every: args.grad_split_every,
        sizes: PpoSizes {
            n_envs: args.ppo_envs,
            n_steps: args.ppo_steps,
            n_epochs: args.ppo_epochs,
            minibatch_size: args.ppo_minibatch,
            learning_rate: args.ppo_lr,
            gamma: args.ppo_gamma,
        },
        probe_every: args.probe_every,
        probe_episodes: args.probe_episodes,
        select_episodes: args.select_episodes,
        seeds: args.seeds.clone(),
        out: args.out.clone(),
        runs: args.runs.clone(),
        fresh: args.fresh,
        stop_after: args.stop_after,
        run_record: aeronav::config_file::invocation_record(),
        // The code that trains: the binary's build commit (build.rs).
        commit: env!("AERONAV_BUILD_COMMIT").to_string(),
    })
}

/// Runs `aeronav train`.
pub fn run(args: &TrainArgs) -> Result<()> {
    match &args.action {
        Some(Action::Teacher {
            episodes,
            stride,
            max_steps,
            sigma,
            seed,
            out,
            approach,
        }) => run_teacher(
            &preset(&args.network)?,
            &TeacherConfig {
                episodes: *episodes,
                stride: *stride,
                max_steps: *max_steps,
                perturb_sigma: *sigma,
                seed: *seed,
                approach: *approach,
            },
            out,
        ),
        Some(Action::Stats { logs }) => {
            for l in logs {
                let c = read_curve(l)?;
                match timesteps_to(&c, REWARD_THRESHOLD) {
                    Some(t) => println!("{}: {t} timesteps to {REWARD_THRESHOLD}", l.display()),
                    None => println!(
                        "{}: never reached {REWARD_THRESHOLD} (best {:.1} in {} timesteps)",
                        l.display(),
                        c.iter()
                            .map(|x| x.1)
                            .filter(|r| r.is_finite())
                            .fold(f32::NAN, f32::max),
                        c.last().map(|x| x.0).unwrap_or(0)
                    ),
                }
            }
            Ok(())
        }
        Some(Action::Plot { logs, out }) => run_plot(logs, out),
        Some(Action::Perception {
            weights,
            episodes,
            seed,
        }) => run_perception(weights, *episodes, *seed),
        Some(Action::Diagnose { log, out }) => {
            let rows = read_log(log)?;
            let probe = log.with_extension("probe.csv");
            let probes = read_probe_log(&probe)?;
            let out = out
                .clone()
                .unwrap_or_else(|| log.with_extension("diagnostics.png"));
            let title = log
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("PPO run")
                .to_string();
            plot_diagnostics(&rows, &probes, &title, &out)?;
            println!(
                "wrote {} ({} log rows, {} probes)",
                out.display(),
                rows.len(),
                probes.len()
            );
            Ok(())
        }
        Some(Action::Bench {
            method: m,
            iterations,
            encoder_training,
            write,
        }) => {
            let methods = m.split(',').map(method).collect::<Result<Vec<_>>>()?;
            let ways = encoder_training
                .split(',')
                .map(parse_encoder_training)
                .collect::<Result<Vec<_>>>()?;
            let mut rows = Vec::with_capacity(methods.len() * ways.len());
            for (m, w) in methods
                .iter()
                .flat_map(|&m| ways.iter().map(move |&w| (m, w)))
            {
                let r = bench::measure(m, w, *iterations)?;
                let c = &r.cfg;
                println!(
                    "{} (encoder {}): {} env steps in {:.2} s = {:.1} env steps/s end to end (rollout + update; {} envs x {} steps, {} epochs, minibatch {} in {} gradient shard(s), {} rayon threads)",
                    m.name(),
                    w.name(),
                    r.steps,
                    r.secs,
                    r.steps_per_s(),
                    c.n_envs,
                    c.n_steps,
                    c.n_epochs,
                    c.minibatch_size,
                    c.grad_shards,
                    rayon::current_num_threads()
                );
                println!(
                    "  rollout {:.2} s ({:.0} %: plant {:.2} s, KL anchor {:.2} s), update {:.2} s ({:.0} %)",
                    r.rollout_s,
                    100.0 * r.rollout_s / r.secs,
                    r.plant_s,
                    r.anchor_s,
                    r.update_s,
                    100.0 * r.update_s / r.secs
                );
                rows.push(r);
            }
            match write {
                Some(path) => write_bench(path, &rows, *iterations, encoder_training),
                None => Ok(()),
            }
        }
        None => {
            let m = args
                .method
                .as_deref()
                .ok_or_else(|| TrainError::Config("--method is required".into()))?;
            match run_job(&job(args, method(m)?)?, &Bars::default())? {
                JobEnd::Shipped { .. } | JobEnd::Stopped { .. } => Ok(()),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        train: TrainArgs,
    }

    /// TRN-077: training writes its weights to a run folder unless `--out` names another: the
    /// shipped folder `models/weights` is rewritten only when it is given explicitly, for PPO and
    /// for SAC alike.
    #[test]
    fn trn_077_training_never_writes_the_shipped_folder_by_default() {
        let shipped = std::path::Path::new("models/weights");
        let ppo = Cli::parse_from(["aeronav", "--method", "ta-ppo"]).train;
        assert_ne!(ppo.out, shipped);
        assert!(ppo.out.starts_with("target"), "{}", ppo.out.display());
        let given = Cli::parse_from(["aeronav", "--method", "ta-ppo", "--out", "models/weights"]);
        assert_eq!(given.train.out, shipped);
        #[derive(Parser)]
        struct Sac {
            #[command(flatten)]
            sac: crate::train_sac::TrainSacArgs,
        }
        let sac = Sac::parse_from(["aeronav"]).sac;
        assert_ne!(sac.out, shipped);
        assert!(sac.out.starts_with("target"), "{}", sac.out.display());
    }
}
