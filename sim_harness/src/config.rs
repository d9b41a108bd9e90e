//! Configuration of the plant, its sensors, faults and randomization, with the `paper` and
//! `train` presets. Every field is validated by [`EnvConfig::validate`] before an environment
//! is built, so no later code has to guard against a nonsensical setting.

use crate::error::SimError;
use crate::faults::FaultKind;
use crate::randomization::{Curriculum, DomainRandomization};
use crate::reward::RewardWeights;
use stack::SensorPreset;

/// Elevations of the 16 VLP-16 channels, −15°..+15° in 2° steps (SPEC §3).
pub const VLP16_ELEVATIONS_DEG: [f32; 16] = [
    -15.0, -13.0, -11.0, -9.0, -7.0, -5.0, -3.0, -1.0, 1.0, 3.0, 5.0, 7.0, 9.0, 11.0, 13.0, 15.0,
];

/// Scanning LiDAR (VLP-16 geometry, mounted at the centre of mass, axes aligned with `B`).
#[derive(Debug, Clone, PartialEq)]
pub struct LidarConfig {
    /// Horizontal (azimuth) resolution, degrees; 360 must be a whole multiple of it.
    pub horizontal_res_deg: f32,
    /// Maximum range, metres.
    pub max_range_m: f32,
    /// A scan every this many 20 Hz steps (2 = 10 Hz).
    pub period_steps: u32,
}

impl LidarConfig {
    /// Columns of one 360° sweep.
    pub fn columns(&self) -> usize {
        (360.0 / self.horizontal_res_deg).round() as usize
    }

    /// Rays of one sweep.
    pub fn rays_per_scan(&self) -> usize {
        self.columns() * VLP16_ELEVATIONS_DEG.len()
    }
}

/// Forward RGB-D camera (boresight along body +x).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraConfig {
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f32,
    /// Depth beyond this reads 0 (no return), metres.
    pub max_depth_m: f32,
    /// A frame every this many 20 Hz steps.
    pub period_steps: u32,
}

/// Both bulk sensors.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorConfig {
    /// LiDAR.
    pub lidar: LidarConfig,
    /// RGB-D camera.
    pub camera: CameraConfig,
}

impl SensorConfig {
    /// The paper's sensors: 0.2° LiDAR (1,800 columns) at 10 Hz, 192×160 camera every step.
    pub fn paper() -> Self {
        SensorConfig {
            lidar: LidarConfig {
                horizontal_res_deg: 0.2,
                max_range_m: 100.0,
                period_steps: 2,
            },
            camera: CameraConfig {
                width: SensorPreset::Paper.camera_size().0,
                height: SensorPreset::Paper.camera_size().1,
                hfov_deg: 87.0,
                max_depth_m: 50.0,
                period_steps: 1,
            },
        }
    }

    /// Training sensors (ours): 2° LiDAR (180 columns) at 10 Hz, 96×80 camera at 10 Hz.
    pub fn train() -> Self {
        SensorConfig {
            lidar: LidarConfig {
                horizontal_res_deg: 2.0,
                max_range_m: 100.0,
                period_steps: 2,
            },
            camera: CameraConfig {
                width: SensorPreset::Train.camera_size().0,
                height: SensorPreset::Train.camera_size().1,
                hfov_deg: 87.0,
                max_depth_m: 50.0,
                period_steps: 2,
            },
        }
    }
}

/// The free-flying vehicle (SPEC §4, ours).
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleConfig {
    /// Mass, kg.
    pub mass_kg: f32,
    /// Nominal principal inertia (diagonal), kg·m².
    pub inertia_kgm2: [f32; 3],
    /// Half-extents of the box collider, metres.
    pub half_extents_m: [f32; 3],
}

impl Default for VehicleConfig {
    fn default() -> Self {
        VehicleConfig {
            mass_kg: 50.0,
            inertia_kgm2: [8.0, 8.0, 8.0],
            half_extents_m: [0.5, 0.5, 0.5],
        }
    }
}

/// Workspace, task geometry and debris field (SPEC §3–4).
#[derive(Debug, Clone, PartialEq)]
pub struct WorldConfig {
    /// Half of the cubic workspace's edge, metres (200 m cube: 100).
    pub half_extent_m: f32,
    /// Start and goal stay this far inside the workspace walls, metres.
    pub placement_margin_m: f32,
    /// Start–goal distance range, metres.
    pub goal_distance_m: (f32, f32),
    /// Debris count range per episode, inclusive.
    pub debris_count: (u32, u32),
    /// Fraction of the debris placed near the start–goal segment.
    pub near_segment_fraction: f32,
    /// "Near" means within this distance of the segment, metres.
    pub near_segment_radius_m: f32,
    /// Debris characteristic size (bounding diameter) range, metres.
    pub debris_size_m: (f32, f32),
    /// Debris density range, kg/m³.
    pub debris_density_kgm3: (f32, f32),
    /// Debris albedo range.
    pub debris_albedo: (f32, f32),
    /// Maximum debris drift speed, m/s.
    pub debris_max_drift_mps: f32,
    /// Maximum debris tumble rate, deg/s.
    pub debris_max_tumble_dps: f32,
    /// Debris keep this clearance from the start, metres (beyond d_s so a run starts clean).
    pub start_clearance_m: f32,
    /// Debris keep this clearance from the goal, metres.
    pub goal_clearance_m: f32,
    /// Stochastic perturbation bound per axis, m/s² (±5×10⁻⁴).
    pub perturbation_mps2: f32,
    /// Maximum initial attitude error from facing the goal, degrees (ours).
    pub initial_attitude_error_deg: f32,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            half_extent_m: 100.0,
            placement_margin_m: 5.0,
            goal_distance_m: (90.0, 110.0),
            debris_count: (15, 80),
            near_segment_fraction: 0.5,
            near_segment_radius_m: 15.0,
            debris_size_m: (0.5, 5.0),
            debris_density_kgm3: (100.0, 2700.0),
            debris_albedo: (0.05, 0.9),
            debris_max_drift_mps: 0.2,
            debris_max_tumble_dps: 10.0,
            start_clearance_m: 6.0,
            goal_clearance_m: 3.0,
            perturbation_mps2: 5e-4,
            initial_attitude_error_deg: 20.0,
        }
    }
}

/// The fault space F (SPEC §3–4).
#[derive(Debug, Clone, PartialEq)]
pub struct FaultConfig {
    /// Inject one scheduled fault event per episode (evaluation, and training per the paper).
    pub scheduled: bool,
    /// Onset time range, seconds (U(10, 90)).
    pub onset_s: (f32, f32),
    /// Duration of transient faults (blackout, noise), seconds (U(2, 6), ours).
    pub duration_s: (f32, f32),
    /// Gyro bias jump magnitude range, deg/s (U(0.1, 0.5)).
    pub bias_dps: (f32, f32),
    /// LiDAR Gaussian noise σ range, metres ([0.2, 0.8]).
    pub noise_sigma: (f32, f32),
    /// Per-step blackout probability (training randomization, p = 0.05); 0 switches it off.
    pub step_blackout_p: f32,
    /// The members of F the scheduled event is drawn from, uniformly (all four by default).
    pub kinds: Vec<FaultKind>,
}

impl FaultConfig {
    /// Evaluation: one scheduled event, no per-step blackouts.
    pub fn evaluation() -> Self {
        FaultConfig {
            scheduled: true,
            onset_s: (10.0, 90.0),
            duration_s: (2.0, 6.0),
            bias_dps: (0.1, 0.5),
            noise_sigma: (0.2, 0.8),
            step_blackout_p: 0.0,
            kinds: FaultKind::ALL.to_vec(),
        }
    }

    /// Training: the scheduled event plus per-step blackouts with p = 0.05.
    pub fn training() -> Self {
        FaultConfig {
            step_blackout_p: 0.05,
            ..Self::evaluation()
        }
    }

    /// No faults at all (nominal data, e.g. for detector calibration).
    pub fn none() -> Self {
        FaultConfig {
            scheduled: false,
            step_blackout_p: 0.0,
            ..Self::evaluation()
        }
    }
}

/// Everything an environment needs.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvConfig {
    /// Decision period, seconds (50 ms).
    pub dt_s: f32,
    /// Steps until truncation (120 s at 20 Hz = 2,400).
    pub max_steps: u32,
    /// Success radius around the goal, metres (0.5).
    pub success_radius_m: f32,
    /// Vehicle.
    pub vehicle: VehicleConfig,
    /// Workspace and debris.
    pub world: WorldConfig,
    /// Bulk sensors.
    pub sensors: SensorConfig,
    /// Faults.
    pub faults: FaultConfig,
    /// Domain randomization.
    pub randomization: DomainRandomization,
    /// Curriculum on the noise levels.
    pub curriculum: Curriculum,
    /// Reward weights α of equation (4).
    pub reward: RewardWeights,
}

impl EnvConfig {
    /// Training preset: train sensors, training faults, full randomization.
    pub fn train() -> Self {
        EnvConfig {
            dt_s: 1.0 / fsw::icd::GNC_RATE_HZ as f32,
            max_steps: 120 * fsw::icd::GNC_RATE_HZ,
            success_radius_m: 0.5,
            vehicle: VehicleConfig::default(),
            world: WorldConfig::default(),
            sensors: SensorConfig::train(),
            faults: FaultConfig::training(),
            randomization: DomainRandomization::default(),
            curriculum: Curriculum::default(),
            reward: RewardWeights::default(),
        }
    }

    /// Paper preset: paper sensors and the evaluation fault protocol.
    pub fn paper() -> Self {
        EnvConfig {
            sensors: SensorConfig::paper(),
            faults: FaultConfig::evaluation(),
            ..Self::train()
        }
    }

    /// The preset whose sensors match the flight stack's `preset` (the plant renders at the
    /// resolution the stack and its networks expect).
    pub fn for_preset(preset: SensorPreset) -> Self {
        match preset {
            SensorPreset::Train => Self::train(),
            SensorPreset::Paper => Self::paper(),
        }
    }

    /// Checks every field; the error names the first one out of bounds.
    pub fn validate(&self) -> Result<(), SimError> {
        fn check(ok: bool, field: &'static str) -> Result<(), SimError> {
            if ok {
                Ok(())
            } else {
                Err(SimError::InvalidConfig(field))
            }
        }
        fn range(r: (f32, f32), lo: f32, field: &'static str) -> Result<(), SimError> {
            check(
                r.0.is_finite() && r.1.is_finite() && r.0 >= lo && r.0 <= r.1,
                field,
            )
        }
        let pos = |x: f32| x.is_finite() && x > 0.0;
        check(pos(self.dt_s) && self.dt_s <= 1.0, "dt_s")?;
        check(self.max_steps > 0, "max_steps")?;
        check(pos(self.success_radius_m), "success_radius_m")?;
        let v = &self.vehicle;
        check(pos(v.mass_kg), "vehicle.mass_kg")?;
        check(
            v.inertia_kgm2.iter().all(|&i| pos(i)),
            "vehicle.inertia_kgm2",
        )?;
        check(
            v.half_extents_m.iter().all(|&h| pos(h)),
            "vehicle.half_extents_m",
        )?;
        let w = &self.world;
        check(pos(w.half_extent_m), "world.half_extent_m")?;
        check(
            w.placement_margin_m >= 0.0 && w.placement_margin_m < w.half_extent_m,
            "world.placement_margin_m",
        )?;
        range(w.goal_distance_m, 0.0, "world.goal_distance_m")?;
        check(
            w.goal_distance_m.1 < 2.0 * (w.half_extent_m - w.placement_margin_m),
            "world.goal_distance_m",
        )?;
        check(
            w.debris_count.0 <= w.debris_count.1 && w.debris_count.1 <= 1000,
            "world.debris_count",
        )?;
        check(
            (0.0..=1.0).contains(&w.near_segment_fraction),
            "world.near_segment_fraction",
        )?;
        check(
            w.near_segment_radius_m >= 0.0,
            "world.near_segment_radius_m",
        )?;
        range(w.debris_size_m, 1e-3, "world.debris_size_m")?;
        range(w.debris_density_kgm3, 1e-3, "world.debris_density_kgm3")?;
        range(w.debris_albedo, 0.0, "world.debris_albedo")?;
        check(w.debris_albedo.1 <= 1.0, "world.debris_albedo")?;
        check(w.debris_max_drift_mps >= 0.0, "world.debris_max_drift_mps")?;
        check(
            w.debris_max_tumble_dps >= 0.0,
            "world.debris_max_tumble_dps",
        )?;
        check(w.start_clearance_m >= 0.0, "world.start_clearance_m")?;
        check(w.goal_clearance_m >= 0.0, "world.goal_clearance_m")?;
        check(
            w.perturbation_mps2 >= 0.0 && w.perturbation_mps2.is_finite(),
            "world.perturbation_mps2",
        )?;
        check(
            (0.0..=180.0).contains(&w.initial_attitude_error_deg),
            "world.initial_attitude_error_deg",
        )?;
        let l = &self.sensors.lidar;
        check(
            // ≥ 0.01° keeps a sweep at ≤ 36,000 columns (576,000 rays).
            l.horizontal_res_deg >= 0.01
                && l.horizontal_res_deg <= 90.0
                && ((360.0 / l.horizontal_res_deg) - (360.0 / l.horizontal_res_deg).round()).abs()
                    < 1e-3,
            "sensors.lidar.horizontal_res_deg",
        )?;
        check(pos(l.max_range_m), "sensors.lidar.max_range_m")?;
        check(l.period_steps > 0, "sensors.lidar.period_steps")?;
        let c = &self.sensors.camera;
        check(
            c.width > 0 && c.height > 0 && c.width <= 2048 && c.height <= 2048,
            "sensors.camera.resolution",
        )?;
        check(
            pos(c.hfov_deg) && c.hfov_deg < 170.0,
            "sensors.camera.hfov_deg",
        )?;
        check(pos(c.max_depth_m), "sensors.camera.max_depth_m")?;
        check(c.period_steps > 0, "sensors.camera.period_steps")?;
        let f = &self.faults;
        range(f.onset_s, 0.0, "faults.onset_s")?;
        range(f.duration_s, 0.0, "faults.duration_s")?;
        range(f.bias_dps, 0.0, "faults.bias_dps")?;
        range(f.noise_sigma, 0.0, "faults.noise_sigma")?;
        check(
            (0.0..=1.0).contains(&f.step_blackout_p),
            "faults.step_blackout_p",
        )?;
        check(!f.kinds.is_empty(), "faults.kinds")?;
        self.randomization.validate()?;
        self.curriculum.validate()?;
        self.reward.validate()?;
        Ok(())
    }
}
