//! The real plant as a [`SacEnv`]: `Env` with the training preset (curriculum, per-step
//! blackouts, training faults), the navigation estimate from `gnc::nav::NavFilter` built as the
//! SIL executive builds it, and the PPO trainers' MPC teacher (`teacher::Labeller`: privileged
//! state, attitude reference re-anchored every decision) as the warm-start teacher.

use std::sync::Arc;

use fsw::icd::{ActuatorCommand, NavEstimate, ACTION_DIM};
use gnc::attitude::quat_from_icd;
use gnc::nav::{NavConfig, NavFilter};
use models::features::{imu_features, radiation_features, IMU_FEATURES};
use nalgebra::UnitQuaternion;

use super::cnn_nets::{CompactCamera, PlantObs, VEC_FEATURES};
use super::trainer::{EnvStep, SacEnv};
use crate::error::{Result, TrainError};
use crate::teacher::{Approach, Labeller};
use sim_harness::config::EnvConfig;
use sim_harness::env::{Env, Observation};
use sim_harness::sensors::camera::RgbdImage;
use sim_harness::sensors::lidar::LidarScan;

/// Compact frames of the last step, reused while the sensor has not refreshed.
#[derive(Default)]
struct FrameCache {
    lidar: Option<(Arc<LidarScan>, Arc<Vec<u8>>)>,
    camera: Option<(Arc<RgbdImage>, Arc<CompactCamera>)>,
}

// TODO(merge): use sil::obs_bridge — this is the plant → model observation conversion of
// `sil::learned` (hit counts, RGB-D pixels, imu_features(imu, nav), radiation_features), kept
// compact for the replay buffer (u8 counts, u8 RGB, u16 mm depth).
fn compact_obs(obs: &Observation, nav: &NavEstimate, cache: &mut FrameCache) -> PlantObs {
    let lidar = match &cache.lidar {
        Some((src, c)) if Arc::ptr_eq(src, &obs.lidar) => Arc::clone(c),
        _ => {
            let c = Arc::new(
                obs.lidar
                    .grid
                    .as_slice()
                    .iter()
                    .map(|&n| n.min(255) as u8)
                    .collect::<Vec<u8>>(),
            );
            cache.lidar = Some((Arc::clone(&obs.lidar), Arc::clone(&c)));
            c
        }
    };
    let camera = match &cache.camera {
        Some((src, c)) if Arc::ptr_eq(src, &obs.camera) => Arc::clone(c),
        _ => {
            let c = Arc::new(CompactCamera::from_pixels(&obs.camera.pixels));
            cache.camera = Some((Arc::clone(&obs.camera), Arc::clone(&c)));
            c
        }
    };
    let mut vector = [0.0f32; VEC_FEATURES];
    vector[..IMU_FEATURES].copy_from_slice(&imu_features(&obs.frame.imu, nav));
    vector[IMU_FEATURES..].copy_from_slice(&radiation_features(&obs.frame.radiation));
    PlantObs {
        lidar,
        camera,
        vector,
    }
}

/// The plant, its navigation filter and the teacher.
pub struct PlantSacEnv {
    env: Env,
    nav_cfg: NavConfig,
    nav: Option<NavFilter>,
    est: NavEstimate,
    obs: Option<Observation>,
    teacher: Option<Labeller>,
    teacher_approach: Approach,
    cache: FrameCache,
}

impl PlantSacEnv {
    /// The training plant (`EnvConfig::train()` unless given another), the default filter and
    /// the teacher MPC's final approach.
    pub fn new(cfg: EnvConfig, nav: NavConfig, teacher_approach: Approach) -> Result<Self> {
        Ok(PlantSacEnv {
            env: Env::new(cfg)?,
            nav_cfg: nav,
            nav: None,
            est: NavEstimate::default(),
            obs: None,
            teacher: None,
            teacher_approach,
            cache: FrameCache::default(),
        })
    }

    /// The plant.
    pub fn env(&self) -> &Env {
        &self.env
    }

    fn observe(&mut self, obs: Observation) -> Result<PlantObs> {
        let nav = self
            .nav
            .as_mut()
            .ok_or(TrainError::Sim(sim_harness::error::SimError::NotReset))?;
        self.est = nav.step(&obs.frame).estimate;
        let o = compact_obs(&obs, &self.est, &mut self.cache);
        self.obs = Some(obs);
        Ok(o)
    }
}

impl SacEnv for PlantSacEnv {
    type Obs = PlantObs;

    fn reset(&mut self, seed: u64, timesteps: u64) -> Result<PlantObs> {
        self.env.set_training_timesteps(timesteps);
        let (obs, _) = self.env.reset(seed);
        let truth = self
            .env
            .plant()
            .map(|p| p.vehicle_state())
            .ok_or(TrainError::Sim(sim_harness::error::SimError::NotReset))?;
        // As `sil::executive::fly`: attitude prior from the hand-over attitude, position from
        // the first beacon fix.
        let q0 = quat_from_icd(&truth.att_q_ib).unwrap_or_else(UnitQuaternion::identity);
        self.nav =
            Some(NavFilter::new(self.nav_cfg, q0).map_err(|e| TrainError::Setup(e.to_string()))?);
        self.teacher = None;
        self.cache = FrameCache::default();
        self.observe(obs)
    }

    fn step(&mut self, action: &[f32]) -> Result<EnvStep<PlantObs>> {
        let a = <[f32; ACTION_DIM]>::try_from(action)
            .map_err(|_| TrainError::Config(format!("action of width {}", action.len())))?;
        let s = self.env.step(&ActuatorCommand::from_array(a), false)?;
        let (reward, terminated, truncated, success) =
            (s.reward, s.terminated, s.truncated, s.info.success);
        Ok(EnvStep {
            obs: self.observe(s.obs)?,
            reward,
            terminated,
            truncated,
            success,
        })
    }

    fn teacher_action(&mut self) -> Result<Vec<f32>> {
        self.teacher_observe()?;
        let t = self
            .teacher
            .as_mut()
            .ok_or(TrainError::Sim(sim_harness::error::SimError::NotReset))?;
        Ok(t.label(&self.env)
            .map_err(|e| TrainError::Setup(e.to_string()))?
            .to_vec())
    }

    fn teacher_observe(&mut self) -> Result<()> {
        if self.teacher.is_none() {
            self.teacher = Some(
                Labeller::new(self.teacher_approach)
                    .map_err(|e| TrainError::Setup(e.to_string()))?,
            );
        }
        let (Some(t), Some(obs)) = (self.teacher.as_mut(), self.obs.as_ref()) else {
            return Err(TrainError::Sim(sim_harness::error::SimError::NotReset));
        };
        t.observe(obs);
        Ok(())
    }

    fn identity(&self) -> String {
        format!("teacher_approach={}", self.teacher_approach.name())
    }

    /// Checkpoints before the record were all taught by the exponential approach (the only
    /// one then).
    fn legacy_identity(&self) -> String {
        format!("teacher_approach={}", Approach::Exponential.name())
    }
}
