//! Checkpoints: the network and Adam's moments as safetensors (the models' own I/O), the rest
//! of the run (RNG, counters, episodes in progress, log) as JSON. Written into a temporary
//! folder and renamed, so an interruption never leaves half a checkpoint.

use std::path::Path;

use models::params::ParamStore;
use models::weights;

use super::env::TrainEnv;
use super::net::PolicyNet;
use super::trainer::{Ppo, TrainerState};
use crate::error::{io_err, Result, TrainError};
use crate::optim::{Adam, AdamConfig};

const POLICY_KIND: &str = "ppo-policy";
const MOMENTS_KIND: &str = "ppo-adam";

fn load_store(path: &Path, store: &ParamStore, kind: &str, cfg: &str) -> Result<()> {
    let file = weights::parse(&weights::read(path)?)?;
    weights::check_against(&file, store, kind, cfg)?;
    weights::assign(&file, store)?;
    Ok(())
}

/// Writes the run's checkpoint into `dir` (replacing any earlier one).
pub fn save<N: PolicyNet, E: TrainEnv<Obs = N::Obs>>(ppo: &Ppo<N, E>, dir: &Path) -> Result<()> {
    let state = ppo.state()?;
    let cfg =
        serde_json::to_string(&state.cfg).map_err(|e| TrainError::Checkpoint(e.to_string()))?;
    let tmp = dir.with_extension("tmp");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| io_err(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| io_err(&tmp, e))?;
    weights::write(
        &tmp.join("policy.safetensors"),
        &weights::to_bytes(ppo.net().params(), POLICY_KIND, &cfg)?,
    )?;
    weights::write(
        &tmp.join("optimizer.safetensors"),
        &weights::to_bytes(ppo.optimizer().moments(), MOMENTS_KIND, &cfg)?,
    )?;
    let json = serde_json::to_string(&state).map_err(|e| TrainError::Checkpoint(e.to_string()))?;
    let sp = tmp.join("state.json");
    std::fs::write(&sp, json).map_err(|e| io_err(&sp, e))?;
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|e| io_err(dir, e))?;
    }
    std::fs::rename(&tmp, dir).map_err(|e| io_err(dir, e))?;
    Ok(())
}

/// Whether `dir` holds a checkpoint.
pub fn exists(dir: &Path) -> bool {
    dir.join("state.json").is_file()
}

/// Resumes the run in `dir` with `net` (built from the same network config) and fresh `envs`.
pub fn load<N: PolicyNet, E: TrainEnv<Obs = N::Obs>>(
    dir: &Path,
    net: N,
    envs: Vec<E>,
) -> Result<Ppo<N, E>> {
    let sp = dir.join("state.json");
    let text = std::fs::read_to_string(&sp).map_err(|e| io_err(&sp, e))?;
    let state: TrainerState =
        serde_json::from_str(&text).map_err(|e| TrainError::Checkpoint(e.to_string()))?;
    let cfg =
        serde_json::to_string(&state.cfg).map_err(|e| TrainError::Checkpoint(e.to_string()))?;
    load_store(
        &dir.join("policy.safetensors"),
        net.params(),
        POLICY_KIND,
        &cfg,
    )?;
    let adam = Adam::new(net.params(), AdamConfig::default())?;
    load_store(
        &dir.join("optimizer.safetensors"),
        adam.moments(),
        MOMENTS_KIND,
        &cfg,
    )?;
    Ppo::restore(state, net, envs, adam)
}
