//! Which network each trained method is (SPEC §3, Table I and II), and the PPO settings of the
//! real run.

use models::config::{AgentConfig, Preset};

use super::error::{Result, TrainError};
use super::ppo::PpoConfig;
use sim_harness::sil::Method;

/// The agent config `method` trains at `preset`: Table II's ablations are config variants.
pub fn agent_config(method: Method, preset: Preset) -> Result<AgentConfig> {
    Ok(match method {
        Method::TaPpo => AgentConfig::ta_ppo(preset),
        Method::PpoCnn => AgentConfig::vanilla_ppo(preset),
        Method::TaPpoNoVit => AgentConfig::without_vit(preset),
        Method::TaPpoNoLstm => AgentConfig::without_lstm(preset),
        Method::TaPpoNoFdrm => AgentConfig {
            vae: None,
            ..AgentConfig::ta_ppo(preset)
        },
        Method::TaPpoNoVitNoLstm => {
            let mut c = AgentConfig::without_vit(preset);
            c.actor_critic.use_lstm = false;
            c
        }
        other => {
            return Err(TrainError::Config(format!(
                "`{}` is not trained by PPO",
                other.name()
            )))
        }
    })
}

/// The PPO settings of a plant run (ours, for the 2-core CPU): 2 environments × 128 steps per
/// rollout (two, so that a short budget still finishes 2,400-decision episodes), 2 epochs over
/// minibatches of 128, critic sequences of 16 for the LSTM critic, each minibatch's gradient
/// computed in two shards side by side (one per core).
pub fn plant_ppo_config(total_timesteps: u64, seed: u64, recurrent: bool) -> PpoConfig {
    PpoConfig {
        n_envs: 2,
        n_steps: 128,
        seq_len: if recurrent { 16 } else { 1 },
        n_epochs: 2,
        minibatch_size: 128,
        learning_rate: 1e-4,
        grad_shards: 2,
        ..PpoConfig::paper(total_timesteps, seed)
    }
}
