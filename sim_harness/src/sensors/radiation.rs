//! Radiation dosimeter: a background dose rate with multiplicative noise and spikes (natural,
//! at random, or forced by a fault). A spike's intensity drives LiDAR ghosts and camera speckle.

use fsw::icd::RadiationSample;

use crate::rng::SimRng;

/// Relative noise σ of a reading (ours).
const READ_NOISE: f64 = 0.05;
/// Spike amplitude, multiples of the background (ours).
const SPIKE_GAIN: (f64, f64) = (20.0, 100.0);
/// Natural spike duration, seconds (ours).
const SPIKE_DURATION_S: (f64, f64) = (0.5, 3.0);

/// The dosimeter's state.
#[derive(Clone)]
pub struct Dosimeter {
    background: f32,
    spike_rate_hz: f32,
    spike_until_s: f64,
    spike_gain: f32,
    rng: SimRng,
}

/// One step's reading and the spike intensity behind it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DoseReading {
    /// The sample.
    pub sample: RadiationSample,
    /// 0 outside a spike, else in (0, 1]: gain / maximum gain.
    pub spike_intensity: f32,
}

impl Dosimeter {
    /// A dosimeter with `background` (µGy/s) and a natural spike rate (per second).
    pub fn new(background: f32, spike_rate_hz: f32, rng: SimRng) -> Self {
        Dosimeter {
            background,
            spike_rate_hz,
            spike_until_s: f64::NEG_INFINITY,
            spike_gain: 0.0,
            rng,
        }
    }

    /// The reading at time `t_s` after a step of `dt_s`; `forced_gain` is a fault's spike gain.
    pub fn read(&mut self, t_s: f64, dt_s: f64, forced_gain: Option<f32>) -> DoseReading {
        if t_s >= self.spike_until_s && self.rng.chance(self.spike_rate_hz as f64 * dt_s) {
            self.spike_until_s = t_s + self.rng.uniform(SPIKE_DURATION_S.0, SPIKE_DURATION_S.1);
            self.spike_gain = self.rng.uniform(SPIKE_GAIN.0, SPIKE_GAIN.1) as f32;
        }
        let natural = if t_s < self.spike_until_s {
            self.spike_gain
        } else {
            0.0
        };
        let gain = natural.max(forced_gain.unwrap_or(0.0));
        let noise = 1.0 + self.rng.gauss(READ_NOISE) as f32;
        let dose = (self.background * (1.0 + gain) * noise).max(0.0);
        DoseReading {
            sample: RadiationSample {
                dose_rate_ugy_s: dose,
                valid: true,
            },
            spike_intensity: (gain / SPIKE_GAIN.1 as f32).min(1.0),
        }
    }

    /// Draws a spike gain for a radiation fault.
    pub fn fault_gain(rng: &mut SimRng) -> f32 {
        rng.uniform(SPIKE_GAIN.0, SPIKE_GAIN.1) as f32
    }
}
