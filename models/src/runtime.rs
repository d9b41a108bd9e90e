//! The flight-loop inference runtime: weights loaded once, then one call per decision
//! (observation → z_perct → action, value, anomaly scores), with the critic's LSTM state carried
//! between calls and reset at episode start. Nothing is cached across calls, so the live heap
//! stays flat (MOD tests check it under a counting allocator).

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use fsw::icd::{ActuatorCommand, AnomalyScores, ACTION_DIM};

use crate::actor_critic::LstmState;
use crate::agent::Agent;
use crate::detector::scores_from_latents;
use crate::error::{ModelError, Result};
use crate::features::{
    single_input, validate_observation, Observation, IMU_FEATURES, RADIATION_FEATURES,
};
use crate::params::ParamMode;

/// What one decision produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The policy's mean action, clipped to [−1, 1] (the deterministic flight action).
    pub action: ActuatorCommand,
    /// The critic's value estimate V(z).
    pub value: f32,
    /// The detector's scores, if the agent has a detector.
    pub scores: Option<AnomalyScores>,
}

/// Wall-clock time of each module in one decision.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ModuleTimes {
    /// Tokenizers + encoder → z_perct (the paper's "ViT").
    pub perception: Duration,
    /// Actor and critic (the paper's "policy").
    pub policy: Duration,
    /// The VAE scores of z_perct and of each channel's latent (the paper's "FDRM").
    pub detector: Duration,
}

/// A loaded agent ready to fly. The weights are shared ([`InferenceRuntime::fork`] gives a
/// second runtime over the same weights with its own copy of the recurrent state).
#[derive(Debug)]
pub struct InferenceRuntime {
    agent: Arc<Agent>,
    state: LstmState,
    lidar_dims: [usize; 4],
    camera_dims: [usize; 4],
    /// Score each channel too (its VAE on its latent from the decision's one encoder pass).
    channel_scores: bool,
}

impl InferenceRuntime {
    /// Wraps an agent (its weights already in place).
    pub fn new(agent: Agent) -> Result<Self> {
        let (grid, cam, ch, imu, rad) = agent.encoder.input_shape();
        if imu != IMU_FEATURES || rad != RADIATION_FEATURES {
            return Err(ModelError::Config(format!(
                "encoder expects IMU/radiation widths {imu}/{rad}, features are {IMU_FEATURES}/{RADIATION_FEATURES}"
            )));
        }
        let state = agent.critic.initial_state(1)?;
        Ok(InferenceRuntime {
            agent: Arc::new(agent),
            state,
            lidar_dims: [1, grid[0], grid[1], grid[2]],
            camera_dims: [1, cam[1], cam[0], ch],
            channel_scores: true,
        })
    }

    /// Loads a weights file (config from its metadata) once, at init, for inference.
    pub fn load(path: &Path) -> Result<Self> {
        Self::new(Agent::load_inference(path)?)
    }

    /// [`InferenceRuntime::load`] from the file's bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        Self::new(Agent::from_bytes_with_mode(bytes, ParamMode::Inference)?)
    }

    /// The agent.
    pub fn agent(&self) -> &Agent {
        &self.agent
    }

    /// A runtime over the same weights whose recurrent state starts as this one's now: from
    /// here on the two decide independently, and each decides exactly as this one would.
    pub fn fork(&self) -> Self {
        InferenceRuntime {
            agent: Arc::clone(&self.agent),
            state: self.state.clone(),
            lidar_dims: self.lidar_dims,
            camera_dims: self.camera_dims,
            channel_scores: self.channel_scores,
        }
    }

    /// Whether decisions score each channel (on by default; zero without channel VAEs). Off, the
    /// detector scores z_perct alone and the channel scores are zero: for a stack whose channel
    /// evidence comes from elsewhere.
    pub fn set_channel_scores(&mut self, on: bool) {
        self.channel_scores = on;
    }

    /// Whether decisions score each channel ([`Self::set_channel_scores`]).
    pub fn channel_scores(&self) -> bool {
        self.channel_scores
    }

    /// Values the LiDAR grid must hold.
    pub fn lidar_len(&self) -> usize {
        self.lidar_dims.iter().product()
    }

    /// Values the camera frame must hold.
    pub fn camera_len(&self) -> usize {
        self.camera_dims.iter().product()
    }

    /// Zeroes the critic's recurrent state (call at episode start).
    pub fn reset_episode(&mut self) -> Result<()> {
        self.state = self.agent.critic.initial_state(1)?;
        Ok(())
    }

    /// One decision.
    pub fn decide(&mut self, obs: &Observation<'_>) -> Result<Decision> {
        Ok(self.decide_timed(obs)?.0)
    }

    /// One decision with the time each module took.
    pub fn decide_timed(&mut self, obs: &Observation<'_>) -> Result<(Decision, ModuleTimes)> {
        validate_observation(obs, self.lidar_len(), self.camera_len())?;
        let dev = self.agent.store().device().clone();
        let t0 = Instant::now();
        let input = single_input(obs, &self.lidar_dims, &self.camera_dims, &dev)?;
        // One encoder pass; each channel's latent is pooled from it only where a channel VAE
        // will score it (the same z_perct bits either way).
        let channel_vaes = match (self.channel_scores, &self.agent.vae) {
            (true, Some(_)) => self.agent.channel_vaes.as_ref(),
            _ => None,
        };
        let features = self.agent.encoder.features(&input)?;
        let (z, z_channel) = match channel_vaes {
            Some(_) => {
                let l = self.agent.encoder.latents_from(&features)?;
                (l.z_perct, Some(l.z_channel))
            }
            None => (self.agent.encoder.z_from(&features)?, None),
        };
        let z = &z;
        let t1 = Instant::now();
        let mean = self
            .agent
            .actor
            .mean(z)?
            .clamp(-1.0f32, 1.0f32)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let (value, next) = self.agent.critic.step(z, &self.state)?;
        let value = value.flatten_all()?.to_vec1::<f32>()?;
        let t2 = Instant::now();
        let channels = channel_vaes.zip(z_channel.as_ref());
        let scores = match &self.agent.vae {
            Some(vae) => scores_from_latents(vae, z, channels)?.first().copied(),
            None => None,
        };
        let t3 = Instant::now();
        let (Ok(a), [value]) = (
            <[f32; ACTION_DIM]>::try_from(mean.as_slice()),
            value.as_slice(),
        ) else {
            return Err(ModelError::Config(
                "policy head output has the wrong width".into(),
            ));
        };
        if !(a.iter().all(|v| v.is_finite()) && value.is_finite()) {
            return Err(ModelError::Input {
                name: "decision",
                reason: "network produced a non-finite action or value".into(),
            });
        }
        // Detached: the state would otherwise hold this decision's autograd graph, and through
        // it every earlier decision's (a leak of ~360 KB per decision at the small preset).
        self.state = LstmState {
            h: next.h.detach(),
            c: next.c.detach(),
        };
        Ok((
            Decision {
                action: ActuatorCommand::from_array(a),
                value: *value,
                scores,
            },
            ModuleTimes {
                perception: t1 - t0,
                policy: t2 - t1,
                detector: t3 - t2,
            },
        ))
    }
}
