//! The flight-loop inference runtime: weights loaded once, then one call per decision
//! (observation → z_perct → action, value, anomaly scores), with the critic's LSTM state carried
//! between calls and reset at episode start. Nothing is cached across calls, so the live heap
//! stays flat (MOD tests check it under a counting allocator).

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use candle_core::Tensor;
use fsw::icd::NUM_CHANNELS;

use fsw::icd::{ActuatorCommand, AnomalyScores, ACTION_DIM};

use crate::actor_critic::LstmState;
use crate::agent::Agent;
use crate::detector::scores_from_latents;
use crate::error::{ModelError, Result};
use crate::features::{
    single_input, validate_observation, Observation, IMU_FEATURES, RADIATION_FEATURES,
};
use crate::params::ParamMode;

/// Each channel's latent from one encoder pass.
type ChannelLatents = [Tensor; NUM_CHANNELS];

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
    /// z_perct of the frame [`InferenceRuntime::perceive`] encoded, until [`InferenceRuntime::act`].
    perceived: Option<Tensor>,
}

impl InferenceRuntime {
    /// Wraps an agent (its weights already in place).
    pub fn new(agent: Agent) -> Result<Self> {
        agent.check_flyable()?;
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
            perceived: None,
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
            perceived: self.perceived.clone(),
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

    /// One decision: [`Self::perceive`] then [`Self::act`] in one call.
    pub fn decide(&mut self, obs: &Observation<'_>) -> Result<Decision> {
        Ok(self.decide_timed(obs)?.0)
    }

    /// One decision with the time each module took. The recurrent state moves only when the
    /// decision succeeds.
    pub fn decide_timed(&mut self, obs: &Observation<'_>) -> Result<(Decision, ModuleTimes)> {
        let t0 = Instant::now();
        let (z, z_channel) = self.encode(obs)?;
        let t1 = Instant::now();
        let (action, value, next) = self.heads(&z)?;
        let t2 = Instant::now();
        let scores = self.detect(&z, z_channel.as_ref())?;
        let t3 = Instant::now();
        self.state = next;
        Ok((
            Decision {
                action,
                value,
                scores,
            },
            ModuleTimes {
                perception: t1 - t0,
                policy: t2 - t1,
                detector: t3 - t2,
            },
        ))
    }

    /// The perception half of a decision: tokenizers, encoder and detector on `obs`, z_perct held
    /// for [`Self::act`]. Returns the detector's scores (`None` without a detector). A failure
    /// holds nothing, so the next `act` is refused.
    pub fn perceive(&mut self, obs: &Observation<'_>) -> Result<Option<AnomalyScores>> {
        self.perceived = None;
        let (z, z_channel) = self.encode(obs)?;
        let scores = self.detect(&z, z_channel.as_ref())?;
        self.perceived = Some(z);
        Ok(scores)
    }

    /// The policy half: the actor's mean action and the critic's value (its LSTM stepped) on the
    /// z_perct [`Self::perceive`] held; the same bits as [`Self::decide`] on that frame.
    pub fn act(&mut self) -> Result<(ActuatorCommand, f32)> {
        let z = self.perceived.take().ok_or(ModelError::NotPerceived)?;
        let (action, value, next) = self.heads(&z)?;
        self.state = next;
        Ok((action, value))
    }

    /// z_perct of `obs`, and each channel's latent where a channel VAE will score it (one
    /// encoder pass; the same z_perct bits either way).
    fn encode(&self, obs: &Observation<'_>) -> Result<(Tensor, Option<ChannelLatents>)> {
        validate_observation(obs, self.lidar_len(), self.camera_len())?;
        let dev = self.agent.store().device().clone();
        let input = single_input(obs, &self.lidar_dims, &self.camera_dims, &dev)?;
        let features = self.agent.encoder.features(&input)?;
        if self.channel_vaes().is_some() {
            let l = self.agent.encoder.latents_from(&features)?;
            Ok((l.z_perct, Some(l.z_channel)))
        } else {
            Ok((self.agent.encoder.z_from(&features)?, None))
        }
    }

    /// The channel VAEs a decision scores with, if any.
    fn channel_vaes(&self) -> Option<&crate::channel_vae::ChannelVaes> {
        match (self.channel_scores, &self.agent.vae) {
            (true, Some(_)) => self.agent.channel_vaes.as_ref(),
            _ => None,
        }
    }

    /// Actor mean (clipped to ±1), critic value and the LSTM's next state, checked finite.
    fn heads(&self, z: &Tensor) -> Result<(ActuatorCommand, f32, LstmState)> {
        let mean = self
            .agent
            .actor
            .mean(z)?
            .clamp(-1.0f32, 1.0f32)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let (value, next) = self.agent.critic.step(z, &self.state)?;
        let value = value.flatten_all()?.to_vec1::<f32>()?;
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
        let next = LstmState {
            h: next.h.detach(),
            c: next.c.detach(),
        };
        Ok((ActuatorCommand::from_array(a), *value, next))
    }

    /// The VAE's scores of z_perct (and of each channel's latent, when scored).
    fn detect(
        &self,
        z: &Tensor,
        z_channel: Option<&ChannelLatents>,
    ) -> Result<Option<AnomalyScores>> {
        match &self.agent.vae {
            Some(vae) => Ok(
                scores_from_latents(vae, z, self.channel_vaes().zip(z_channel))?
                    .first()
                    .copied(),
            ),
            None => Ok(None),
        }
    }
}
