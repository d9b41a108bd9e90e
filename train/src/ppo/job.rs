//! A whole PPO training job (what `aeronav train --method <m>` does): per seed, an imitation
//! phase (behaviour cloning from the MPC teacher, DAgger rounds) or an imitation adopted from
//! another run, then the PPO phase with CSV logs and a checkpoint after every iteration; then the
//! weights that ship ([`super::ship`]) and their manifest.

use std::path::{Path, PathBuf};
use std::time::Instant;

use fsw::icd::ACTION_DIM;

use models::obs_norm::ObsNormConfig;
use models::{AgentConfig, Preset};
use sim_harness::EnvConfig;
use stack::Method;

use super::checkpoint;
use super::config::PpoSizes;
use super::probe::{read_probe_log, Probe};
use super::ship::{choose_shipped, record_files, write_manifest, write_without_fdrm, SeedRun};
use super::{EncoderTraining, Ppo, PpoConfig};
use crate::dagger::DaggerConfig;
use crate::error::io_err;
use crate::imitation_record::ImitationRecord;
use crate::methods::{agent_config, plant_ppo_config};
use crate::plant::{sil_nav_config, AgentNet, PlantEnv};
use crate::privileged::PRIVILEGED_FEATURES;
use crate::progress::Reporter;
use crate::report::{read_curve, timesteps_to, write_log, REWARD_THRESHOLD};
use crate::teacher::{self, Approach, BcConfig, ProximityWeight, TeacherData};
use crate::{Result, TrainError};

mod imitation;

pub use imitation::{adopt_imitation, set_action_std};
use imitation::{imitate, keep_ppo_start, Imitation, SeedContext};

/// The policy a seed's PPO phase started from, in its run folder.
pub const PPO_START_FILE: &str = "imitation.safetensors";

/// Everything a PPO job needs (every flag of `aeronav train`).
#[derive(Debug, Clone)]
pub struct PpoJob {
    /// The method trained (one of the PPO methods).
    pub method: Method,
    /// Network preset.
    pub preset: Preset,
    /// Teacher data for the behaviour-cloning warm start; none: no BC.
    pub teacher: Option<PathBuf>,
    /// Behaviour-cloning epochs.
    pub bc_epochs: usize,
    /// Start PPO from the encoder and actor of this imitation result instead of BC and DAgger.
    pub imitation_from: Option<PathBuf>,
    /// Standardize the BC loss per action component.
    pub bc_standardize: bool,
    /// Normalize the unscaled inputs with running statistics saved in the weights.
    pub obs_norm: bool,
    /// The critic also reads the simulator's privileged state (`crate::privileged`).
    pub asymmetric_critic: bool,
    /// Weight of the BC samples near the goal.
    pub near_goal: Option<ProximityWeight>,
    /// Weight of the BC samples near an obstacle.
    pub near_obstacle: Option<ProximityWeight>,
    /// DAgger rounds after BC.
    pub dagger_rounds: usize,
    /// Episodes per DAgger round.
    pub dagger_episodes: usize,
    /// Label every n-th decision of a DAgger flight.
    pub dagger_stride: usize,
    /// BC epochs over the aggregate after each DAgger round.
    pub dagger_epochs: usize,
    /// The actor's σ at the PPO start (one value, or one per action component); `None`: the
    /// imitation's (or a fresh network's). A resumed run keeps its checkpoint's σ.
    pub ppo_init_std: Option<Vec<f32>>,
    /// α_f of the PPO phase's reward, charged on a collision or on leaving the workspace
    /// (`sim_harness::reward`); `None`: the paper's equation (4).
    pub failure_penalty: Option<f32>,
    /// α_s of the PPO phase's reward, paid on reaching the goal; `None`: equation (4).
    pub success_bonus: Option<f32>,
    /// Exploration σ of the DAgger flights.
    pub dagger_sigma: f32,
    /// PPO environment timesteps per seed.
    pub timesteps: u64,
    /// PPO rollouts at the start that train the critic alone.
    pub critic_warmup_iters: u64,
    /// β of the KL penalty toward the PPO start.
    pub kl_to_start: Option<f64>,
    /// The anchor's weight per action component (`None`: 1 each).
    pub kl_weights: Option<Vec<f64>>,
    /// The sensor-noise scale the PPO phase's curriculum starts from.
    pub ppo_noise_start: Option<f32>,
    /// What trains the encoder during the PPO phase.
    pub encoder_training: EncoderTraining,
    /// Scale rewards by the running standard deviation of the discounted return.
    pub normalize_returns: bool,
    /// Split the encoder's gradient into its value and policy parts every this many
    /// iterations (0: never).
    pub grad_split_every: u64,
    /// Overrides of the shipped runs' rollout and update sizes and learning rate.
    pub sizes: PpoSizes,
    /// Fly the deterministic policy's probe every this many PPO iterations (0: never).
    pub probe_every: u64,
    /// Episodes of each probe.
    pub probe_episodes: usize,
    /// Selection episodes per candidate (0: ship the best final training reward).
    pub select_episodes: usize,
    /// Seeds, one run each.
    pub seeds: Vec<u64>,
    /// Where the shipped weights, manifest and logs go.
    pub out: PathBuf,
    /// Checkpoints and per-seed weights.
    pub runs: PathBuf,
    /// Start over even if a checkpoint exists.
    pub fresh: bool,
    /// Stop (after checkpointing) once this many PPO iterations of a seed are done.
    pub stop_after: Option<u64>,
    /// The run record of the command line (the subcommand and its flags as typed), for the
    /// manifest: `aeronav train --config <manifest>` reads it back.
    pub run_record: serde_json::Value,
    /// The build commit of the binary that trains, for the manifest.
    pub commit: String,
}

/// How a job ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum JobEnd {
    /// Every seed trained; the weights and the manifest were written.
    Shipped {
        /// The weights file.
        weights: PathBuf,
        /// The manifest.
        manifest: PathBuf,
    },
    /// Stopped after `--stop-after` iterations; the same job resumes.
    Stopped {
        /// PPO iterations done in this call.
        iterations: u64,
    },
}

/// The plant a network preset trains on: the `train` sensors, or the paper's for the paper
/// network (training faults and randomization either way).
pub fn train_env(p: Preset) -> EnvConfig {
    match p {
        Preset::Paper => EnvConfig {
            sensors: sim_harness::SensorConfig::paper(),
            ..EnvConfig::train()
        },
        _ => EnvConfig::train(),
    }
}

/// The PPO phase's plant: `env` with its curriculum starting at `noise_start` if given.
fn ppo_env(env: &EnvConfig, noise_start: Option<f32>) -> Result<EnvConfig> {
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

/// `env` with the terminal terms in its reward where given: the failure penalty α_f and the
/// success bonus α_s (the PPO phase's plant only: the teacher, DAgger and every flight keep
/// equation (4)).
fn with_terminal_terms(
    env: EnvConfig,
    failure_penalty: Option<f32>,
    success_bonus: Option<f32>,
) -> Result<EnvConfig> {
    let mut e = env;
    for (value, flag, weight) in [
        (failure_penalty, "--failure-penalty", &mut e.reward.failure),
        (success_bonus, "--success-bonus", &mut e.reward.success),
    ] {
        let Some(v) = value else { continue };
        if !(v.is_finite() && v >= 0.0) {
            return Err(TrainError::Config(format!(
                "{flag} {v}: a terminal term is finite and non-negative"
            )));
        }
        *weight = v;
    }
    Ok(e)
}

/// `n` plants of `cfg` with the SIL's navigation filter.
pub fn make_envs(cfg: &EnvConfig, n: usize) -> Result<Vec<PlantEnv>> {
    (0..n)
        .map(|_| PlantEnv::new(cfg.clone(), sil_nav_config()))
        .collect()
}

impl PpoJob {
    /// The PPO configuration of `seed`'s run.
    pub fn ppo_config(&self, seed: u64, recurrent: bool) -> PpoConfig {
        PpoConfig {
            critic_warmup_iters: self.critic_warmup_iters,
            kl_to_start: self.kl_to_start,
            kl_weights: self.kl_weights.clone(),
            encoder_training: self.encoder_training,
            normalize_returns: self.normalize_returns,
            grad_split_every: self.grad_split_every,
            ..self
                .sizes
                .apply(plant_ppo_config(self.timesteps, seed, recurrent))
        }
    }

    /// The DAgger configuration of `seed`'s run.
    pub fn dagger_config(&self, seed: u64, teacher_approach: Approach) -> DaggerConfig {
        DaggerConfig {
            rounds: self.dagger_rounds,
            episodes: self.dagger_episodes,
            stride: self.dagger_stride,
            max_steps: 2400,
            explore_sigma: self.dagger_sigma,
            bc_epochs: self.dagger_epochs,
            seed: seed ^ 0xDA66E5,
            teacher_approach,
        }
    }

    fn bc_config(&self, seed: u64) -> BcConfig {
        BcConfig {
            epochs: self.bc_epochs,
            batch: 64,
            learning_rate: 1e-3,
            post_bc_std: 0.3,
            seed,
            standardize: self.bc_standardize,
            near_goal: self.near_goal,
            near_obstacle: self.near_obstacle,
        }
    }

    fn agent_config(&self) -> Result<AgentConfig> {
        let mut cfg = agent_config(self.method, self.preset)?;
        if self.obs_norm {
            cfg.obs_norm = Some(ObsNormConfig::standard());
        }
        if self.asymmetric_critic {
            cfg.actor_critic.critic_privileged = PRIVILEGED_FEATURES;
        }
        Ok(cfg)
    }
}

/// Runs `job`; `report` sees its progress.
pub fn run_job(job: &PpoJob, report: &dyn Reporter) -> Result<JobEnd> {
    let t_start = Instant::now();
    let m = job.method;
    if job.asymmetric_critic && job.select_episodes > 0 {
        // Refused before training rather than after it: the selection flies each candidate
        // through the flight stack, whose runtimes refuse a critic that reads the plant.
        return Err(TrainError::Config(
            "--asymmetric-critic with --select-episodes: an asymmetric critic's file does not \
             fly (models::Agent::check_flyable), so its candidates cannot be selected by \
             flights; measure it by --probe-every"
                .into(),
        ));
    }
    let cfg = job.agent_config()?;
    // The PPO settings are judged before any imitation runs, so a bad flag costs nothing.
    let first = job.ppo_config(0, cfg.actor_critic.use_lstm);
    first.validate()?;
    if let Some(w) = first.kl_weights.as_ref().filter(|w| w.len() != ACTION_DIM) {
        return Err(TrainError::Config(format!(
            "--kl-weights has {} values for {ACTION_DIM} action components",
            w.len()
        )));
    }
    let env = train_env(job.preset);
    let ppo_env = with_terminal_terms(
        ppo_env(&env, job.ppo_noise_start)?,
        job.failure_penalty,
        job.success_bonus,
    )?;
    // The teacher file, read once: its replay for BC, its approach for DAgger's labels (without
    // a teacher there is no DAgger and the approach is moot).
    let teacher_data = job.teacher.as_deref().map(TeacherData::load).transpose()?;
    let teacher_approach = teacher_data
        .as_ref()
        .map_or(teacher::legacy_approach(), |d| d.cfg.approach);
    let mut imitation = Imitation::default();
    let mut resumed_seeds: Vec<u64> = Vec::new();
    let logs_dir = job.out.join("logs");
    let mut finals: Vec<SeedRun> = Vec::new();
    for &seed in &job.seeds {
        let run_dir = job.runs.join(format!("{}-seed{seed}", m.name()));
        let ckpt = run_dir.join("checkpoint");
        let log_path = logs_dir.join(format!("{}-seed{seed}.csv", m.name()));
        let ppo_cfg = job.ppo_config(seed, cfg.actor_critic.use_lstm);
        let mut ppo = if checkpoint::exists(&ckpt) && !job.fresh {
            report.line(&format!(
                "{} seed {seed}: resuming from {}",
                m.name(),
                ckpt.display()
            ));
            resumed_seeds.push(seed);
            // The imitation phase is not flown again: its record keeps what it did.
            if let Some(rec) = ImitationRecord::load(&run_dir, seed)? {
                imitation.wall_s += rec.wall_s;
                imitation.bc_samples = imitation.bc_samples.max(rec.bc_samples);
                imitation.dagger_log.extend(rec.dagger_rounds_log);
            }
            // A run folder older than the PPO start's file: with an adopted imitation the start
            // is rebuilt exactly as a fresh run builds it (the seed's agent, the adopted tensors).
            let kept = run_dir.join(PPO_START_FILE).is_file();
            if let (Some(src), false) = (&job.imitation_from, kept) {
                let start = AgentNet::new(models::Agent::new(&cfg, seed)?)?;
                adopt_imitation(&start, src)?;
                keep_ppo_start(&start, &run_dir, job.ppo_init_std.as_deref())?;
            }
            let net = AgentNet::new(models::Agent::new(&cfg, seed)?)?;
            let resumed = checkpoint::load(&ckpt, net, make_envs(&ppo_env, ppo_cfg.n_envs)?)?;
            // The run goes on with the checkpoint's settings; a command whose PPO flags differ
            // (the run length aside) would otherwise be recorded in the manifest untrained.
            let (had, want) = (
                PpoConfig {
                    total_timesteps: 0,
                    ..resumed.config().clone()
                },
                PpoConfig {
                    total_timesteps: 0,
                    ..ppo_cfg.clone()
                },
            );
            if had != want {
                return Err(TrainError::Config(format!(
                    "{}: the checkpoint's PPO settings differ from this command's (checkpoint \
                     {had:?}, command {want:?}); resume with the command that started it, or \
                     pass --fresh",
                    ckpt.display()
                )));
            }
            resumed
        } else {
            let net = AgentNet::new(models::Agent::new(&cfg, seed)?)?;
            if let Some(src) = &job.imitation_from {
                let n = adopt_imitation(&net, src)?;
                report.line(&format!(
                    "{} seed {seed}: encoder and actor ({n} tensors) from {}",
                    m.name(),
                    src.display()
                ));
                keep_ppo_start(&net, &run_dir, job.ppo_init_std.as_deref())?;
            } else if let Some(data) = &teacher_data {
                let ctx = SeedContext {
                    job,
                    env: &env,
                    seed,
                    run_dir: &run_dir,
                    teacher_approach,
                };
                imitate(&ctx, &net, data, &mut imitation, report)?;
            } else if let Some(std) = &job.ppo_init_std {
                set_action_std(&net, std)?;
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
            if imitation.bc_samples == 0 {
                imitation.bc_samples = data.samples();
            }
        }
        let probe = Probe {
            path: logs_dir.join(format!("{}-seed{seed}.probe.csv", m.name())),
            every: job.probe_every,
            episodes: job.probe_episodes,
            env: &ppo_env,
            seed,
        };
        if let Some(iterations) = ppo_phase(job, &mut ppo, &log_path, &ckpt, &probe, report)? {
            return Ok(JobEnd::Stopped { iterations });
        }
        let final_path = run_dir.join("final.safetensors");
        mkdir(&run_dir)?;
        ppo.net().agent().save(&final_path)?;
        let last = ppo
            .rows()
            .last()
            .map(|r| r.mean_reward_20)
            .unwrap_or(f32::NAN);
        report.line(&format!(
            "{} seed {seed}: done, final mean reward (20) {last:.1}",
            m.name()
        ));
        finals.push((seed, last, final_path, log_path));
    }
    let shipped = choose_shipped(job, &env, &finals, report)?;
    let best = &shipped.run;
    let weights = m.weights_path(&job.out);
    std::fs::copy(&shipped.weights, &weights).map_err(|e| TrainError::Io {
        path: weights.display().to_string(),
        reason: e.to_string(),
    })?;
    let curve = read_curve(&best.3)?;
    let manifest = serde_json::json!({
        "method": m.name(),
        "preset": job.preset,
        "config": serde_json::from_str::<serde_json::Value>(&cfg.to_json()).unwrap_or_default(),
        "bc_samples": imitation.bc_samples,
        "bc_epochs": job.bc_epochs,
        "bc_standardize": job.bc_standardize,
        "bc_near_goal": job.near_goal,
        "bc_near_obstacle": job.near_obstacle,
        "imitation_from": job.imitation_from.as_ref().map(|p| p.display().to_string()),
        // Without a teacher file there is no DAgger (and no approach to label with): null,
        // rather than a default approach that no round used.
        "dagger": teacher_data.is_some().then(|| job.dagger_config(best.0, teacher_approach)),
        "dagger_rounds_log": imitation.dagger_log,
        "timesteps": job.timesteps,
        "seeds": job.seeds,
        "shipped_seed": best.0,
        "shipped_stage": shipped.stage.name(),
        "selection": shipped.selection,
        "final_mean_reward_20": if best.1.is_finite() { serde_json::json!(best.1) } else { serde_json::Value::Null },
        "ppo": job.ppo_config(best.0, cfg.actor_critic.use_lstm),
        "ppo_curriculum": {
            "start_scale": ppo_env.curriculum.start_scale,
            "end_scale": ppo_env.curriculum.end_scale,
            "ramp_timesteps": ppo_env.curriculum.ramp_timesteps,
        },
        "ppo_failure_penalty": ppo_env.reward.failure,
        "ppo_success_bonus": ppo_env.reward.success,
        "ppo_init_std": job.ppo_init_std,
        // The code that trained: the binary's build commit, not the tree's HEAD at the end of
        // a run that may outlive several commits.
        "commit": job.commit,
        "run": job.run_record,
        "timesteps_to_800": timesteps_to(&curve, REWARD_THRESHOLD),
        // This invocation's wall time; a resumed seed's earlier part is not in it.
        "train_wall_s": t_start.elapsed().as_secs_f64(),
        "imitation_wall_s": imitation.wall_s,
        "resumed_seeds": resumed_seeds,
        "log": best.3.display().to_string(),
        "logs": finals.iter().map(|f| f.3.display().to_string()).collect::<Vec<_>>(),
    });
    let mp = job.out.join(format!("{}.manifest.json", m.name()));
    write_manifest(&mp, &manifest)?;
    record_files(m, &job.out)?;
    report.line(&format!("wrote {} and {}", weights.display(), mp.display()));
    if m == Method::TaPpo {
        write_without_fdrm(&shipped.weights, &job.out, manifest, report)?;
    }
    Ok(JobEnd::Shipped {
        weights,
        manifest: mp,
    })
}

/// The PPO iterations of one seed, with the log and a checkpoint after each, and the probe
/// flights; `Some(n)` when `--stop-after` stopped it after `n` iterations.
fn ppo_phase(
    job: &PpoJob,
    ppo: &mut Ppo<AgentNet, PlantEnv>,
    log_path: &Path,
    ckpt: &Path,
    probe: &Probe<'_>,
    report: &dyn Reporter,
) -> Result<Option<u64>> {
    let mut probes = read_probe_log(&probe.path)?;
    // A probe log beyond the run's timesteps belongs to an earlier run of this folder.
    probes.retain(|r| r.timesteps <= ppo.timesteps());
    // The start's probe: what the PPO phase has to improve on.
    if ppo.timesteps() == 0 && job.timesteps > 0 {
        probe.fly(ppo.net(), ppo.timesteps(), &mut probes, report)?;
    }
    report.phase("timesteps", job.timesteps, ppo.timesteps());
    let mut done_here = 0u64;
    // A run of 0 PPO timesteps (BC/DAgger only) still leaves its (empty) log.
    write_log(log_path, ppo.rows())?;
    // Bounded: every iteration adds n_envs × n_steps > 0 timesteps toward the finite budget.
    while !ppo.finished() {
        let row = ppo.iterate()?;
        let kl0 = ppo
            .config()
            .kl_to_start
            .map(|_| format!(" kl0 {:.4}", row.kl_to_start))
            .unwrap_or_default();
        report.position(
            row.timesteps,
            &format!(
                "R20 {:.1} succ {:.2} kl {:.4}{kl0} ev {:.2} {:.0} steps/s",
                row.mean_reward_20,
                row.success_rate_20,
                row.approx_kl,
                row.explained_variance,
                row.steps_per_s
            ),
        );
        write_log(log_path, ppo.rows())?;
        checkpoint::save(ppo, ckpt)?;
        done_here += 1;
        let iterations = ppo.rows().len() as u64;
        if probe.due(iterations, ppo.finished()) {
            probe.fly(ppo.net(), ppo.timesteps(), &mut probes, report)?;
        }
        if job.stop_after.is_some_and(|s| done_here >= s) && !ppo.finished() {
            report.end_phase();
            report.line(&format!(
                "stopped after {done_here} iterations; resume with the same command"
            ));
            return Ok(Some(done_here));
        }
    }
    report.end_phase();
    Ok(None)
}

fn mkdir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))
}

#[cfg(test)]
mod tests;
