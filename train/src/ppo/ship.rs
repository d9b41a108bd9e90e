//! Which weights of a PPO job ship: the seed with the best final training reward, or, with
//! selection episodes, the candidate that flies best ([`crate::select`]); and Table II's
//! `ta-ppo-no-fdrm`, derived from the shipped `ta-ppo`.

use std::path::{Path, PathBuf};

use sim_harness::sil::SilConfig;
use sim_harness::EnvConfig;
use stack::Method;

use super::job::{PpoJob, PPO_START_FILE};
use crate::progress::Reporter;
use crate::select::{self, Candidate, Stage};
use crate::{Result, TrainError};

/// A seed's finished run: (seed, final mean training reward, final weights, log).
pub type SeedRun = (u64, f32, PathBuf, PathBuf);

/// The weights that ship and why.
#[derive(Debug)]
pub struct Shipped {
    /// The seed they come from.
    pub run: SeedRun,
    /// Which of its weights.
    pub stage: Stage,
    /// The file.
    pub weights: PathBuf,
    /// The selection flights (`null` without selection episodes).
    pub selection: serde_json::Value,
}

/// Without selection episodes, the seed with the best final training reward; with them, the
/// candidate that flies best: every seed's final weights and the policy its PPO phase started
/// from, where the run folder keeps it.
pub fn choose_shipped(
    job: &PpoJob,
    env: &EnvConfig,
    finals: &[SeedRun],
    report: &dyn Reporter,
) -> Result<Shipped> {
    let m = job.method;
    let by_reward = finals
        .iter()
        .max_by(|a, b| {
            let k = |x: f32| if x.is_finite() { x } else { f32::NEG_INFINITY };
            k(a.1).total_cmp(&k(b.1))
        })
        .ok_or_else(|| TrainError::Config("no seeds".into()))?;
    let n = job.select_episodes;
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
    // With an adopted imitation every seed starts from the same encoder and actor (only the
    // critic differs, which a flight steps but never acts on), so the first seed's start
    // stands for all of them.
    let starts = if job.imitation_from.is_some() {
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
    report.phase("selection episodes", (candidates.len() * n) as u64, 0);
    let mut scores = Vec::with_capacity(candidates.len());
    for c in &candidates {
        let scratch =
            job.runs
                .join("select")
                .join(format!("{}-seed{}-{}", m.name(), c.seed, c.stage.name()));
        let s = select::fly_candidate(m, &c.weights, &sil, &scratch, n, &|| report.advance(1, ""))?;
        report.line(&format!(
            "{} seed {} {}: {}/{} successes, {} collisions",
            m.name(),
            c.seed,
            c.stage.name(),
            s.successes,
            s.episodes,
            s.collisions
        ));
        scores.push(s);
    }
    report.end_phase();
    let i = select::choose(&candidates, &scores)
        .ok_or_else(|| TrainError::Config("no candidate to select".into()))?;
    let chosen = &candidates[i];
    let run = finals
        .iter()
        .find(|f| f.0 == chosen.seed)
        .cloned()
        .ok_or_else(|| TrainError::Config("the chosen seed has no run".into()))?;
    report.line(&format!(
        "shipping {} seed {} {} ({}/{} selection successes)",
        m.name(),
        chosen.seed,
        chosen.stage.name(),
        scores[i].successes,
        n
    ));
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

/// Records the digests of the files `m` just wrote into `dir` in its manifest (`files`), which
/// a flight stack checks before loading them (`stack::manifest`).
pub fn record_files(m: Method, dir: &Path) -> Result<()> {
    stack::manifest::record_files(m, dir)
        .map(|_| ())
        .map_err(|e| TrainError::Io {
            path: stack::manifest::manifest_path(dir, m).display().to_string(),
            reason: e.to_string(),
        })
}

/// Writes a manifest as pretty JSON with a final newline.
pub fn write_manifest(path: &Path, manifest: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(manifest)
        .map_err(|e| TrainError::Checkpoint(e.to_string()))?;
    std::fs::write(path, text + "\n").map_err(|e| TrainError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}

/// Table II's "w/o FDRM" row as the cleanest ablation: the very policy `ta-ppo` trained
/// (encoder, actor, critic; the VAE takes no part in the PPO loss, so training
/// `ta-ppo-no-fdrm` on its own gives these same parameters bit for bit), flown without the
/// fault module. Any difference in the campaign is then the detector's.
pub fn write_without_fdrm(
    trained: &Path,
    out: &Path,
    mut manifest: serde_json::Value,
    report: &dyn Reporter,
) -> Result<()> {
    let full = models::Agent::load(trained)?;
    // `ta-ppo-no-fdrm` is `ta-ppo` without the VAE (`methods::agent_config`); everything else,
    // the input statistics and an asymmetric critic's width included, is the trained file's.
    let cfg = models::AgentConfig {
        vae: None,
        ..full.config().clone()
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
    record_files(m, out)?;
    report.line(&format!("wrote {} and {}", weights.display(), mp.display()));
    Ok(())
}
