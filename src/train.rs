//! `aeronav train`: PPO for TA-PPO, its ablations and PPO-CNN on the plant (behaviour-cloning
//! warm start from the MPC teacher, then PPO fine-tuning), with CSV logs, resumable
//! checkpoints, shipped weights and manifests; plus the teacher data, the convergence
//! figures and the throughput benchmark. See docs/training.md.

use std::path::{Path, PathBuf};
use std::time::Instant;

use ::train::dagger::{self, DaggerConfig};
use ::train::imitation_record::ImitationRecord;
use ::train::methods::{agent_config, plant_ppo_config};
use ::train::plant::{sil_nav_config as gnc_nav_default, AgentNet, PlantEnv};
use ::train::ppo::{checkpoint, Ppo};
use ::train::report::{
    plot_convergence, read_curve, timesteps_to, write_log, Curve, REWARD_THRESHOLD,
};
use ::train::select::{self, Candidate, Stage};
use ::train::teacher::{self, Approach, BcConfig, ProximityWeight, TeacherConfig, TeacherData};
use ::train::{Result, TrainError};
use indicatif::{ProgressBar, ProgressStyle};
use models::obs_norm::ObsNormConfig;
use sim_harness::sil::{Method, SilConfig};
use sim_harness::EnvConfig;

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
    /// Network preset (small or paper).
    #[arg(long, default_value = "small")]
    pub preset: String,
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
    /// The sensor-noise scale the PPO phase's curriculum starts from (the plant's: 0.2, ramping
    /// to 1.0 over 5·10⁵ timesteps, so a 10,240-step fine-tuning flies at ~0.22). 1.0: the
    /// PPO phase flies at the evaluation's noise throughout. The imitation phase is not changed.
    #[arg(long)]
    pub ppo_noise_start: Option<f32>,
    /// Choose the weights to ship by flying them: each seed's final weights and the policy
    /// its PPO phase started from fly this many SIL episodes (detector unarmed, the
    /// evaluation's faults, on training seeds) and the most successful ships. 0: ship the seed
    /// with the best final training reward.
    #[arg(long, default_value_t = 0)]
    pub select_episodes: usize,
    /// Seeds (one run each).
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub seeds: Vec<u64>,
    /// Where the shipped weights, manifest and logs go.
    #[arg(long, default_value = "models/weights")]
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
        /// The teacher MPC's final approach: exponential (the teacher of every policy shipped
        /// before 2026-12-20, so their manifests' commands reproduce them) or
        /// constant-deceleration (the SIL MPC's default since). Recorded in the file; DAgger
        /// labels with the same.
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
    /// PPO end-to-end environment steps per second (rollout + update) with the small preset.
    Bench {
        /// Method, or comma-separated methods (one row each).
        #[arg(long, default_value = "ta-ppo")]
        method: String,
        /// PPO iterations to time (after one warm-up).
        #[arg(long, default_value_t = 2)]
        iterations: u64,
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
            "preset `{o}` is not small or paper"
        ))),
    }
}

fn env_for(p: models::Preset) -> EnvConfig {
    match p {
        models::Preset::Paper => EnvConfig {
            sensors: sim_harness::SensorConfig::paper(),
            ..EnvConfig::train()
        },
        _ => EnvConfig::train(),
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

/// The PPO phase's plant: `env` with its curriculum starting at `noise_start` if given.
fn ppo_env_for(env: &EnvConfig, noise_start: Option<f32>) -> Result<EnvConfig> {
    let mut e = env.clone();
    if let Some(s) = noise_start {
        if !(0.0..=1.0).contains(&s) {
            return Err(TrainError::Config(format!(
                "--ppo-noise-start {s}: a noise scale lies in [0, 1]"
            )));
        }
        e.curriculum.start_scale = s;
    }
    Ok(e)
}

fn make_envs(cfg: &EnvConfig, n: usize) -> Result<Vec<PlantEnv>> {
    (0..n)
        .map(|_| PlantEnv::new(cfg.clone(), gnc_nav_default()))
        .collect()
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
            &preset(&args.preset)?,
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
        Some(Action::Bench {
            method: m,
            iterations,
            write,
        }) => {
            let methods = m.split(',').map(method).collect::<Result<Vec<_>>>()?;
            let mut rows = Vec::with_capacity(methods.len());
            for m in methods {
                rows.push(run_bench(m, *iterations)?);
            }
            match write {
                Some(path) => write_bench(path, &rows, *iterations),
                None => Ok(()),
            }
        }
        None => {
            let m = args
                .method
                .as_deref()
                .ok_or_else(|| TrainError::Config("--method is required".into()))?;
            run_method(args, method(m)?)
        }
    }
}

fn run_teacher(p: &models::Preset, cfg: &TeacherConfig, out: &Path) -> Result<()> {
    let env = env_for(*p);
    let b = bar(cfg.episodes as u64, "teacher episodes");
    let t0 = Instant::now();
    let data = teacher::collect(&env, cfg, &|ep| {
        b.inc(1);
        b.set_message(format!(
            "last: return {:.0}, success {}",
            ep.ret, ep.success
        ));
    })?;
    b.finish_and_clear();
    if let Some(d) = out.parent() {
        std::fs::create_dir_all(d).map_err(|e| TrainError::Io {
            path: d.display().to_string(),
            reason: e.to_string(),
        })?;
    }
    data.save(out)?;
    let steps: usize = data.episodes.iter().map(|e| e.flown.len() / 6).sum();
    let succ = data.episodes.iter().filter(|e| e.success).count();
    let mean_ret =
        data.episodes.iter().map(|e| e.ret).sum::<f64>() / data.episodes.len().max(1) as f64;
    println!(
        "{} episodes, {steps} decisions flown, {} labelled samples, teacher success {succ}/{}, mean return {mean_ret:.1}, {:.1} s -> {}",
        data.episodes.len(),
        data.samples(),
        data.episodes.len(),
        t0.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}

fn run_plot(logs: &Path, out: &Path) -> Result<()> {
    let mut by_method: std::collections::BTreeMap<String, Vec<Curve>> = Default::default();
    let rd = std::fs::read_dir(logs).map_err(|e| TrainError::Io {
        path: logs.display().to_string(),
        reason: e.to_string(),
    })?;
    let mut files: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    files.sort();
    for f in files {
        let Some(stem) = f.file_stem().and_then(|s| s.to_str()) else {
            continue;
        };
        let Some((m, _)) = stem.rsplit_once("-seed") else {
            continue;
        };
        by_method
            .entry(m.to_string())
            .or_default()
            .push(read_curve(&f)?);
    }
    let methods: Vec<(String, Vec<Curve>)> = by_method.into_iter().collect();
    plot_convergence(&methods, out)?;
    for (m, c) in &methods {
        println!("{m}: {} seeds", c.len());
    }
    println!("wrote {}", out.display());
    Ok(())
}

/// The PPO settings of a training run: the plant's, with this run's budget and warm-up.
fn run_ppo_config(args: &TrainArgs, seed: u64, recurrent: bool) -> ::train::ppo::PpoConfig {
    ::train::ppo::PpoConfig {
        critic_warmup_iters: args.critic_warmup_iters,
        kl_to_start: args.kl_to_start,
        ..plant_ppo_config(args.timesteps, seed, recurrent)
    }
}

/// One method's throughput figures.
struct BenchRow {
    method: &'static str,
    steps: u64,
    secs: f64,
    rollout_s: f64,
    update_s: f64,
    cfg: ::train::ppo::PpoConfig,
}

fn run_bench(m: Method, iterations: u64) -> Result<BenchRow> {
    let cfg = agent_config(m, models::Preset::Small)?;
    let agent = models::Agent::new(&cfg, 1)?;
    let ppo_cfg = plant_ppo_config(1 << 40, 1, cfg.actor_critic.use_lstm);
    let env = EnvConfig::train();
    let mut ppo = Ppo::new(
        ppo_cfg.clone(),
        AgentNet::new(agent)?,
        make_envs(&env, ppo_cfg.n_envs)?,
    )?;
    ppo.iterate()?;
    let t0 = Instant::now();
    let start = ppo.timesteps();
    let (mut rollout_s, mut update_s) = (0.0, 0.0);
    for _ in 0..iterations {
        ppo.iterate()?;
        rollout_s += ppo.last_stats().rollout_s;
        update_s += ppo.last_stats().update_s;
    }
    let steps = ppo.timesteps() - start;
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "{}: {steps} env steps in {secs:.2} s = {:.1} env steps/s end to end (rollout + update; {} envs x {} steps, {} epochs, minibatch {} in {} gradient shard(s), {} rayon threads)",
        m.name(),
        steps as f64 / secs,
        ppo_cfg.n_envs,
        ppo_cfg.n_steps,
        ppo_cfg.n_epochs,
        ppo_cfg.minibatch_size,
        ppo_cfg.grad_shards,
        rayon::current_num_threads()
    );
    println!(
        "  rollout {rollout_s:.2} s ({:.0} %), update {update_s:.2} s ({:.0} %)",
        100.0 * rollout_s / secs,
        100.0 * update_s / secs
    );
    Ok(BenchRow {
        method: m.name(),
        steps,
        secs,
        rollout_s,
        update_s,
        cfg: ppo_cfg,
    })
}

/// The throughput table, with the machine, commit, time and command, into `path`'s markers.
fn write_bench(path: &Path, rows: &[BenchRow], iterations: u64) -> Result<()> {
    let io = |e: std::io::Error| TrainError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let methods: Vec<&str> = rows.iter().map(|r| r.method).collect();
    let mut table = format!(
        "Run: `cargo run --release -- train bench --method {} --iterations {iterations} --write {}` \
         at {}, commit {}; {}.\n\n\
         | method | env steps | s | env steps/s | rollout s | update s | rollout | update |\n\
         |---|---:|---:|---:|---:|---:|---|---|\n",
        methods.join(","),
        path.display(),
        crate::paper::utc_now(),
        env!("AERONAV_BUILD_COMMIT"),
        crate::paper::machine(),
    );
    for r in rows {
        let c = &r.cfg;
        table.push_str(&format!(
            "| {} | {} | {:.2} | **{:.1}** | {:.2} | {:.2} | {} envs × {} steps | {} epochs, minibatch {} (sequences of {}) in {} shard(s) |\n",
            r.method,
            r.steps,
            r.secs,
            r.steps as f64 / r.secs,
            r.rollout_s,
            r.update_s,
            c.n_envs,
            c.n_steps,
            c.n_epochs,
            c.minibatch_size,
            c.seq_len,
            c.grad_shards,
        ));
    }
    let doc = std::fs::read_to_string(path).map_err(io)?;
    let new =
        models::doc_table::splice_marked(&doc, "throughput-table", &table).ok_or_else(|| {
            TrainError::Config(format!(
            "{} has no <!-- throughput-table:begin --> ... <!-- throughput-table:end --> markers",
            path.display()
        ))
        })?;
    std::fs::write(path, new).map_err(io)?;
    println!("wrote {}", path.display());
    Ok(())
}

/// Copies the encoder and actor parameters of the imitation result at `path` into `net`; every
/// one must exist there with the same shape (the same encoder family).
fn adopt_imitation(net: &AgentNet, path: &Path) -> Result<usize> {
    let src = models::Agent::load(path)?;
    // The statistics are part of what the encoder reads: a clone fitted on normalized inputs
    // flown on raw ones (or the reverse) would see inputs it was never trained on.
    let (want, found) = (net.agent().config().obs_norm, src.config().obs_norm);
    if want != found {
        return Err(TrainError::Config(format!(
            "{}: input normalization {found:?}, this run's is {want:?} (--obs-norm must match the imitation's)",
            path.display()
        )));
    }
    let mut n = 0;
    for (name, var) in net.agent().store().vars() {
        if !["vit.", "cnn.", "actor.", "obs_norm."]
            .iter()
            .any(|p| name.starts_with(p))
        {
            continue;
        }
        let from = src.store().vars().get(name).ok_or_else(|| {
            TrainError::Config(format!(
                "{}: no `{name}` (another encoder family?)",
                path.display()
            ))
        })?;
        if from.as_tensor().dims() != var.as_tensor().dims() {
            return Err(TrainError::Config(format!(
                "{}: `{name}` has shape {:?}, expected {:?}",
                path.display(),
                from.as_tensor().dims(),
                var.as_tensor().dims()
            )));
        }
        var.set(from.as_tensor())?;
        n += 1;
    }
    Ok(n)
}

/// Writes a manifest as pretty JSON with a final newline.
fn write_manifest(path: &Path, manifest: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(manifest)
        .map_err(|e| TrainError::Checkpoint(e.to_string()))?;
    std::fs::write(path, text + "\n").map_err(|e| TrainError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}

fn near_goal(args: &TrainArgs) -> Option<ProximityWeight> {
    Some(ProximityWeight {
        radius_m: args.bc_near_goal_m?,
        weight: args.bc_near_goal_weight?,
    })
}

fn near_obstacle(args: &TrainArgs) -> Option<ProximityWeight> {
    Some(ProximityWeight {
        radius_m: args.bc_near_obstacle_m?,
        weight: args.bc_near_obstacle_weight?,
    })
}

fn dagger_config(args: &TrainArgs, seed: u64, teacher_approach: Approach) -> DaggerConfig {
    DaggerConfig {
        rounds: args.dagger_rounds,
        episodes: args.dagger_episodes,
        stride: args.dagger_stride,
        max_steps: 2400,
        explore_sigma: args.dagger_sigma,
        bc_epochs: args.dagger_epochs,
        seed: seed ^ 0xDA66E5,
        teacher_approach,
    }
}

fn run_method(args: &TrainArgs, m: Method) -> Result<()> {
    let t_start = Instant::now();
    let p = preset(&args.preset)?;
    let mut cfg = agent_config(m, p)?;
    if args.obs_norm {
        cfg.obs_norm = Some(ObsNormConfig::standard());
    }
    let env = env_for(p);
    let ppo_env = ppo_env_for(&env, args.ppo_noise_start)?;
    let bc_cfg = |seed| BcConfig {
        epochs: args.bc_epochs,
        batch: 64,
        learning_rate: 1e-3,
        post_bc_std: 0.3,
        seed,
        standardize: args.bc_standardize,
        near_goal: near_goal(args),
        near_obstacle: near_obstacle(args),
    };
    // The teacher file, read once: its replay for BC, its approach for DAgger's labels (without
    // a teacher there is no DAgger and the approach is moot).
    let teacher_data = args.teacher.as_deref().map(TeacherData::load).transpose()?;
    let teacher_approach = teacher_data
        .as_ref()
        .map_or(teacher::legacy_approach(), |d| d.cfg.approach);
    let mut samples = None;
    let mut bc_samples = 0usize;
    let mut dagger_log: Vec<serde_json::Value> = Vec::new();
    let mut resumed_seeds: Vec<u64> = Vec::new();
    // Wall time of every seed's imitation phase, a resumed seed's from its record.
    let mut imitation_wall_s = 0.0f64;
    let logs_dir = args.out.join("logs");
    let mut finals: Vec<SeedRun> = Vec::new();
    for &seed in &args.seeds {
        let run_dir = args.runs.join(format!("{}-seed{seed}", m.name()));
        let ckpt = run_dir.join("checkpoint");
        let log_path = logs_dir.join(format!("{}-seed{seed}.csv", m.name()));
        let ppo_cfg = run_ppo_config(args, seed, cfg.actor_critic.use_lstm);
        let mut ppo = if checkpoint::exists(&ckpt) && !args.fresh {
            println!("{} seed {seed}: resuming from {}", m.name(), ckpt.display());
            resumed_seeds.push(seed);
            // The imitation phase is not flown again: its record keeps what it did.
            if let Some(rec) = ImitationRecord::load(&run_dir, seed)? {
                imitation_wall_s += rec.wall_s;
                bc_samples = bc_samples.max(rec.bc_samples);
                dagger_log.extend(rec.dagger_rounds_log);
            }
            // A run folder older than the PPO start's file: with --imitation-from the start is
            // rebuilt exactly as a fresh run builds it (the seed's agent, the adopted tensors).
            let kept = run_dir.join(PPO_START_FILE).is_file();
            if let (Some(src), false) = (&args.imitation_from, kept) {
                let start = AgentNet::new(models::Agent::new(&cfg, seed)?)?;
                adopt_imitation(&start, src)?;
                keep_ppo_start(&start, &run_dir)?;
            }
            let net = AgentNet::new(models::Agent::new(&cfg, seed)?)?;
            checkpoint::load(&ckpt, net, make_envs(&ppo_env, ppo_cfg.n_envs)?)?
        } else {
            let agent = models::Agent::new(&cfg, seed)?;
            let net = AgentNet::new(agent)?;
            if let Some(src) = &args.imitation_from {
                let n = adopt_imitation(&net, src)?;
                println!(
                    "{} seed {seed}: encoder and actor ({n} tensors) from {}",
                    m.name(),
                    src.display()
                );
                keep_ppo_start(&net, &run_dir)?;
            } else if let Some(data) = &teacher_data {
                if samples.is_none() {
                    println!(
                        "replaying {} teacher episodes ({} samples) ...",
                        data.episodes.len(),
                        data.samples()
                    );
                    samples = Some(teacher::replay(&env, gnc_nav_default(), data)?);
                }
                let s = samples.as_deref().unwrap_or(&[]);
                bc_samples = bc_samples.max(s.len());
                let imitation_started = Instant::now();
                let seed_log_start = dagger_log.len();
                let b = bar(args.bc_epochs as u64, "BC epochs");
                let loss = teacher::behaviour_clone(&net, s, &bc_cfg(seed), &|_, l| {
                    b.inc(1);
                    b.set_message(format!("mse {l:.4}"));
                })?;
                b.finish_and_clear();
                println!(
                    "{} seed {seed}: behaviour cloning on {} samples, final mse {loss:.4}",
                    m.name(),
                    s.len()
                );
                if let Some(n) = near_goal(args) {
                    let k = s
                        .iter()
                        .filter(|x| teacher::is_near_goal(x, n.radius_m))
                        .count();
                    println!(
                        "{} seed {seed}: {k} of {} samples within {} m of the goal weigh {}",
                        m.name(),
                        s.len(),
                        n.radius_m,
                        n.weight
                    );
                }
                if let Some(n) = near_obstacle(args) {
                    let k = s
                        .iter()
                        .filter(|x| teacher::is_near_obstacle(x, n.radius_m))
                        .count();
                    println!(
                        "{} seed {seed}: {k} of {} samples with a LiDAR return within {} m weigh {}",
                        m.name(),
                        s.len(),
                        n.radius_m,
                        n.weight
                    );
                }
                let dcfg = dagger_config(args, seed, teacher_approach);
                let mut data = s.to_vec();
                for r in 0..dcfg.rounds {
                    let t0 = Instant::now();
                    let (_, new, st) = dagger::fly_round(&env, gnc_nav_default(), &net, &dcfg, r)?;
                    data.extend(new);
                    let b = bar(dcfg.bc_epochs as u64, "BC epochs");
                    let bc = BcConfig {
                        epochs: dcfg.bc_epochs,
                        ..bc_cfg(seed.wrapping_mul(1000).wrapping_add(r as u64 + 1))
                    };
                    let loss = teacher::behaviour_clone(&net, &data, &bc, &|_, l| {
                        b.inc(1);
                        b.set_message(format!("mse {l:.4}"));
                    })?;
                    b.finish_and_clear();
                    println!(
                        "{} seed {seed}: DAgger round {r}: policy success {}/{} (collided {}, left {}), final distance {:.1} m, mean return {:.1}, {} decisions, +{} labels -> {} samples, mse {loss:.4}, {:.0} s",
                        m.name(),
                        st.successes,
                        st.episodes,
                        st.collisions,
                        st.out_of_workspace,
                        st.mean_final_distance_m,
                        st.mean_return,
                        st.decisions,
                        st.labels,
                        data.len(),
                        t0.elapsed().as_secs_f64()
                    );
                    dagger_log.push(serde_json::json!({
                        "seed": seed, "round": r, "successes": st.successes, "episodes": st.episodes,
                        "mean_return": st.mean_return, "decisions": st.decisions,
                        "collisions": st.collisions, "out_of_workspace": st.out_of_workspace,
                        "mean_final_distance_m": st.mean_final_distance_m,
                        "labels": st.labels, "samples": data.len(), "bc_mse": loss,
                        "near_goal_samples": near_goal(args).map(|n| data.iter().filter(|x| teacher::is_near_goal(x, n.radius_m)).count()),
                        "near_obstacle_samples": near_obstacle(args).map(|n| data.iter().filter(|x| teacher::is_near_obstacle(x, n.radius_m)).count()),
                    }));
                }
                bc_samples = bc_samples.max(data.len());
                keep_ppo_start(&net, &run_dir)?;
                let wall_s = imitation_started.elapsed().as_secs_f64();
                imitation_wall_s += wall_s;
                ImitationRecord {
                    seed,
                    bc_samples: data.len(),
                    dagger_rounds_log: dagger_log[seed_log_start..].to_vec(),
                    wall_s,
                }
                .save(&run_dir)?;
            }
            Ppo::new(ppo_cfg.clone(), net, make_envs(&ppo_env, ppo_cfg.n_envs)?)?
        };
        // π₀ of the KL penalty: the PPO start kept in the run folder, fresh or resumed alike.
        if ppo_cfg.kl_to_start.is_some() {
            let start = run_dir.join(PPO_START_FILE);
            if !start.is_file() {
                return Err(TrainError::Config(format!(
                    "--kl-to-start needs the PPO start {} (an imitation phase: --teacher or \
                     --imitation-from)",
                    start.display()
                )));
            }
            ppo = ppo.with_anchor(AgentNet::new(models::Agent::load(&start)?)?)?;
        }
        if let Some(data) = &teacher_data {
            if bc_samples == 0 {
                bc_samples = data.samples();
            }
        }
        let b = bar(args.timesteps, "timesteps");
        b.set_position(ppo.timesteps());
        let mut done_here = 0u64;
        // A run of 0 PPO timesteps (BC/DAgger only) still leaves its (empty) log.
        write_log(&log_path, ppo.rows())?;
        while !ppo.finished() {
            let row = ppo.iterate()?;
            b.set_position(row.timesteps);
            let kl0 = ppo_cfg
                .kl_to_start
                .map(|_| format!(" kl0 {:.4}", ppo.last_stats().kl_to_start))
                .unwrap_or_default();
            b.set_message(format!(
                "R20 {:.1} succ {:.2} kl {:.4}{kl0} {:.0} steps/s",
                row.mean_reward_20, row.success_rate_20, row.approx_kl, row.steps_per_s
            ));
            write_log(&log_path, ppo.rows())?;
            checkpoint::save(&ppo, &ckpt)?;
            done_here += 1;
            if args.stop_after.is_some_and(|s| done_here >= s) && !ppo.finished() {
                b.abandon();
                println!("stopped after {done_here} iterations; resume with the same command");
                return Ok(());
            }
        }
        b.finish_and_clear();
        let final_path = run_dir.join("final.safetensors");
        std::fs::create_dir_all(&run_dir).map_err(|e| TrainError::Io {
            path: run_dir.display().to_string(),
            reason: e.to_string(),
        })?;
        ppo.net().agent().save(&final_path)?;
        let last = ppo
            .rows()
            .last()
            .map(|r| r.mean_reward_20)
            .unwrap_or(f32::NAN);
        println!(
            "{} seed {seed}: done, final mean reward (20) {last:.1}",
            m.name()
        );
        finals.push((seed, last, final_path, log_path));
    }
    let shipped = choose_shipped(args, m, &env, &finals)?;
    let best = &shipped.run;
    let weights = m.weights_path(&args.out);
    std::fs::copy(&shipped.weights, &weights).map_err(|e| TrainError::Io {
        path: weights.display().to_string(),
        reason: e.to_string(),
    })?;
    let curve = read_curve(&best.3)?;
    let manifest = serde_json::json!({
        "method": m.name(),
        "preset": args.preset,
        "config": serde_json::from_str::<serde_json::Value>(&cfg.to_json()).unwrap_or_default(),
        "bc_samples": bc_samples,
        "bc_epochs": args.bc_epochs,
        "bc_standardize": args.bc_standardize,
        "bc_near_goal": near_goal(args),
        "bc_near_obstacle": near_obstacle(args),
        "imitation_from": args.imitation_from.as_ref().map(|p| p.display().to_string()),
        // Without a teacher file there is no DAgger (and no approach to label with): null,
        // rather than a default approach that no round used.
        "dagger": teacher_data.is_some().then(|| dagger_config(args, best.0, teacher_approach)),
        "dagger_rounds_log": dagger_log,
        "timesteps": args.timesteps,
        "seeds": args.seeds,
        "shipped_seed": best.0,
        "shipped_stage": shipped.stage.name(),
        "selection": shipped.selection,
        "final_mean_reward_20": if best.1.is_finite() { serde_json::json!(best.1) } else { serde_json::Value::Null },
        "ppo": run_ppo_config(args, best.0, cfg.actor_critic.use_lstm),
        "ppo_curriculum": {
            "start_scale": ppo_env.curriculum.start_scale,
            "end_scale": ppo_env.curriculum.end_scale,
            "ramp_timesteps": ppo_env.curriculum.ramp_timesteps,
        },
        // The code that trained: the binary's build commit, not the tree's HEAD at the end of
        // a run that may outlive several commits (build.rs).
        "commit": env!("AERONAV_BUILD_COMMIT"),
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "timesteps_to_800": timesteps_to(&curve, REWARD_THRESHOLD),
        // This invocation's wall time; a resumed seed's earlier part is not in it.
        "train_wall_s": t_start.elapsed().as_secs_f64(),
        "imitation_wall_s": imitation_wall_s,
        "resumed_seeds": resumed_seeds,
        "log": best.3.display().to_string(),
        "logs": finals.iter().map(|f| f.3.display().to_string()).collect::<Vec<_>>(),
    });
    let mp = args.out.join(format!("{}.manifest.json", m.name()));
    write_manifest(&mp, &manifest)?;
    println!("wrote {} and {}", weights.display(), mp.display());
    if m == Method::TaPpo {
        write_without_fdrm(&shipped.weights, p, &args.out, manifest)?;
    }
    Ok(())
}

/// The policy a seed's PPO phase started from, in its run folder.
const PPO_START_FILE: &str = "imitation.safetensors";

/// Keeps `net`, the policy before PPO, in `run_dir`: it shows what fine-tuning changed, and it
/// is a candidate of `--select-episodes`.
fn keep_ppo_start(net: &AgentNet, run_dir: &Path) -> Result<()> {
    std::fs::create_dir_all(run_dir).map_err(|e| TrainError::Io {
        path: run_dir.display().to_string(),
        reason: e.to_string(),
    })?;
    net.agent().save(&run_dir.join(PPO_START_FILE))?;
    Ok(())
}

/// A seed's finished run: (seed, final mean training reward, final weights, log).
type SeedRun = (u64, f32, PathBuf, PathBuf);

/// The weights that ship and why.
struct Shipped {
    /// The seed they come from.
    run: SeedRun,
    /// Which of its weights.
    stage: Stage,
    /// The file.
    weights: PathBuf,
    /// The selection flights (`null` without `--select-episodes`).
    selection: serde_json::Value,
}

/// Without `--select-episodes`, the seed with the best final training reward; with it, the
/// candidate that flies best (`train::select`): every seed's final weights and the policy its
/// PPO phase started from, where the run folder keeps it.
fn choose_shipped(
    args: &TrainArgs,
    m: Method,
    env: &EnvConfig,
    finals: &[SeedRun],
) -> Result<Shipped> {
    let by_reward = finals
        .iter()
        .max_by(|a, b| {
            let k = |x: f32| if x.is_finite() { x } else { f32::NEG_INFINITY };
            k(a.1).total_cmp(&k(b.1))
        })
        .ok_or_else(|| TrainError::Config("no seeds".into()))?;
    let n = args.select_episodes;
    if n == 0 {
        return Ok(Shipped {
            run: by_reward.clone(),
            stage: Stage::Final,
            weights: by_reward.2.clone(),
            selection: serde_json::Value::Null,
        });
    }
    let mut candidates: Vec<Candidate> = finals
        .iter()
        .map(|f| Candidate {
            seed: f.0,
            stage: Stage::Final,
            weights: f.2.clone(),
            final_reward: f.1,
        })
        .collect();
    // With --imitation-from every seed starts from the same encoder and actor (only the critic
    // differs, and it never flies), so the first seed's start stands for all of them.
    let starts = if args.imitation_from.is_some() {
        &finals[..1]
    } else {
        finals
    };
    for f in starts {
        let w = f.2.with_file_name(PPO_START_FILE);
        if w.is_file() {
            // No training reward of its own: a tie goes to the fine-tuned weights.
            candidates.push(Candidate {
                seed: f.0,
                stage: Stage::PpoStart,
                weights: w,
                final_reward: f32::NAN,
            });
        }
    }
    let sil = SilConfig::evaluation(env.clone());
    let b = bar((candidates.len() * n) as u64, "selection episodes");
    let mut scores = Vec::with_capacity(candidates.len());
    for c in &candidates {
        let scratch = args.runs.join("select").join(format!(
            "{}-seed{}-{}",
            m.name(),
            c.seed,
            c.stage.name()
        ));
        let s = select::fly_candidate(m, &c.weights, &sil, &scratch, n, &|| b.inc(1))?;
        let line = format!(
            "{} seed {} {}: {}/{} successes, {} collisions",
            m.name(),
            c.seed,
            c.stage.name(),
            s.successes,
            s.episodes,
            s.collisions
        );
        // A hidden bar (output not a terminal) prints nothing of its own.
        if b.is_hidden() {
            println!("{line}");
        } else {
            b.println(line);
        }
        scores.push(s);
    }
    b.finish_and_clear();
    let i = select::choose(&candidates, &scores)
        .ok_or_else(|| TrainError::Config("no candidate to select".into()))?;
    let chosen = &candidates[i];
    let run = finals
        .iter()
        .find(|f| f.0 == chosen.seed)
        .cloned()
        .ok_or_else(|| TrainError::Config("the chosen seed has no run".into()))?;
    println!(
        "shipping {} seed {} {} ({}/{} selection successes)",
        m.name(),
        chosen.seed,
        chosen.stage.name(),
        scores[i].successes,
        n
    );
    let selection = select::selection_record(
        n,
        "SIL, detector unarmed, evaluation faults",
        &candidates,
        &scores,
    );
    Ok(Shipped {
        run,
        stage: chosen.stage,
        weights: chosen.weights.clone(),
        selection,
    })
}

/// Table II's "w/o FDRM" row as the cleanest ablation: the very policy `ta-ppo` trained
/// (encoder, actor, critic; the VAE takes no part in the PPO loss, so training
/// `ta-ppo-no-fdrm` on its own gives these same parameters bit for bit), flown without the
/// fault module. Any difference in the campaign is then the detector's.
fn write_without_fdrm(
    trained: &Path,
    p: models::Preset,
    out: &Path,
    mut manifest: serde_json::Value,
) -> Result<()> {
    let full = models::Agent::load(trained)?;
    let cfg = models::AgentConfig {
        obs_norm: full.config().obs_norm,
        ..agent_config(Method::TaPpoNoFdrm, p)?
    };
    let bare = models::Agent::new(&cfg, 0)?;
    for (name, var) in bare.store().vars() {
        let src = full.store().vars().get(name).ok_or_else(|| {
            TrainError::Config(format!("{name}: not in the trained ta-ppo weights"))
        })?;
        var.set(src.as_tensor())?;
    }
    let m = Method::TaPpoNoFdrm;
    let weights = m.weights_path(out);
    bare.save(&weights)?;
    manifest["method"] = serde_json::json!(m.name());
    manifest["config"] =
        serde_json::from_str::<serde_json::Value>(&cfg.to_json()).unwrap_or_default();
    manifest["derived_from"] = serde_json::json!(
        "ta-ppo: the same trained encoder, actor and critic without the VAE (written by the ta-ppo training command)"
    );
    let mp = out.join(format!("{}.manifest.json", m.name()));
    write_manifest(&mp, &manifest)?;
    println!("wrote {} and {}", weights.display(), mp.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ::train::ppo::TrainEnv;

    /// TRN-039: `--ppo-noise-start` moves only the PPO phase's curriculum start (the end and the
    /// ramp stay the plant's) and refuses a scale outside [0, 1]; without it the plant's
    /// curriculum is kept.
    #[test]
    fn trn_039_ppo_noise_start_sets_the_ppo_curriculum_start_only() {
        let env = env_for(models::Preset::Small);
        assert_eq!(ppo_env_for(&env, None).unwrap(), env);
        let full = ppo_env_for(&env, Some(1.0)).unwrap();
        assert_eq!(full.curriculum.start_scale, 1.0);
        assert_eq!(full.curriculum.end_scale, env.curriculum.end_scale);
        assert_eq!(
            full.curriculum.ramp_timesteps,
            env.curriculum.ramp_timesteps
        );
        assert_eq!(full.curriculum.noise_scale(10_240), 1.0);
        assert!(env.curriculum.noise_scale(10_240) < 0.22);
        for bad in [1.5, -0.1, f32::NAN] {
            assert!(ppo_env_for(&env, Some(bad)).is_err(), "{bad}");
        }
    }

    /// TRN-040: the plant's identity, which a PPO checkpoint records, is its curriculum, so a
    /// resume with another `--ppo-noise-start` is refused; a checkpoint from before the record
    /// reads as the default start.
    #[test]
    fn trn_040_the_plant_identity_is_its_curriculum() {
        let env = env_for(models::Preset::Small);
        let plant = |cfg: &EnvConfig| PlantEnv::new(cfg.clone(), gnc_nav_default()).unwrap();
        let default = plant(&env);
        let full = plant(&ppo_env_for(&env, Some(1.0)).unwrap());
        assert_ne!(default.identity(), full.identity());
        assert!(
            full.identity().contains("start_scale=1 "),
            "{}",
            full.identity()
        );
        assert_eq!(full.legacy_identity(), default.identity());
        assert_eq!(default.legacy_identity(), default.identity());
        let near = plant(&ppo_env_for(&env, Some(0.2 + f32::EPSILON)).unwrap());
        assert_ne!(near.identity(), default.identity());
    }

    /// TRN-067: `--imitation-from` carries the input statistics with the encoder, and refuses
    /// an imitation whose input normalization differs from the run's (either way round).
    #[test]
    fn trn_067_imitation_from_carries_and_checks_the_input_statistics() {
        let plain_cfg = agent_config(Method::PpoCnn, models::Preset::Small).unwrap();
        let normed_cfg = models::AgentConfig {
            obs_norm: Some(ObsNormConfig::standard()),
            ..plain_cfg.clone()
        };
        let dir = std::env::temp_dir().join(format!("aeronav-trn067-cli-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (plain_path, normed_path) = (
            dir.join("plain.safetensors"),
            dir.join("normed.safetensors"),
        );
        models::Agent::new(&plain_cfg, 1)
            .unwrap()
            .save(&plain_path)
            .unwrap();
        let src = models::Agent::new(&normed_cfg, 1).unwrap();
        let norm = src.encoder.obs_norm().unwrap();
        let (lidar, camera) = (vec![3.0f32; 32 * 32 * 8], {
            let (w, h) = match &normed_cfg.encoder {
                models::config::EncoderConfig::Cnn(c) => (c.camera_res[0], c.camera_res[1]),
                _ => unreachable!("ppo-cnn is a CNN agent"),
            };
            (0..w * h * 4).map(|i| i as f32 % 7.0).collect::<Vec<f32>>()
        });
        norm.fit(&norm.moments(&lidar, &camera, 1).unwrap())
            .unwrap();
        src.save(&normed_path).unwrap();
        let net =
            |cfg: &models::AgentConfig| AgentNet::new(models::Agent::new(cfg, 2).unwrap()).unwrap();
        let normed = net(&normed_cfg);
        adopt_imitation(&normed, &normed_path).unwrap();
        assert_eq!(
            normed.agent().encoder.obs_norm().unwrap().stats().unwrap(),
            norm.stats().unwrap()
        );
        assert!(adopt_imitation(&net(&normed_cfg), &plain_path).is_err());
        assert!(adopt_imitation(&net(&plain_cfg), &normed_path).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
