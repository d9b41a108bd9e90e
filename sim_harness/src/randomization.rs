//! Domain randomization and the noise curriculum (SPEC §3), as plain functions of a seed and a
//! timestep count so that a trainer, a test and a report all see the same numbers.

use crate::error::SimError;
use crate::rng::SimRng;

/// Per-episode randomization ranges. With `enabled = false` every draw takes its nominal value.
#[derive(Debug, Clone, PartialEq)]
pub struct DomainRandomization {
    /// Randomize at all.
    pub enabled: bool,
    /// Principal inertia jitter, fraction (±10%).
    pub inertia_jitter: f32,
    /// Maximum of the LiDAR range error U(0, max), metres (0.15), before the curriculum.
    pub lidar_range_noise_max_m: f32,
    /// Gyro white-noise σ, deg/s (0.03, ours: the paper gives no unit; °/s matches its bias unit).
    pub gyro_noise_sigma_dps: f32,
    /// Sun intensity range: 0 is deep shadow, 1 full sun.
    pub sun_intensity: (f32, f32),
    /// Mean rate of specular glint events, per second (ours).
    pub glint_rate_hz: f32,
    /// Dosimeter background range, µGy/s (ours).
    pub radiation_background_ugy_s: (f32, f32),
    /// Mean rate of natural radiation spikes, per second (ours).
    pub radiation_spike_rate_hz: f32,
}

impl Default for DomainRandomization {
    fn default() -> Self {
        DomainRandomization {
            enabled: true,
            inertia_jitter: 0.1,
            lidar_range_noise_max_m: 0.15,
            gyro_noise_sigma_dps: 0.03,
            sun_intensity: (0.0, 1.0),
            glint_rate_hz: 0.5,
            radiation_background_ugy_s: (0.02, 0.2),
            radiation_spike_rate_hz: 1.0 / 60.0,
        }
    }
}

impl DomainRandomization {
    /// Nominal plant, no randomization (tests, analytic checks).
    pub fn nominal() -> Self {
        DomainRandomization {
            enabled: false,
            ..Self::default()
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), SimError> {
        let ok = (0.0..0.9).contains(&self.inertia_jitter)
            && self.lidar_range_noise_max_m >= 0.0
            && self.lidar_range_noise_max_m.is_finite()
            && self.gyro_noise_sigma_dps >= 0.0
            && self.gyro_noise_sigma_dps.is_finite()
            && self.sun_intensity.0 >= 0.0
            && self.sun_intensity.0 <= self.sun_intensity.1
            && self.sun_intensity.1 <= 1.0
            && self.glint_rate_hz >= 0.0
            && self.glint_rate_hz.is_finite()
            && self.radiation_background_ugy_s.0 >= 0.0
            && self.radiation_background_ugy_s.0 <= self.radiation_background_ugy_s.1
            && self.radiation_background_ugy_s.1.is_finite()
            && self.radiation_spike_rate_hz >= 0.0
            && self.radiation_spike_rate_hz.is_finite();
        if ok {
            Ok(())
        } else {
            Err(SimError::InvalidConfig("randomization"))
        }
    }

    /// Draws one episode's parameters; `noise_scale` is the curriculum's factor in [0, 1].
    pub fn sample(
        &self,
        nominal_inertia: [f32; 3],
        noise_scale: f32,
        rng: &mut SimRng,
    ) -> EpisodeParams {
        let s = noise_scale.clamp(0.0, 1.0);
        if !self.enabled {
            return EpisodeParams {
                inertia_kgm2: nominal_inertia,
                lidar_range_noise_max_m: self.lidar_range_noise_max_m * s,
                gyro_noise_sigma_radps: (self.gyro_noise_sigma_dps * s).to_radians(),
                sun_dir_inertial: [0.0, 0.0, 1.0],
                sun_intensity: self.sun_intensity.1,
                glint_rate_hz: 0.0,
                radiation_background_ugy_s: self.radiation_background_ugy_s.0,
                radiation_spike_rate_hz: 0.0,
                noise_scale: s,
            };
        }
        let j = self.inertia_jitter as f64;
        let mut inertia = nominal_inertia;
        for i in inertia.iter_mut() {
            *i *= rng.uniform(1.0 - j, 1.0 + j) as f32;
        }
        let d = rng.unit_vector();
        EpisodeParams {
            inertia_kgm2: inertia,
            lidar_range_noise_max_m: self.lidar_range_noise_max_m * s,
            gyro_noise_sigma_radps: (self.gyro_noise_sigma_dps * s).to_radians(),
            sun_dir_inertial: [d[0] as f32, d[1] as f32, d[2] as f32],
            sun_intensity: rng.uniform(self.sun_intensity.0 as f64, self.sun_intensity.1 as f64)
                as f32,
            glint_rate_hz: self.glint_rate_hz,
            radiation_background_ugy_s: rng.uniform(
                self.radiation_background_ugy_s.0 as f64,
                self.radiation_background_ugy_s.1 as f64,
            ) as f32,
            radiation_spike_rate_hz: self.radiation_spike_rate_hz,
            noise_scale: s,
        }
    }
}

/// One episode's randomized plant and sensor parameters (reported in the reset info).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeParams {
    /// Principal inertia of the vehicle, kg·m².
    pub inertia_kgm2: [f32; 3],
    /// LiDAR range error is U(0, this), metres (curriculum applied).
    pub lidar_range_noise_max_m: f32,
    /// Gyro white-noise σ, rad/s (curriculum applied).
    pub gyro_noise_sigma_radps: f32,
    /// Unit vector toward the sun in `I`.
    pub sun_dir_inertial: [f32; 3],
    /// Sun intensity, 0 (deep shadow) to 1 (full sun).
    pub sun_intensity: f32,
    /// Mean glint rate, per second.
    pub glint_rate_hz: f32,
    /// Dosimeter background, µGy/s.
    pub radiation_background_ugy_s: f32,
    /// Mean natural spike rate, per second.
    pub radiation_spike_rate_hz: f32,
    /// The curriculum factor this episode was drawn with.
    pub noise_scale: f32,
}

/// Linear noise curriculum: 20% → 100% of maximum over 5×10⁵ timesteps (SPEC §3).
#[derive(Debug, Clone, PartialEq)]
pub struct Curriculum {
    /// Scale at timestep 0.
    pub start_scale: f32,
    /// Scale from `ramp_timesteps` on.
    pub end_scale: f32,
    /// Length of the ramp, timesteps.
    pub ramp_timesteps: u64,
}

impl Default for Curriculum {
    fn default() -> Self {
        Curriculum {
            start_scale: 0.2,
            end_scale: 1.0,
            ramp_timesteps: 500_000,
        }
    }
}

impl Curriculum {
    /// The noise scale after `timesteps` environment steps of training.
    pub fn noise_scale(&self, timesteps: u64) -> f32 {
        if self.ramp_timesteps == 0 || timesteps >= self.ramp_timesteps {
            return self.end_scale;
        }
        let f = timesteps as f64 / self.ramp_timesteps as f64;
        (self.start_scale as f64 + (self.end_scale - self.start_scale) as f64 * f) as f32
    }

    /// Checks the scales lie in [0, 1].
    pub fn validate(&self) -> Result<(), SimError> {
        let ok = (0.0..=1.0).contains(&self.start_scale) && (0.0..=1.0).contains(&self.end_scale);
        if ok {
            Ok(())
        } else {
            Err(SimError::InvalidConfig("curriculum"))
        }
    }
}
