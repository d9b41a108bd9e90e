//! A whole SAC-CNN training job: one run per seed on the training plant, checkpoints and CSV
//! logs as it goes, then the shipped weights and their manifest (what `aeronav train-sac` does).

use std::path::{Path, PathBuf};
use std::time::Instant;

use gnc::nav::NavConfig;
use models::config::{Preset, SacConfig};
use models::sac::SacNetworks;
use serde::Serialize;

use super::dagger::SacDaggerRound;
use super::plant_env::PlantSacEnv;
use super::trainer::{LogRow, Phase, Progress, SacRunConfig, SacTrainer, CSV_HEADER};
use crate::error::{io_err, Result, TrainError};
use crate::select::{self, Candidate, Stage};
use crate::teacher::Approach;
use sim_harness::config::EnvConfig;
use sim_harness::sil::{Method, SilConfig};

/// The shipped file's method name.
pub const METHOD: &str = "sac-cnn";

/// What a job does.
#[derive(Debug, Clone)]
pub struct JobConfig {
    /// The run (its `seed` is replaced by each of `seeds`).
    pub run: SacRunConfig,
    /// One run per seed, in order.
    pub seeds: Vec<u64>,
    /// Where `sac-cnn.safetensors`, its manifest and `logs/` go.
    pub weights_dir: PathBuf,
    /// Checkpoints, one per seed.
    pub checkpoint_dir: PathBuf,
    /// Continue from the checkpoints found there.
    pub resume: bool,
    /// A checkpoint (and the CSV) every this many online steps.
    pub checkpoint_every: u64,
    /// The run record of the command line (the subcommand and its flags as typed), for the
    /// manifest: `aeronav train-sac --config <manifest>` reads it back.
    pub run_record: serde_json::Value,
    /// The source commit, for the manifest.
    pub commit: String,
    /// The warm-start teacher MPC's final approach.
    pub teacher_approach: Approach,
    /// Selection episodes per candidate (0: ship the best final training reward, as before):
    /// every seed's final weights and the policy its online phase started from fly the SIL
    /// on training seeds (`train::select`), and the most successful ships.
    pub select_episodes: usize,
}

/// One seed's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct SeedSummary {
    /// The seed.
    pub seed: u64,
    /// Final moving mean of the last 20 online returns.
    pub final_mean_reward_20: Option<f32>,
    /// Final success rate over the same episodes.
    pub final_success_rate_20: Option<f32>,
    /// Online episodes.
    pub episodes: u64,
    /// Online steps until the moving mean first reached 800.
    pub timesteps_to_800: Option<u64>,
    /// Wall-clock seconds of this run (this invocation's share if resumed).
    pub wall_s: f64,
    /// The CSV log, relative to the weights folder.
    pub log: String,
    /// Last behaviour-cloning loss: the negative log-likelihood, or the standardized squared
    /// error under `--bc-loss standardized-mse` (the manifest's key predates that option).
    #[serde(rename = "bc_final_nll")]
    pub bc_final_loss: Option<f32>,
    /// Behaviour-cloning samples of the last cloning (teacher transitions and DAgger labels).
    pub bc_samples: u64,
    /// What each DAgger round flew and learned (empty without DAgger).
    pub dagger_rounds: Vec<SacDaggerRound>,
}

#[derive(Serialize)]
struct Manifest<'a> {
    method: &'static str,
    preset: &'static str,
    config: serde_json::Value,
    bc_samples: u64,
    timesteps: u64,
    seeds: &'a [u64],
    shipped_seed: u64,
    shipped_because: &'static str,
    commit: &'a str,
    #[serde(rename = "run")]
    run_record: &'a serde_json::Value,
    timesteps_to_800: Option<u64>,
    train_wall_s: f64,
    log: Vec<String>,
    per_seed: &'a [SeedSummary],
    shipped_stage: &'static str,
    selection: serde_json::Value,
}

/// The policy a seed's online phase started from, beside its checkpoint.
pub fn sac_start_path(checkpoint_dir: &Path, seed: u64) -> PathBuf {
    checkpoint_dir.join(format!("{METHOD}-seed{seed}.sac-start.safetensors"))
}

/// A seed's final weights, beside its checkpoint.
pub fn final_path(checkpoint_dir: &Path, seed: u64) -> PathBuf {
    checkpoint_dir.join(format!("{METHOD}-seed{seed}.safetensors"))
}

/// Writes the CSV of `rows` and the TensorBoard event file beside it.
pub fn write_csv(path: &Path, rows: &[LogRow]) -> Result<()> {
    let mut s = String::with_capacity(64 * (rows.len() + 1));
    s.push_str(CSV_HEADER);
    s.push('\n');
    for r in rows {
        s.push_str(&r.csv());
        s.push('\n');
    }
    std::fs::write(path, s).map_err(|e| io_err(path, e))?;
    let events = crate::tensorboard::event_file(&crate::tensorboard::sac_events(rows));
    crate::tensorboard::write_beside(path, &events)?;
    Ok(())
}

fn mkdir(p: &Path) -> Result<()> {
    std::fs::create_dir_all(p).map_err(|e| io_err(p, e))
}

/// The networks' config for the job.
pub fn sac_config() -> SacConfig {
    SacConfig::new(Preset::Small)
}

/// Runs the job; `progress` sees (seed, progress).
pub fn run_job(
    job: &JobConfig,
    progress: &mut dyn FnMut(u64, Progress),
    report: &(dyn Fn(String) + Sync),
) -> Result<Vec<SeedSummary>> {
    if job.seeds.is_empty() || job.checkpoint_every == 0 {
        return Err(TrainError::Config(
            "need a seed and a positive checkpoint interval".into(),
        ));
    }
    let logs = job.weights_dir.join("logs");
    mkdir(&logs)?;
    mkdir(&job.checkpoint_dir)?;
    let started = Instant::now();
    let mut summaries = Vec::new();
    let mut best: Option<(f32, u64, Vec<u8>)> = None;
    for &seed in &job.seeds {
        let t0 = Instant::now();
        let cfg = SacRunConfig {
            seed,
            ..job.run.clone()
        };
        let env = PlantSacEnv::new(
            EnvConfig::train(),
            NavConfig::default(),
            job.teacher_approach,
        )?;
        let mut nets = SacNetworks::new(&sac_config(), seed)?;
        if let Some(from) = &cfg.start_from {
            // A resume overwrites these with the checkpoint's.
            let bytes = std::fs::read(from).map_err(|e| io_err(from, e))?;
            nets.load_bytes_into(&bytes)?;
        }
        let ckpt = job
            .checkpoint_dir
            .join(format!("{METHOD}-seed{seed}.ckpt.safetensors"));
        let mut tr = if job.resume && ckpt.exists() {
            SacTrainer::resume(cfg.clone(), env, nets, &ckpt)?
        } else {
            SacTrainer::new(cfg.clone(), env, nets)?
        };
        let csv_name = format!("logs/{METHOD}-seed{seed}.csv");
        let csv = job.weights_dir.join(&csv_name);
        if tr.phase() != Phase::Online && tr.phase() != Phase::Done {
            // Imitation and the critic warm-up (online step 0), then keep what SAC starts from.
            tr.run_until(0, &mut |p| progress(seed, p))?;
            tr.save_checkpoint(&ckpt)?;
            tr.learner
                .nets
                .save(&sac_start_path(&job.checkpoint_dir, seed))?;
        }
        loop {
            let stop = (tr.timesteps() / job.checkpoint_every + 1) * job.checkpoint_every;
            tr.run_until(stop, &mut |p| progress(seed, p))?;
            tr.save_checkpoint(&ckpt)?;
            write_csv(&csv, tr.rows())?;
            if tr.timesteps() >= cfg.timesteps {
                break;
            }
        }
        let last = tr.rows().last().copied();
        let s = SeedSummary {
            seed,
            final_mean_reward_20: last.and_then(|r| r.mean_reward_20),
            final_success_rate_20: last.and_then(|r| r.success_rate_20),
            episodes: last.map_or(0, |r| r.episodes),
            timesteps_to_800: tr.timesteps_to_800(),
            wall_s: t0.elapsed().as_secs_f64(),
            log: csv_name,
            bc_final_loss: tr.last_bc_loss(),
            bc_samples: tr.bc_samples(),
            dagger_rounds: tr.dagger_log().to_vec(),
        };
        let score = s.final_mean_reward_20.unwrap_or(f32::NEG_INFINITY);
        if best.as_ref().is_none_or(|(b, _, _)| score > *b) {
            best = Some((score, seed, tr.learner.nets.to_bytes()?));
        }
        tr.learner
            .nets
            .save(&final_path(&job.checkpoint_dir, seed))?;
        summaries.push(s);
    }
    let Some((_, by_reward, bytes)) = best else {
        return Err(TrainError::Config("no run finished".into()));
    };
    let (shipped_seed, stage, bytes, selection) = if job.select_episodes == 0 {
        (by_reward, Stage::Final, bytes, serde_json::Value::Null)
    } else {
        select_by_flights(job, &summaries, report)?
    };
    let weights = job.weights_dir.join(format!("{METHOD}.safetensors"));
    std::fs::write(&weights, bytes).map_err(|e| io_err(&weights, e))?;
    let shipped = summaries.iter().find(|s| s.seed == shipped_seed);
    let t800 = shipped.and_then(|s| s.timesteps_to_800);
    let bc_samples = shipped.map_or(job.run.teacher_samples, |s| s.bc_samples);
    let manifest = Manifest {
        method: METHOD,
        preset: "small",
        config: serde_json::json!({
            "networks": sac_config(),
            "run": job.run,
            "env": "EnvConfig::train() (curriculum, per-step blackouts p=0.05, training faults)",
            "nav": "NavConfig::default(), built as sil::executive::fly builds it",
            "teacher": "the SIL MPC method (gnc::mpc::Mpc on the navigation estimate, velocity-nulling brake when infeasible)",
            "teacher_approach": job.teacher_approach.name(),
        }),
        bc_samples,
        timesteps: job.run.timesteps,
        seeds: &job.seeds,
        shipped_seed,
        shipped_because: if job.select_episodes == 0 {
            "highest final mean_reward_20 over the training seeds (training returns only; no evaluation seed was looked at)"
        } else {
            "most successful of the candidates on the selection flights (SIL on training seeds, train::select; no evaluation seed was looked at)"
        },
        commit: &job.commit,
        run_record: &job.run_record,
        timesteps_to_800: t800,
        train_wall_s: started.elapsed().as_secs_f64(),
        log: summaries.iter().map(|s| s.log.clone()).collect(),
        per_seed: &summaries,
        shipped_stage: stage.name(),
        selection,
    };
    let path = job.weights_dir.join(format!("{METHOD}.manifest.json"));
    let text =
        serde_json::to_string_pretty(&manifest).map_err(|e| TrainError::Config(e.to_string()))?;
    std::fs::write(&path, text + "\n").map_err(|e| io_err(&path, e))?;
    stack::manifest::record_files(stack::Method::SacCnn, &job.weights_dir)
        .map_err(|e| io_err(&path, e))?;
    Ok(summaries)
}

/// Flies every candidate (each seed's final weights and, where kept, its SAC start) through
/// `job.select_episodes` selection episodes and returns the chosen one: (seed, stage, bytes,
/// the manifest's `selection`).
fn select_by_flights(
    job: &JobConfig,
    summaries: &[SeedSummary],
    report: &(dyn Fn(String) + Sync),
) -> Result<(u64, Stage, Vec<u8>, serde_json::Value)> {
    let mut candidates = Vec::new();
    for s in summaries {
        candidates.push(Candidate {
            seed: s.seed,
            stage: Stage::Final,
            weights: final_path(&job.checkpoint_dir, s.seed),
            final_reward: s.final_mean_reward_20.unwrap_or(f32::NAN),
        });
        let start = sac_start_path(&job.checkpoint_dir, s.seed);
        if start.is_file() {
            // No training reward of its own: a tie goes to the fine-tuned weights.
            candidates.push(Candidate {
                seed: s.seed,
                stage: Stage::SacStart,
                weights: start,
                final_reward: f32::NAN,
            });
        }
    }
    let sil = SilConfig::evaluation(EnvConfig::train());
    let n = job.select_episodes;
    let mut scores = Vec::with_capacity(candidates.len());
    for c in &candidates {
        let scratch = job.checkpoint_dir.join("select").join(format!(
            "{METHOD}-seed{}-{}",
            c.seed,
            c.stage.name()
        ));
        let s = select::fly_candidate(Method::SacCnn, &c.weights, &sil, &scratch, n, &|| {})
            .map_err(|e| TrainError::Setup(e.to_string()))?;
        report(format!(
            "{METHOD} seed {} {}: {}/{} selection successes, {} collisions",
            c.seed,
            c.stage.name(),
            s.successes,
            s.episodes,
            s.collisions
        ));
        scores.push(s);
    }
    let i = select::choose(&candidates, &scores)
        .ok_or_else(|| TrainError::Config("no candidate to select".into()))?;
    let chosen = &candidates[i];
    let bytes = std::fs::read(&chosen.weights).map_err(|e| io_err(&chosen.weights, e))?;
    let selection = select::selection_record(n, "SIL, evaluation faults", &candidates, &scores);
    Ok((chosen.seed, chosen.stage, bytes, selection))
}
