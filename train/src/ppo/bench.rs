//! PPO's end-to-end throughput on the plant (`aeronav train bench`): environment steps per
//! second of whole iterations (rollout + update) at the shipped runs' settings (input
//! normalization, the KL anchor to the PPO start), small preset, for each way of training the
//! encoder.

use std::time::Instant;

use models::Preset;
use sim_harness::EnvConfig;
use stack::Method;

use super::job::make_envs;
use super::{EncoderTraining, Ppo, PpoConfig};
use crate::methods::{agent_config, plant_ppo_config};
use crate::plant::AgentNet;
use crate::Result;

/// One method's throughput figures.
#[derive(Debug, Clone)]
pub struct Throughput {
    /// The method.
    pub method: Method,
    /// What trained the encoder.
    pub encoder_training: EncoderTraining,
    /// Environment steps timed.
    pub steps: u64,
    /// Wall time of the timed iterations, s.
    pub secs: f64,
    /// Of which rollouts, s.
    pub rollout_s: f64,
    /// Of the rollouts, the plant's steps and resets, s.
    pub plant_s: f64,
    /// Of the rollouts, the KL anchor's mean actions, s.
    pub anchor_s: f64,
    /// Of which updates, s.
    pub update_s: f64,
    /// The PPO settings timed.
    pub cfg: PpoConfig,
}

impl Throughput {
    /// Environment steps per second, end to end.
    pub fn steps_per_s(&self) -> f64 {
        self.steps as f64 / self.secs
    }
}

/// Times `iterations` PPO iterations of `m` after one warm-up iteration, the encoder trained
/// as `training`, with the shipped runs' input normalization and KL anchor (β = 1, the anchor
/// the start's own copy).
pub fn measure(m: Method, training: EncoderTraining, iterations: u64) -> Result<Throughput> {
    let mut cfg = agent_config(m, Preset::Small)?;
    cfg.obs_norm = Some(models::obs_norm::ObsNormConfig::standard());
    let ppo_cfg = PpoConfig {
        kl_to_start: Some(1.0),
        encoder_training: training,
        ..plant_ppo_config(1 << 40, 1, cfg.actor_critic.use_lstm)
    };
    let env = EnvConfig::train();
    let mut ppo = Ppo::new(
        ppo_cfg.clone(),
        AgentNet::new(models::Agent::new(&cfg, 1)?)?,
        make_envs(&env, ppo_cfg.n_envs)?,
    )?
    .with_anchor(AgentNet::new(models::Agent::new(&cfg, 1)?)?)?;
    ppo.iterate()?;
    let t0 = Instant::now();
    let start = ppo.timesteps();
    let (mut rollout_s, mut plant_s, mut anchor_s, mut update_s) = (0.0, 0.0, 0.0, 0.0);
    for _ in 0..iterations {
        ppo.iterate()?;
        let s = ppo.last_stats();
        rollout_s += s.rollout_s;
        plant_s += s.plant_s;
        anchor_s += s.anchor_s;
        update_s += s.update_s;
    }
    Ok(Throughput {
        method: m,
        encoder_training: training,
        steps: ppo.timesteps() - start,
        secs: t0.elapsed().as_secs_f64(),
        rollout_s,
        plant_s,
        anchor_s,
        update_s,
        cfg: ppo_cfg,
    })
}
