//! `aeronav train-sac`: trains SAC-CNN on the training plant (MPC-teacher warm start, then SAC),
//! one run per seed, with a progress bar, CSV logs, resumable checkpoints, and writes the shipped
//! weights and manifest. See `docs/training_sac.md`.

use std::path::PathBuf;

use ::train::sac::job::{run_job, JobConfig};
use ::train::sac::{BcLoss, Phase, SacDagger, SacHyper, SacRunConfig};
use ::train::teacher::Approach;
use ::train::TrainError;
use indicatif::{ProgressBar, ProgressStyle};

/// Options of `aeronav train-sac`.
#[derive(clap::Args, Debug, Clone)]
pub struct TrainSacArgs {
    /// Comma-separated seeds, one run each.
    #[arg(long, value_delimiter = ',', default_value = "1")]
    pub seeds: Vec<u64>,
    /// Teacher (MPC) environment steps into the replay buffer and behaviour cloning.
    #[arg(long, default_value_t = 20_000)]
    pub teacher_samples: u64,
    /// Behaviour-cloning gradient steps.
    #[arg(long, default_value_t = 1_500)]
    pub bc_updates: u64,
    /// DAgger rounds after the behaviour cloning (0: none), as `aeronav train` runs them: the
    /// cloned actor flies, the MPC teacher labels its states, BC again on the aggregate.
    #[arg(long, default_value_t = 0)]
    pub dagger_rounds: u64,
    /// Episodes the actor flies per DAgger round.
    #[arg(long, default_value_t = 8)]
    pub dagger_episodes: u64,
    /// Label every n-th decision of a DAgger flight.
    #[arg(long, default_value_t = 4)]
    pub dagger_stride: u64,
    /// Decisions per DAgger flight at most (the plant's 2,400, 120 s, by default; shorter only
    /// to try the command).
    #[arg(long, default_value_t = 2400)]
    pub dagger_max_steps: u64,
    /// BC epochs over the aggregate (teacher transitions and every label) after each round.
    #[arg(long, default_value_t = 2)]
    pub dagger_epochs: u64,
    /// σ of the exploration added to the actor's deterministic action in DAgger flights.
    #[arg(long, default_value_t = 0.1)]
    pub dagger_sigma: f32,
    /// Behaviour-cloning loss: `likelihood` (log π of the teacher's action; fits μ and σ) or
    /// `standardized-mse` (squared error of tanh(μ), each component weighted by 1 / its label
    /// variance, as `aeronav train --bc-standardize`; the shipped sac-cnn's).
    #[arg(long, default_value = "likelihood", value_parser = parse_bc_loss)]
    pub bc_loss: BcLoss,
    /// κ of a TD3+BC term in SAC's actor loss (none: plain SAC): the actor also fits the
    /// teacher's transitions by the standardized squared error, with SAC's objective weighted
    /// κ / E|Q| (2.5 in Fujimoto & Gu 2021; larger leans on the critic).
    #[arg(long)]
    pub actor_bc: Option<f64>,
    /// λ of an advantage-weighted regression in place of SAC's actor objective (AWAC, CRR):
    /// the actor fits tanh μ to the buffer's own actions, each weighted min(exp(A/λ), 20) by
    /// the critic's advantage over the actor's action, the components weighted as the
    /// standardized clone. α and the log-std head stay as the start has them.
    #[arg(long, conflicts_with = "actor_bc")]
    pub actor_awr: Option<f64>,
    /// The TD3+BC term also fits DAgger's labels (the actor's own states), kept in memory:
    /// such a run cannot resume once its imitation is over.
    #[arg(long, requires = "actor_bc")]
    pub actor_bc_labels: bool,
    /// Keep the encoder the imitation trained: the critic warm-up and the online updates read
    /// it detached (none: the critic's TD loss trains it).
    #[arg(long)]
    pub frozen_encoder: bool,
    /// Keep the frozen encoder's z of every transition once the imitation is over, so a SAC
    /// update reads z instead of encoding its minibatch twice (needs --frozen-encoder; the
    /// bootstrap then reads the online encoder's z′, which a frozen encoder's target equals
    /// up to rounding).
    #[arg(long, requires = "frozen_encoder")]
    pub cache_features: bool,
    /// The share of every SAC minibatch drawn from the teacher's transitions, the rest from
    /// the online ones (RLPD's symmetric sampling: 0.5). 0: uniform over the buffer.
    #[arg(long, default_value_t = 0.0)]
    pub teacher_fraction: f64,
    /// Start from these SAC networks (a `sac-cnn.safetensors`, e.g. a run's SAC start) instead
    /// of cloning: the teacher still flies --teacher-samples steps into the buffer, and no
    /// behaviour cloning or DAgger runs.
    #[arg(long, conflicts_with_all = ["bc_updates", "dagger_rounds"])]
    pub sac_from: Option<PathBuf>,
    /// Critic-only updates after cloning.
    #[arg(long, default_value_t = 300)]
    pub critic_warmup: u64,
    /// Online SAC environment steps.
    #[arg(long, default_value_t = 20_000)]
    pub timesteps: u64,
    /// A round of updates every this many environment steps.
    #[arg(long, default_value_t = 50)]
    pub update_every: u64,
    /// Gradient steps per round.
    #[arg(long, default_value_t = 10)]
    pub updates_per_round: u64,
    /// SAC minibatch.
    #[arg(long, default_value_t = 128)]
    pub batch: usize,
    /// Replay capacity, transitions (default: teacher samples + timesteps, i.e. nothing is
    /// evicted; give it explicitly when resuming with more --timesteps).
    #[arg(long)]
    pub replay_capacity: Option<usize>,
    /// Target entropy H̄ of the temperature's tuning (default −6, −dim A). Lower keeps the
    /// exploration narrower: a squashed Gaussian of σ in each of the 6 components has about
    /// 6·(1.42 + ln σ) nats before the squash.
    #[arg(long, allow_hyphen_values = true)]
    pub target_entropy: Option<f64>,
    /// The actor's learning rate (default 3·10⁻⁴).
    #[arg(long)]
    pub lr_actor: Option<f64>,
    /// Initial entropy temperature α.
    #[arg(long, default_value_t = 0.02)]
    pub init_alpha: f64,
    /// Where the weights, manifest and logs/ go. The shipped file is rewritten only when this
    /// names its folder: `--out models/weights`.
    #[arg(long, default_value = "target/sac-out")]
    pub out: PathBuf,
    /// Checkpoint folder.
    #[arg(long, default_value = "target/sac-checkpoints")]
    pub checkpoints: PathBuf,
    /// Checkpoint every this many online steps.
    #[arg(long, default_value_t = 2_000)]
    pub checkpoint_every: u64,
    /// Continue from the checkpoints in --checkpoints.
    #[arg(long)]
    pub resume: bool,
    /// The teacher MPC's final approach: exponential (the shipped sac-cnn's teacher) or
    /// constant-deceleration (the SIL MPC's default).
    #[arg(long, default_value = "exponential", value_parser = crate::train::parse_approach)]
    pub teacher_approach: Approach,
    /// Selection episodes per candidate (0: ship the seed with the best final training
    /// reward): each seed's final weights and the policy its SAC phase started from fly the
    /// SIL on training seeds, and the most successful ships (as `aeronav train
    /// --select-episodes`).
    #[arg(long, default_value_t = 0)]
    pub select_episodes: usize,
}

fn parse_bc_loss(s: &str) -> Result<BcLoss, String> {
    match s {
        "likelihood" => Ok(BcLoss::Likelihood),
        "standardized-mse" => Ok(BcLoss::StandardizedMse),
        other => Err(format!(
            "unknown BC loss `{other}` (likelihood or standardized-mse)"
        )),
    }
}

/// Runs the job.
pub fn run(args: &TrainSacArgs) -> Result<(), TrainError> {
    let standard = SacHyper::standard(fsw::icd::ACTION_DIM);
    let hyper = SacHyper {
        init_alpha: args.init_alpha,
        frozen_encoder: args.frozen_encoder,
        target_entropy: args.target_entropy.unwrap_or(standard.target_entropy),
        lr_actor: args.lr_actor.unwrap_or(standard.lr_actor),
        ..standard
    };
    let run = SacRunConfig {
        seed: 0,
        teacher_samples: args.teacher_samples,
        bc_updates: if args.teacher_samples > 0 && args.sac_from.is_none() {
            args.bc_updates
        } else {
            0
        },
        bc_batch: args.batch,
        bc_loss: args.bc_loss,
        dagger: SacDagger {
            rounds: if args.sac_from.is_none() {
                args.dagger_rounds
            } else {
                0
            },
            episodes: args.dagger_episodes,
            stride: args.dagger_stride,
            max_steps: args.dagger_max_steps,
            explore_sigma: args.dagger_sigma,
            bc_epochs: args.dagger_epochs,
        },
        actor_bc_kappa: args.actor_bc,
        actor_bc_labels: args.actor_bc_labels,
        critic_warmup_updates: args.critic_warmup,
        timesteps: args.timesteps,
        update_every: args.update_every,
        updates_per_round: args.updates_per_round,
        batch_size: args.batch,
        replay_capacity: args
            .replay_capacity
            .unwrap_or((args.teacher_samples + args.timesteps).max(1) as usize),
        learning_starts: if args.teacher_samples > 0 { 0 } else { 1_000 },
        log_every: 500,
        hyper,
        cache_features: args.cache_features,
        teacher_fraction: args.teacher_fraction,
        actor_awr: args.actor_awr,
        start_from: args.sac_from.clone(),
    };
    let job = JobConfig {
        run,
        seeds: args.seeds.clone(),
        weights_dir: args.out.clone(),
        checkpoint_dir: args.checkpoints.clone(),
        resume: args.resume,
        checkpoint_every: args.checkpoint_every,
        run_record: aeronav::config_file::invocation_record(),
        commit: env!("AERONAV_BUILD_COMMIT").to_string(),
        teacher_approach: args.teacher_approach,
        select_episodes: args.select_episodes,
    };
    let bar = ProgressBar::new(1);
    bar.set_style(
        ProgressStyle::with_template("{msg:40} [{bar:30}] {pos}/{len} {per_sec} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let mut shown: Option<(u64, Phase)> = None;
    let summaries = run_job(
        &job,
        &mut |seed, p| {
            if shown != Some((seed, p.phase)) {
                shown = Some((seed, p.phase));
                bar.set_length(p.total.max(1));
                bar.reset();
                bar.set_message(format!("seed {seed}: {}", p.phase.name()));
            }
            bar.set_position(p.done);
            if p.phase == Phase::Dagger {
                bar.suspend(|| {
                    println!("seed {seed}: DAgger round {} of {} done", p.done, p.total)
                });
            }
            if let Some(r) = p.row {
                // `suspend` prints also when the bar is hidden (no terminal: logs to a file).
                bar.suspend(|| println!(
                "seed {seed} t={} episodes={} mean_reward_20={} success_20={} q_loss={} pi_loss={} entropy={} {:.0} steps/s",
                r.timesteps,
                r.episodes,
                r.mean_reward_20.map_or("-".into(), |v| format!("{v:.1}")),
                r.success_rate_20.map_or("-".into(), |v| format!("{v:.2}")),
                r.value_loss.map_or("-".into(), |v| format!("{v:.3}")),
                r.policy_loss.map_or("-".into(), |v| format!("{v:.3}")),
                r.entropy.map_or("-".into(), |v| format!("{v:.2}")),
                r.steps_per_s
            ));
            }
        },
        &|line| println!("{line}"),
    )?;
    bar.finish_and_clear();
    for s in &summaries {
        for r in &s.dagger_rounds {
            println!(
                "seed {}: DAgger round {}: actor success {}/{} (failed early {}), mean return {:.1}, {} decisions, +{} labels, {} BC steps, mean BC loss {:.3}",
                s.seed, r.round, r.successes, r.episodes, r.failed_early, r.mean_return, r.decisions, r.labels, r.bc_updates, r.bc_mean_loss
            );
        }
        println!(
            "seed {}: final mean_reward_20 {:?}, success_20 {:?}, {} episodes, timesteps_to_800 {:?}, {:.0} s, log {}",
            s.seed,
            s.final_mean_reward_20,
            s.final_success_rate_20,
            s.episodes,
            s.timesteps_to_800,
            s.wall_s,
            s.log
        );
    }
    println!(
        "wrote {}/sac-cnn.safetensors and sac-cnn.manifest.json",
        args.out.display()
    );
    Ok(())
}
