//! Dosimeter monitor: the log dose rate's excursion above its running baseline, in units of the
//! dosimeter's 5 % read noise.

use super::MISSING_SCORE;
use fsw::icd::RadiationSample;

/// Relative noise of the dosimeter (docs/sim.md: 5 %).
pub const DOSE_NOISE: f32 = 0.05;
/// Upper bound of the score, so plots see finite numbers.
const SCORE_CAP: f32 = 50.0;
/// Weight of a new clean sample in the baseline.
const BASELINE_ALPHA: f32 = 0.05;
/// Excursion below which a sample is clean and moves the baseline, noise units.
const CLEAN_BELOW: f32 = 3.2;

/// The radiation channel's score, noise units; a missing or non-positive sample scores
/// [`MISSING_SCORE`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DoseMonitor {
    log_baseline: Option<f32>,
}

impl DoseMonitor {
    /// Scores one dosimeter sample.
    pub fn score(&mut self, s: &RadiationSample) -> f32 {
        let dose = s.dose_rate_ugy_s;
        if !(s.valid && dose.is_finite() && dose > 0.0) {
            return MISSING_SCORE;
        }
        let l = dose.ln();
        let base = *self.log_baseline.get_or_insert(l);
        let score = ((l - base) / DOSE_NOISE).clamp(0.0, SCORE_CAP);
        // Only clean samples move the baseline, so a long spike does not become the norm.
        if score < CLEAN_BELOW {
            self.log_baseline = Some(base + BASELINE_ALPHA * (l - base));
        }
        score
    }
}
