//! The real plant as a PPO environment, and `models::Agent` as a PPO network.
//!
//! Each decision sees what the SIL executive's learned pilot sees (`sil::executive::fly`): the
//! plant's frame goes through a `gnc::nav::NavFilter` built the same way (attitude prior from
//! the release attitude, position from the first beacon fix), and the model observation comes
//! from the same `sil::obs_bridge` conversion. The flight core is not in the loop: the action
//! is flown as the policy gives it (the plant clips it to [−1, 1]).

use candle_core::Tensor;
use fsw::icd::{ActuatorCommand, NavEstimate, ACTION_DIM};
use gnc::attitude::quat_from_icd;
use gnc::nav::{NavConfig, NavFilter};
use models::actor_critic::{Actor, Critic};
use models::features::{imu_features, radiation_features, IMU_FEATURES, RADIATION_FEATURES};
use models::obs_norm::{InputMoments, ObsNorm};
use models::params::ParamStore;
use models::tokenizers::PerceptionInput;
use models::Agent;
use nalgebra::UnitQuaternion;

use super::error::{Result, TrainError};
use super::ppo::{EnvStep, PolicyNet, TrainEnv};
use super::privileged::{privileged_state, PRIVILEGED_FEATURES};
use sim_harness::config::EnvConfig;
use sim_harness::env::{Env, Observation};
use sim_harness::randomization::Curriculum;
use stack::bridge::{fill_bulk, model_observation};

/// The navigation filter settings the SIL flies with.
pub fn sil_nav_config() -> NavConfig {
    sim_harness::sil::SilConfig::evaluation(EnvConfig::train())
        .stack
        .nav
}

/// One decision's input: the plant observation and the navigation estimate of that cycle.
#[derive(Debug, Clone)]
pub struct PlantObs {
    /// The plant's observation (bulk payloads shared, not copied).
    pub obs: Observation,
    /// The navigation filter's estimate after this frame.
    pub nav: NavEstimate,
    /// The simulator's truth for an asymmetric critic ([`privileged_state`]); the actor never
    /// reads it.
    pub privileged: [f32; PRIVILEGED_FEATURES],
}

/// The plant with its navigation filter.
pub struct PlantEnv {
    env: Env,
    nav_cfg: NavConfig,
    nav: Option<NavFilter>,
}

impl PlantEnv {
    /// A plant with `cfg` (validated) and the filter settings `nav_cfg`.
    pub fn new(cfg: EnvConfig, nav_cfg: NavConfig) -> Result<Self> {
        Ok(PlantEnv {
            env: Env::new(cfg)?,
            nav_cfg,
            nav: None,
        })
    }

    /// The environment (teacher access to the truth).
    pub fn env(&self) -> &Env {
        &self.env
    }

    fn observe(&mut self, obs: Observation) -> Result<PlantObs> {
        let nav = self.nav.as_mut().ok_or(TrainError::Setup(
            "navigation filter used before reset".into(),
        ))?;
        let est = nav.step(&obs.frame).estimate;
        let privileged = privileged_state(&self.env, obs.frame.stamp_us);
        Ok(PlantObs {
            obs,
            nav: est,
            privileged,
        })
    }

    /// Applies `action`, also returning the plant's full step info.
    pub fn step_full(
        &mut self,
        action: &[f32],
    ) -> Result<(EnvStep<PlantObs>, sim_harness::env::StepInfo)> {
        let mut a = [0.0f32; ACTION_DIM];
        for (d, s) in a.iter_mut().zip(action) {
            *d = s.clamp(-1.0, 1.0);
        }
        let step = self.env.step(&ActuatorCommand::from_array(a), false)?;
        let info = step.info.clone();
        let obs = self.observe(step.obs)?;
        Ok((
            EnvStep {
                obs,
                reward: step.reward,
                terminated: step.terminated,
                truncated: step.truncated,
                success: step.info.success,
            },
            info,
        ))
    }
}

impl TrainEnv for PlantEnv {
    type Obs = PlantObs;

    fn reset(&mut self, seed: u64, timesteps: u64) -> Result<PlantObs> {
        self.env.set_training_timesteps(timesteps);
        let (obs, _) = self.env.reset(seed);
        let truth0 = self
            .env
            .plant()
            .map(|p| p.vehicle_state())
            .ok_or(TrainError::Setup("plant not reset".into()))?;
        let q0 = quat_from_icd(&truth0.att_q_ib).unwrap_or_else(UnitQuaternion::identity);
        self.nav =
            Some(NavFilter::new(self.nav_cfg, q0).map_err(|e| TrainError::Setup(e.to_string()))?);
        self.observe(obs)
    }

    fn step(&mut self, action: &[f32]) -> Result<EnvStep<PlantObs>> {
        Ok(self.step_full(action)?.0)
    }

    /// The curriculum and the reward's terminal terms: `aeronav train --ppo-noise-start`,
    /// `--failure-penalty` and `--success-bonus` move them, so a resume with other values is
    /// refused rather than silently mixing two schedules or two rewards in one run.
    fn identity(&self) -> String {
        let cfg = self.env.config();
        let mut id = curriculum_identity(&cfg.curriculum);
        // Only non-zero terms are named, so checkpoints of equation (4) keep their identity.
        if cfg.reward.failure != 0.0 {
            id.push_str(&format!(" failure_penalty={}", cfg.reward.failure));
        }
        if cfg.reward.success != 0.0 {
            id.push_str(&format!(" success_bonus={}", cfg.reward.success));
        }
        id
    }

    /// Checkpoints before the record all started at the default scale (there was no flag then).
    fn legacy_identity(&self) -> String {
        curriculum_identity(&Curriculum {
            start_scale: Curriculum::default().start_scale,
            ..self.env.config().curriculum
        })
    }
}

/// `f32`'s `Display` is the shortest text that reads back to the same bits, so two identities
/// are equal exactly when the curricula are.
fn curriculum_identity(c: &Curriculum) -> String {
    format!(
        "curriculum start_scale={} end_scale={} ramp_timesteps={}",
        c.start_scale, c.end_scale, c.ramp_timesteps
    )
}

/// `models::Agent` behind [`PolicyNet`].
#[derive(Debug)]
pub struct AgentNet {
    agent: Agent,
    lidar_len: usize,
    camera_len: usize,
    lidar_dims: [usize; 3],
    camera_dims: [usize; 3],
}

impl AgentNet {
    /// Wraps `agent` (its encoder must read the plant's sensor sizes).
    pub fn new(agent: Agent) -> Result<Self> {
        let (grid, cam, ch, imu, rad) = agent.encoder.input_shape();
        if imu != IMU_FEATURES || rad != RADIATION_FEATURES {
            return Err(TrainError::Config("encoder feature widths".into()));
        }
        Ok(AgentNet {
            agent,
            lidar_len: grid.iter().product(),
            camera_len: cam[0] * cam[1] * ch,
            lidar_dims: grid,
            camera_dims: [cam[1], cam[0], ch],
        })
    }

    /// The agent.
    pub fn agent(&self) -> &Agent {
        &self.agent
    }

    /// The LiDAR and camera buffers of a batch, through the SIL's own conversion.
    fn bulk(&self, obs: &[&PlantObs]) -> Result<(Vec<f32>, Vec<f32>)> {
        let b = obs.len();
        let mut lidar = vec![0.0f32; b * self.lidar_len];
        let mut camera = vec![0.0f32; b * self.camera_len];
        for (i, o) in obs.iter().enumerate() {
            let l = &mut lidar[i * self.lidar_len..(i + 1) * self.lidar_len];
            let c = &mut camera[i * self.camera_len..(i + 1) * self.camera_len];
            if !fill_bulk(&o.obs, l, c) {
                return Err(TrainError::Config(
                    "plant sensor sizes do not match the encoder (pick the matching preset)".into(),
                ));
            }
        }
        Ok((lidar, camera))
    }

    /// The perception input of a batch, through the SIL's own conversion.
    pub fn input(&self, obs: &[&PlantObs]) -> Result<PerceptionInput> {
        let b = obs.len();
        let (lidar, camera) = self.bulk(obs)?;
        let mut imu = Vec::with_capacity(b * IMU_FEATURES);
        let mut rad = Vec::with_capacity(b * RADIATION_FEATURES);
        for (i, o) in obs.iter().enumerate() {
            let l = &lidar[i * self.lidar_len..(i + 1) * self.lidar_len];
            let c = &camera[i * self.camera_len..(i + 1) * self.camera_len];
            let mo = model_observation(&o.obs, &o.nav, l, c);
            imu.extend_from_slice(&imu_features(&mo.imu, &mo.nav));
            rad.extend_from_slice(&radiation_features(&mo.radiation));
        }
        let dev = self.agent.store().device();
        let [gx, gy, gz] = self.lidar_dims;
        let [h, w, ch] = self.camera_dims;
        Ok(PerceptionInput {
            lidar: Tensor::from_vec(lidar, (b, gx, gy, gz), dev)?,
            camera: Tensor::from_vec(camera, (b, h, w, ch), dev)?,
            imu: Tensor::from_vec(imu, (b, IMU_FEATURES), dev)?,
            radiation: Tensor::from_vec(rad, (b, RADIATION_FEATURES), dev)?,
        })
    }

    /// The moments of the unscaled inputs over `obs`, chunk by chunk (a DAgger data set as
    /// one buffer would take gigabytes); `None` without input normalization or observations.
    fn input_moments(&self, obs: &[&PlantObs]) -> Result<Option<(&ObsNorm, InputMoments)>> {
        let Some(norm) = self.agent.encoder.obs_norm() else {
            return Ok(None);
        };
        let mut total: Option<InputMoments> = None;
        for chunk in obs.chunks(STATS_CHUNK) {
            let (lidar, camera) = self.bulk(chunk)?;
            let m = norm.moments(&lidar, &camera, chunk.len())?;
            total = Some(match total {
                None => m,
                Some(t) => t.merge(&m),
            });
        }
        Ok(total.map(|t| (norm, t)))
    }

    /// Sets the input statistics to those of `obs` (behaviour cloning: the data set being
    /// fitted); nothing without input normalization.
    pub fn fit_input_stats(&self, obs: &[&PlantObs]) -> Result<()> {
        if let Some((norm, m)) = self.input_moments(obs)? {
            norm.fit(&m)?;
        }
        Ok(())
    }
}

/// Observations per buffer when computing input statistics.
const STATS_CHUNK: usize = 256;

impl PolicyNet for AgentNet {
    type Obs = PlantObs;

    fn params(&self) -> &ParamStore {
        self.agent.store()
    }

    fn encode(&self, obs: &[&PlantObs]) -> Result<Tensor> {
        let input = self.input(obs)?;
        Ok(self.agent.encoder.forward(&input)?)
    }

    fn actor(&self) -> &Actor {
        &self.agent.actor
    }

    fn critic(&self) -> &Critic {
        &self.agent.critic
    }

    fn update_input_stats(&self, obs: &[&PlantObs]) -> Result<()> {
        if let Some((norm, m)) = self.input_moments(obs)? {
            norm.update(&m)?;
        }
        Ok(())
    }

    /// z ‖ the privileged state where the critic is asymmetric, z alone otherwise.
    fn critic_input(&self, z: &Tensor, obs: &[&PlantObs]) -> Result<Tensor> {
        match self.agent.config().actor_critic.critic_privileged {
            0 => Ok(z.clone()),
            PRIVILEGED_FEATURES => {
                let rows: Vec<f32> = obs.iter().flat_map(|o| o.privileged).collect();
                let s = Tensor::from_vec(rows, (obs.len(), PRIVILEGED_FEATURES), z.device())?;
                Ok(Tensor::cat(&[z, &s], 1)?)
            }
            k => Err(TrainError::Config(format!(
                "the critic reads {k} privileged features; the plant gives {PRIVILEGED_FEATURES}"
            ))),
        }
    }
}
