//! The environment with Gymnasium semantics: `reset(seed) -> (obs, info)` and
//! `step(action) -> (obs, reward, terminated, truncated, info)`.
//!
//! Observations are the ICD's [`SensorFrame`] plus the bulk LiDAR and RGB-D payloads, so the same
//! frames feed the flight core. Success, termination and truncation follow SPEC §4: terminated on
//! reaching the goal (0.5 m, no collision), on a collision, or on leaving the workspace;
//! truncated at 120 s.

use std::sync::Arc;

use rapier3d::math::{Pose, Rotation, Vector};

use fsw::icd::{
    ActuatorCommand, BeaconFix, Channel, ImuSample, SensorFrame, ACTION_DIM, MAX_FORCE_N,
    MAX_TORQUE_NM, NUM_CHANNELS,
};

use crate::config::EnvConfig;
use crate::debris::{self, DebrisSpec};
use crate::error::SimError;
use crate::faults::{self, ActiveFaults, FaultEffect, FaultEvent};
use crate::plant::{DebrisView, Plant, VehicleState};
use crate::randomization::EpisodeParams;
use crate::reward::{RewardTerms, StepEnd};
use crate::rng::{SimRng, Stream};
use crate::sensors::beacon::Beacon;
use crate::sensors::camera::{Camera, CameraNoise, Lighting, RgbdImage};
use crate::sensors::imu::Imu;
use crate::sensors::lidar::{Lidar, LidarNoise, LidarScan};
use crate::sensors::radiation::Dosimeter;

mod sensing;
use sensing::{counterfactual, Sensors, StepContext, StepFaults};

/// Glint event duration range, seconds (ours).
const GLINT_DURATION_S: (f64, f64) = (0.1, 0.5);

/// One step's observation: exactly the flight stack's input frame (the ICD header plus the
/// latest LiDAR sweep and RGB-D image), so the plant talks to the stack as a vehicle would.
pub type Observation = stack::SensorInput;

/// What `reset` reports about the episode.
#[derive(Debug, Clone, PartialEq)]
pub struct ResetInfo {
    /// The episode seed.
    pub seed: u64,
    /// Randomized parameters.
    pub params: EpisodeParams,
    /// Start position in `I`, metres.
    pub start_m: [f32; 3],
    /// Goal position in `I`, metres.
    pub goal_m: [f32; 3],
    /// Fragments placed.
    pub debris: usize,
    /// Of which near the start–goal segment.
    pub debris_near_segment: usize,
    /// The fault schedule (type, channels, onset, clear).
    pub faults: Vec<FaultEvent>,
}

/// What `step` reports besides the reward.
#[derive(Debug, Clone, PartialEq)]
pub struct StepInfo {
    /// Steps taken since reset.
    pub step: u32,
    /// Simulated time, seconds.
    pub time_s: f32,
    /// The four terms of equation (4) and their total.
    pub reward_terms: RewardTerms,
    /// Distance from the vehicle to the goal, metres.
    pub distance_to_goal_m: f32,
    /// Clearance to the nearest fragment, metres (capped at d_s + 1 m).
    pub clearance_m: f32,
    /// The vehicle hit a fragment this step.
    pub collided: bool,
    /// Reached the goal.
    pub success: bool,
    /// Left the workspace.
    pub out_of_workspace: bool,
    /// Some action component was outside [−1, 1] and was clipped.
    pub action_clipped: bool,
    /// Channels with a fault (scheduled or per-step blackout) in force this step.
    pub faulted: [bool; NUM_CHANNELS],
    /// The per-step training blackout of this step, if any.
    pub step_blackout: Option<Channel>,
    /// A radiation spike (natural or forced) is under way.
    pub radiation_spike: bool,
    /// Ground truth of the vehicle after the step.
    pub truth: VehicleState,
}

/// The Gymnasium step tuple.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Observation after the step.
    pub obs: Observation,
    /// With [`Env::set_clean_twin`], from the first scheduled fault's onset on: the observation
    /// the plant would have produced without the scheduled fault (same truth, same noise
    /// streams, same per-step blackouts and lighting); `None` otherwise.
    pub clean_obs: Option<Observation>,
    /// Reward R of equation (4).
    pub reward: f32,
    /// The episode ended (success, collision, out of workspace).
    pub terminated: bool,
    /// The episode hit the time limit.
    pub truncated: bool,
    /// Everything else.
    pub info: StepInfo,
}

struct Episode {
    plant: Plant,
    sensors: Sensors,
    /// From the first scheduled fault's onset, when asked for: the same sensors rendering the
    /// same steps without the scheduled fault (what the plant would have produced without it).
    twin: Option<Sensors>,
    want_twin: bool,
    beacon: Beacon,
    blackout_rng: SimRng,
    light_rng: SimRng,
    faults: Vec<FaultEvent>,
    bias_applied: Vec<bool>,
    params: EpisodeParams,
    goal: [f32; 3],
    step: u32,
    done: bool,
    d_prev: f32,
    glint_until_s: f64,
    views: Vec<DebrisView>,
}

/// Per-step observation extras the info needs.
struct ObsExtras {
    faulted: [bool; NUM_CHANNELS],
    step_blackout: Option<Channel>,
    radiation_spike: bool,
}

/// A scripted episode for [`Env::reset_scenario`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scenario {
    /// Start position in `I`, metres (the vehicle starts at rest).
    pub start_m: [f32; 3],
    /// Goal position in `I`, metres.
    pub goal_m: [f32; 3],
    /// Initial attitude `[w, x, y, z]`, body to inertial; `None` faces the goal.
    pub att_q_bi: Option<[f32; 4]>,
    /// The fragments.
    pub debris: Vec<DebrisSpec>,
}

/// One simulated vehicle in its debris field.
pub struct Env {
    cfg: EnvConfig,
    noise_scale: f32,
    clean_twin: bool,
    ep: Option<Episode>,
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// Validates an action: non-finite components are an error, the rest are clipped to [−1, 1].
pub fn sanitize_action(a: &ActuatorCommand) -> Result<([f32; ACTION_DIM], bool), SimError> {
    let mut v = a.to_array();
    let mut clipped = false;
    for (index, x) in v.iter_mut().enumerate() {
        if !x.is_finite() {
            return Err(SimError::NonFiniteAction { index, value: *x });
        }
        if x.abs() > 1.0 {
            *x = x.clamp(-1.0, 1.0);
            clipped = true;
        }
    }
    Ok((v, clipped))
}

/// The attitude (body to inertial) that points body +x from `start` at `goal`.
fn facing(start: [f32; 3], goal: [f32; 3]) -> Rotation {
    let to_goal = Vector::new(goal[0] - start[0], goal[1] - start[1], goal[2] - start[2])
        .normalize_or(Vector::X);
    Rotation::from_rotation_arc(Vector::X, to_goal)
}

fn sample_start_goal(cfg: &EnvConfig, rng: &mut SimRng) -> ([f32; 3], [f32; 3]) {
    let w = &cfg.world;
    let lim = (w.half_extent_m - w.placement_margin_m) as f64;
    let d = rng.uniform(w.goal_distance_m.0 as f64, w.goal_distance_m.1 as f64);
    for _ in 0..1000 {
        let s = [
            rng.uniform(-lim, lim),
            rng.uniform(-lim, lim),
            rng.uniform(-lim, lim),
        ];
        let u = rng.unit_vector();
        let g = [s[0] + d * u[0], s[1] + d * u[1], s[2] + d * u[2]];
        if g.iter().all(|c| c.abs() <= lim) {
            return (
                [s[0] as f32, s[1] as f32, s[2] as f32],
                [g[0] as f32, g[1] as f32, g[2] as f32],
            );
        }
    }
    // Fallback (vanishingly rare): centred on the origin, which validation guarantees fits.
    let u = rng.unit_vector();
    let h = 0.5 * d;
    (
        [(-h * u[0]) as f32, (-h * u[1]) as f32, (-h * u[2]) as f32],
        [(h * u[0]) as f32, (h * u[1]) as f32, (h * u[2]) as f32],
    )
}

impl Env {
    /// An environment with a validated `cfg`; call [`Env::reset`] before stepping.
    pub fn new(cfg: EnvConfig) -> Result<Env, SimError> {
        cfg.validate()?;
        Ok(Env {
            cfg,
            noise_scale: 1.0,
            clean_twin: false,
            ep: None,
        })
    }

    /// From the next reset on, also render every step from the first scheduled fault's onset
    /// without the scheduled fault ([`Step::clean_obs`]): the frames a shadow of the flight
    /// software is fed to measure how long the fault disturbs the flight. Off by default (it
    /// renders the faultable sensors twice after the onset).
    pub fn set_clean_twin(&mut self, on: bool) {
        self.clean_twin = on;
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The curriculum noise scale used by the next reset.
    pub fn noise_scale(&self) -> f32 {
        self.noise_scale
    }

    /// Sets the noise scale (in [0, 1]) for the next reset.
    pub fn set_noise_scale(&mut self, s: f32) -> Result<(), SimError> {
        if !(0.0..=1.0).contains(&s) {
            return Err(SimError::InvalidConfig("noise_scale"));
        }
        self.noise_scale = s;
        Ok(())
    }

    /// Sets the noise scale from the curriculum after `timesteps` of training.
    pub fn set_training_timesteps(&mut self, timesteps: u64) {
        self.noise_scale = self.cfg.curriculum.noise_scale(timesteps).clamp(0.0, 1.0);
    }

    /// The plant, once reset (for scripted scenarios and checks).
    pub fn plant(&self) -> Option<&Plant> {
        self.ep.as_ref().map(|e| &e.plant)
    }

    /// The goal position in `I`, metres, once reset (the teachers' privileged state).
    pub fn goal_m(&self) -> Option<[f32; 3]> {
        self.ep.as_ref().map(|e| e.goal)
    }

    /// The plant, mutably (scripted scenarios: set velocities).
    pub fn plant_mut(&mut self) -> Option<&mut Plant> {
        self.ep.as_mut().map(|e| &mut e.plant)
    }

    /// The episode's randomized parameters, once reset.
    pub fn params(&self) -> Option<&EpisodeParams> {
        self.ep.as_ref().map(|e| &e.params)
    }

    /// The current gyro bias state, rad/s (ground truth), once reset.
    pub fn gyro_bias(&self) -> Option<[f32; 3]> {
        self.ep.as_ref().map(|e| e.sensors.imu.bias_radps())
    }

    /// Starts an episode from `seed`: everything random in it follows from the seed.
    pub fn reset(&mut self, seed: u64) -> (Observation, ResetInfo) {
        let cfg = &self.cfg;
        let mut rng = SimRng::new(seed, Stream::Episode);
        let params = cfg
            .randomization
            .sample(cfg.vehicle.inertia_kgm2, self.noise_scale, &mut rng);
        let (start, goal) = sample_start_goal(cfg, &mut rng);
        let mut att_rng = SimRng::new(seed, Stream::Attitude);
        let axis = att_rng.unit_vector();
        let err = att_rng
            .uniform(0.0, cfg.world.initial_attitude_error_deg as f64)
            .to_radians();
        let tilt = Rotation::from_axis_angle(
            Vector::new(axis[0] as f32, axis[1] as f32, axis[2] as f32),
            err as f32,
        );
        let q_bi = (tilt * facing(start, goal)).normalize();
        let specs = debris::generate(
            &cfg.world,
            start,
            goal,
            &mut SimRng::new(seed, Stream::Debris),
        );
        self.build(seed, params, start, goal, q_bi, specs, None)
    }

    /// Starts a scripted episode: start, goal, attitude and debris from `scenario`; the
    /// randomized parameters, sensor noise and fault schedule still follow from `seed`.
    pub fn reset_scenario(
        &mut self,
        seed: u64,
        scenario: &Scenario,
    ) -> Result<(Observation, ResetInfo), SimError> {
        self.reset_scripted(seed, scenario, None)
    }

    /// [`Env::reset_scenario`] with an explicit fault schedule in place of the drawn one (several
    /// events, as the paper's Fig. 4 multi-fault sequence).
    pub fn reset_scenario_with_faults(
        &mut self,
        seed: u64,
        scenario: &Scenario,
        faults: Vec<FaultEvent>,
    ) -> Result<(Observation, ResetInfo), SimError> {
        let ok = faults.iter().all(|e| {
            e.onset_s.is_finite()
                && e.onset_s >= 0.0
                && e.components
                    .iter()
                    .all(|c| c.clear_s.is_none_or(|t| t.is_finite() && t >= e.onset_s))
        });
        if !ok {
            return Err(SimError::InvalidConfig("scenario faults"));
        }
        self.reset_scripted(seed, scenario, Some(faults))
    }

    fn reset_scripted(
        &mut self,
        seed: u64,
        scenario: &Scenario,
        faults: Option<Vec<FaultEvent>>,
    ) -> Result<(Observation, ResetInfo), SimError> {
        let finite = |a: &[f32]| a.iter().all(|x| x.is_finite());
        if !finite(&scenario.start_m) || !finite(&scenario.goal_m) {
            return Err(SimError::InvalidConfig("scenario.start_m/goal_m"));
        }
        let q_bi = match scenario.att_q_bi {
            Some([w, x, y, z]) => {
                let q = Rotation::from_xyzw(x, y, z, w);
                if !finite(&[w, x, y, z]) || q.length() < 1e-6 {
                    return Err(SimError::InvalidConfig("scenario.att_q_bi"));
                }
                q.normalize()
            }
            None => facing(scenario.start_m, scenario.goal_m),
        };
        let cfg = &self.cfg;
        let mut rng = SimRng::new(seed, Stream::Episode);
        let params = cfg
            .randomization
            .sample(cfg.vehicle.inertia_kgm2, self.noise_scale, &mut rng);
        Ok(self.build(
            seed,
            params,
            scenario.start_m,
            scenario.goal_m,
            q_bi,
            scenario.debris.clone(),
            faults,
        ))
    }

    // One constructor for drawn and scripted episodes: the arguments are the episode's parts.
    #[allow(clippy::too_many_arguments)]
    fn build(
        &mut self,
        seed: u64,
        params: EpisodeParams,
        start: [f32; 3],
        goal: [f32; 3],
        q_bi: Rotation,
        specs: Vec<DebrisSpec>,
        scripted_faults: Option<Vec<FaultEvent>>,
    ) -> (Observation, ResetInfo) {
        let cfg = &self.cfg;
        let plant = Plant::new(
            &cfg.vehicle,
            params.inertia_kgm2,
            &cfg.world,
            cfg.dt_s,
            Pose::from_parts(Vector::new(start[0], start[1], start[2]), q_bi),
            &specs,
            SimRng::new(seed, Stream::Perturbation),
        );
        let faults = scripted_faults.unwrap_or_else(|| {
            faults::schedule(&cfg.faults, &mut SimRng::new(seed, Stream::FaultSchedule))
        });
        let info = ResetInfo {
            seed,
            params: params.clone(),
            start_m: start,
            goal_m: goal,
            debris: specs.len(),
            debris_near_segment: specs.iter().filter(|d| d.near_segment).count(),
            faults: faults.clone(),
        };
        let s = &cfg.sensors;
        let sensors = Sensors {
            lidar: Lidar::new(&s.lidar, SimRng::new(seed, Stream::Lidar)),
            camera: Camera::new(&s.camera, SimRng::new(seed, Stream::Camera)),
            imu: Imu::new(
                params.gyro_noise_sigma_radps,
                cfg.randomization.enabled,
                SimRng::new(seed, Stream::Imu),
            ),
            dosimeter: Dosimeter::new(
                params.radiation_background_ugy_s,
                params.radiation_spike_rate_hz,
                SimRng::new(seed, Stream::Radiation),
            ),
            last_lidar: Arc::new(LidarScan::blank(0)),
            last_camera: Arc::new(RgbdImage::blank(0, s.camera.width, s.camera.height)),
        };
        let mut ep = Episode {
            sensors,
            twin: None,
            want_twin: self.clean_twin,
            beacon: Beacon::new(SimRng::new(seed, Stream::Beacon)),
            blackout_rng: SimRng::new(seed, Stream::StepBlackout),
            light_rng: SimRng::new(seed, Stream::Lighting),
            bias_applied: vec![false; faults.len()],
            faults,
            params,
            goal,
            step: 0,
            done: false,
            d_prev: dist(start, goal),
            glint_until_s: f64::NEG_INFINITY,
            views: Vec::new(),
            plant,
        };
        let (obs, _, _) = ep.observe(cfg, [0.0; 3]);
        self.ep = Some(ep);
        (obs, info)
    }

    /// Advances one 50 ms decision with `action`; `fault_switch` is the caller's 1_fault flag
    /// (its fault module switched policy this cycle). A non-finite action is rejected with an
    /// error and the state is left untouched; components outside [−1, 1] are clipped.
    pub fn step(&mut self, action: &ActuatorCommand, fault_switch: bool) -> Result<Step, SimError> {
        let cfg = &self.cfg;
        let ep = self.ep.as_mut().ok_or(SimError::NotReset)?;
        if ep.done {
            return Err(SimError::EpisodeOver);
        }
        let (a, action_clipped) = sanitize_action(action)?;
        let force = [a[0] * MAX_FORCE_N, a[1] * MAX_FORCE_N, a[2] * MAX_FORCE_N];
        let torque = [
            a[3] * MAX_TORQUE_NM,
            a[4] * MAX_TORQUE_NM,
            a[5] * MAX_TORQUE_NM,
        ];
        let phys = match ep.plant.step(force, torque) {
            Ok(p) => p,
            Err(e) => {
                ep.done = true;
                return Err(e);
            }
        };
        ep.step += 1;
        let (obs, extras, clean_obs) = ep.observe(cfg, phys.accel_inertial);
        let truth = ep.plant.vehicle_state();
        let d = dist(truth.position_m, ep.goal);
        let clearance = ep
            .plant
            .clearance(&ep.views, cfg.reward.safety_distance_m + 1.0);
        let collided = phys.collided;
        let success = d <= cfg.success_radius_m && !collided;
        let h = cfg.world.half_extent_m;
        let out_of_workspace = truth.position_m.iter().any(|c| c.abs() > h);
        let end = if collided || out_of_workspace {
            StepEnd::Failure
        } else if success {
            StepEnd::Success
        } else {
            StepEnd::Continues
        };
        let terms = cfg
            .reward
            .terms(ep.d_prev, d, clearance, &a, fault_switch, end);
        ep.d_prev = d;
        let terminated = end != StepEnd::Continues;
        let truncated = !terminated && ep.step >= cfg.max_steps;
        ep.done = terminated || truncated;
        Ok(Step {
            obs,
            clean_obs,
            reward: terms.total,
            terminated,
            truncated,
            info: StepInfo {
                step: ep.step,
                time_s: ep.step as f32 * cfg.dt_s,
                reward_terms: terms,
                distance_to_goal_m: d,
                clearance_m: clearance,
                collided,
                success,
                out_of_workspace,
                action_clipped,
                faulted: extras.faulted,
                step_blackout: extras.step_blackout,
                radiation_spike: extras.radiation_spike,
                truth,
            },
        })
    }
}

impl Episode {
    /// Assembles the observation after step `self.step`; `accel` is the step's mean inertial
    /// acceleration. Also the clean twin's observation, once the twin runs.
    fn observe(
        &mut self,
        cfg: &EnvConfig,
        accel: [f32; 3],
    ) -> (Observation, ObsExtras, Option<Observation>) {
        let step = self.step;
        let t = step as f64 * cfg.dt_s as f64;
        let stamp_us = (t * 1e6).round() as u64;
        // The twin starts as a copy of the sensors before the first scheduled effect touches
        // them (the gyro bias below is applied to the real IMU only).
        let first_onset = self.faults.iter().map(|e| e.onset_s).reduce(f32::min);
        if self.want_twin && self.twin.is_none() && first_onset.is_some_and(|o| t as f32 >= o) {
            self.twin = Some(self.sensors.clone());
        }
        let active = ActiveFaults::at(&self.faults, t as f32);
        for (e, applied) in self.faults.iter().zip(self.bias_applied.iter_mut()) {
            if *applied || (t as f32) < e.onset_s {
                continue;
            }
            for c in &e.components {
                if let FaultEffect::GyroBias(j) = c.effect {
                    self.sensors.imu.add_bias(j);
                }
            }
            *applied = true;
        }
        let step_blackout =
            faults::step_blackout(cfg.faults.step_blackout_p, &mut self.blackout_rng);
        let pose = self.plant.vehicle_pose();
        let truth = self.plant.vehicle_state();
        self.plant.debris_views(&mut self.views);
        let q_ib = pose.rotation.conjugate();
        let steps_per_s = (1.0 / cfg.dt_s).round().max(1.0) as u32;
        let beacon: BeaconFix =
            self.beacon
                .read(truth.position_m, q_ib, self.goal, step % steps_per_s == 0);
        if t >= self.glint_until_s
            && self
                .light_rng
                .chance(self.params.glint_rate_hz as f64 * cfg.dt_s as f64)
        {
            self.glint_until_s = t + self
                .light_rng
                .uniform(GLINT_DURATION_S.0, GLINT_DURATION_S.1);
        }
        let ctx = StepContext {
            step,
            t,
            stamp_us,
            pose,
            q_ib,
            omega_body_radps: truth.omega_body_radps,
            accel,
            beacon,
            glint: t < self.glint_until_s,
            step_blackout,
        };
        let bias_active = self.faults.iter().zip(&self.bias_applied).any(|(e, &a)| {
            a && e
                .components
                .iter()
                .any(|c| matches!(c.effect, FaultEffect::GyroBias(_)))
        });
        let debris = self.plant.debris();
        let real = StepFaults {
            active,
            bias_active,
        };
        let (obs, extras) = self
            .sensors
            .sense(cfg, &self.params, &ctx, &self.views, debris, &real);
        // Once every scheduled effect is over (and no bias persists) the counterfactual frame is
        // the real one on every channel: the twin renders nothing more.
        let over = !bias_active
            && self
                .faults
                .iter()
                .all(|e| e.clear_s().is_some_and(|c| t as f32 >= c));
        let clean = self.twin.as_mut().map(|twin| {
            if over {
                return obs.clone();
            }
            let (twin_obs, _) = twin.sense(
                cfg,
                &self.params,
                &ctx,
                &self.views,
                debris,
                &StepFaults::default(),
            );
            counterfactual(&obs, &twin_obs, &real)
        });
        (obs, extras, clean)
    }
}
