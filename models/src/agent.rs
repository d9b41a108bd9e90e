//! An on-policy agent (TA-PPO, its Table II ablations, vanilla PPO): encoder, actor, critic and
//! optional VAE detector over one parameter store, with strict weight files.

use std::path::Path;

use crate::actor_critic::{Actor, Critic};
use crate::channel_vae::ChannelVaes;
use crate::config::AgentConfig;
use crate::encoder::Encoder;
use crate::error::{ModelError, Result};
use crate::params::{ParamMode, ParamStore};
use crate::vae::Vae;
use crate::weights;

/// The weight-file kind of an [`Agent`].
pub const AGENT_KIND: &str = "agent";

/// Encoder + actor-critic (+ detector).
#[derive(Debug)]
pub struct Agent {
    cfg: AgentConfig,
    store: ParamStore,
    /// The perception encoder (ViT or CNN).
    pub encoder: Encoder,
    /// The Gaussian actor.
    pub actor: Actor,
    /// The critic.
    pub critic: Critic,
    /// The fault detector's VAE on z_perct, if configured.
    pub vae: Option<Vae>,
    /// The per-channel VAEs, if configured (registered last, so adding them leaves every other
    /// parameter's initial value as it was).
    pub channel_vaes: Option<ChannelVaes>,
}

impl Agent {
    /// Builds the agent with parameters initialized from `seed`.
    pub fn new(cfg: &AgentConfig, seed: u64) -> Result<Self> {
        Self::with_mode(cfg, seed, ParamMode::Train)
    }

    /// Builds the agent for inference only (no autograd graph; see [`ParamMode`]).
    pub fn new_inference(cfg: &AgentConfig, seed: u64) -> Result<Self> {
        Self::with_mode(cfg, seed, ParamMode::Inference)
    }

    /// Builds the agent with parameters in `mode`.
    pub fn with_mode(cfg: &AgentConfig, seed: u64, mode: ParamMode) -> Result<Self> {
        Self::build(cfg, ParamStore::with_mode(seed, mode))
    }

    /// The agent of `cfg` with its parameters registered in `store`.
    fn build(cfg: &AgentConfig, mut store: ParamStore) -> Result<Self> {
        cfg.validate()?;
        let encoder = Encoder::new(&mut store, &cfg.encoder, cfg.obs_norm.as_ref())?;
        let actor = Actor::new(&mut store, &cfg.actor_critic)?;
        let critic = Critic::new(&mut store, &cfg.actor_critic)?;
        let vae = cfg
            .vae
            .as_ref()
            .map(|v| Vae::new(&mut store, v))
            .transpose()?;
        let channel_vaes = cfg
            .channel_vae
            .as_ref()
            .map(|v| ChannelVaes::new(&mut store, v))
            .transpose()?;
        Ok(Agent {
            cfg: cfg.clone(),
            store,
            encoder,
            actor,
            critic,
            vae,
            channel_vaes,
        })
    }

    /// This agent with per-channel VAEs of its VAE's shape added (initialized from `seed`) and
    /// every existing parameter copied over bit for bit; an agent that has them already is
    /// returned as a copy. Refused for an agent without a VAE.
    pub fn with_channel_vaes(&self, seed: u64) -> Result<Agent> {
        let Some(vae) = &self.cfg.vae else {
            return Err(ModelError::Config(
                "channel VAEs need the VAE on z_perct beside them".into(),
            ));
        };
        let cfg = AgentConfig {
            channel_vae: Some(self.cfg.channel_vae.clone().unwrap_or_else(|| vae.clone())),
            ..self.cfg.clone()
        };
        let out = Agent::with_mode(&cfg, seed, self.store.mode())?;
        for (name, var) in self.store.vars() {
            let Some(target) = out.store.vars().get(name) else {
                return Err(ModelError::Config(format!(
                    "parameter `{name}` has no place in the agent with channel VAEs"
                )));
            };
            target.set(var.as_tensor())?;
        }
        out.store.refresh_transposed()?;
        Ok(out)
    }

    /// The configuration.
    pub fn config(&self) -> &AgentConfig {
        &self.cfg
    }

    /// Refuses an agent no flight can run: a decision steps the critic (its LSTM state and
    /// value), and an asymmetric critic (`critic_privileged > 0`, `aeronav train
    /// --asymmetric-critic`) reads plant state that only the simulator has. Without this check
    /// the decision fails every cycle and the flight core flies the MPC fallback instead, so a
    /// campaign would report the MPC's flight as the policy's.
    pub fn check_flyable(&self) -> Result<()> {
        let k = self.cfg.actor_critic.critic_privileged;
        if k > 0 {
            return Err(ModelError::Config(format!(
                "the critic reads {k} privileged plant features that no flight has (an \
                 --asymmetric-critic file): it trains and probes on the plant, it does not fly"
            )));
        }
        Ok(())
    }

    /// Every parameter.
    pub fn store(&self) -> &ParamStore {
        &self.store
    }

    /// Writes the weights and config as safetensors.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        Ok(weights::to_bytes(
            &self.store,
            AGENT_KIND,
            &self.cfg.to_json(),
        )?)
    }

    /// Saves to `path`.
    pub fn save(&self, path: &Path) -> Result<()> {
        Ok(weights::write(path, &self.to_bytes()?)?)
    }

    /// Replaces every parameter with the file's, which must come from this exact config; on
    /// any error nothing has changed.
    pub fn load_bytes_into(&mut self, bytes: &[u8]) -> Result<()> {
        let file = weights::parse(bytes)?;
        weights::check_against(&file, &self.store, AGENT_KIND, &self.cfg.to_json())?;
        Ok(weights::assign(&file, &self.store)?)
    }

    /// Builds the agent a file describes (its config from the metadata) and loads its weights.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        Self::from_bytes_with_mode(bytes, ParamMode::Train)
    }

    /// [`Agent::from_bytes`] with parameters in `mode`.
    pub fn from_bytes_with_mode(bytes: &[u8], mode: ParamMode) -> Result<Self> {
        let file = weights::parse(bytes)?;
        let cfg_json = file.meta(weights::META_CONFIG)?;
        let cfg: AgentConfig = serde_json::from_str(cfg_json).map_err(|e| {
            ModelError::Weights(weights::WeightsError::BadMetadata {
                key: weights::META_CONFIG,
                reason: format!("not an agent config ({e})"),
            })
        })?;
        // The file's own values bound the network its config may build (MOD-021).
        let agent = Agent::build(&cfg, ParamStore::with_limit(0, mode, file.value_count()))?;
        weights::check_against(&file, &agent.store, AGENT_KIND, &cfg.to_json())?;
        weights::assign(&file, &agent.store)?;
        Ok(agent)
    }

    /// [`Agent::from_bytes`] of a file.
    pub fn load(path: &Path) -> Result<Self> {
        Self::from_bytes(&weights::read(path)?)
    }

    /// [`Agent::load`] for inference.
    pub fn load_inference(path: &Path) -> Result<Self> {
        Self::from_bytes_with_mode(&weights::read(path)?, ParamMode::Inference)
    }
}
