//! LiDAR frame monitor: a missing sweep, and range noise from how each ray's range changes over
//! three consecutive sweeps.
//!
//! The rays' directions are fixed in the sensor frame, so a ray that hits on consecutive sweeps
//! (100 ms apart) sees a range that changes smoothly with the vehicle's motion. The second
//! difference r₃ − 2r₂ + r₁ of a ray that hit on all three cancels the motion at a constant rate
//! and leaves the range noise (× √6 for white noise): its median over those rays is ≈ 0.07 m for
//! the nominal one-sided U(0, 0.15 m) error, and ≥ 0.33 m under a noise fault of σ ≥ 0.2 m. The
//! median ignores the few rays that cross an edge and the ghost returns of a radiation spike.

use super::level::MedianAbs;
use super::MISSING_SCORE;
use crate::frame::LidarScan;

/// Fewest rays that must hit on both sweeps before the change is evidence.
pub const MIN_MATCHED: u32 = 8;
/// Returns kept per sweep: every ray of the paper preset (16 × 1,800) and room for ghosts;
/// a sweep with more is scored on its first this many.
pub const MAX_RETURNS: usize = 16 * 1800 + 1024;
/// Histogram bin of |Δr|, m.
const BIN_M: f32 = 0.005;

/// (ray key, range) of one return.
type Return = (u32, f32);

/// The LiDAR channel's score: median |r₃ − 2r₂ + r₁| of the rays that hit on this sweep and
/// the two before, m; a missing sweep scores [`MISSING_SCORE`]; a sweep with fewer than
/// [`MIN_MATCHED`] such rays scores 0 (no evidence: the noise then has little to corrupt).
#[derive(Debug, Clone)]
pub struct LidarMonitor {
    last: f32,
    /// The sweeps before the last and the last, each sorted by key.
    older: Vec<Return>,
    prev: Vec<Return>,
    /// This sweep's, built in place (all three allocated once, at construction).
    cur: Vec<Return>,
}

impl Default for LidarMonitor {
    fn default() -> Self {
        LidarMonitor {
            last: 0.0,
            older: Vec::with_capacity(MAX_RETURNS),
            prev: Vec::with_capacity(MAX_RETURNS),
            cur: Vec::with_capacity(MAX_RETURNS),
        }
    }
}

/// The ray of a return: its channel (2° apart from −15°) and its azimuth to 0.1° (the presets'
/// columns are 0.2° and 2° apart), from the direction, which the ray fixes exactly.
fn key(p: &[f32; 3]) -> Option<Return> {
    let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    if !(r.is_finite() && r > 0.0) {
        return None;
    }
    let el = (p[2] / r).asin().to_degrees();
    let az = p[1].atan2(p[0]).to_degrees().rem_euclid(360.0);
    let ch = ((el + 15.0) / 2.0).round();
    if !(0.0..16.0).contains(&ch) {
        return None;
    }
    Some((ch as u32 * 4000 + (az * 10.0).round() as u32, r))
}

impl LidarMonitor {
    /// Scores the latest sweep; a sweep is scored once, on the cycle it arrives.
    pub fn score(&mut self, scan: &LidarScan, fresh: bool) -> f32 {
        if !scan.valid {
            self.older.clear();
            self.prev.clear();
            self.last = MISSING_SCORE;
            return self.last;
        }
        if !fresh {
            return self.last;
        }
        self.cur.clear();
        let room = self.cur.capacity();
        self.cur
            .extend(scan.points.iter().filter_map(key).take(room));
        self.cur.sort_unstable_by_key(|r| r.0);
        self.last = median_change(&self.older, &self.prev, &self.cur).unwrap_or(0.0);
        // Rotate the buffers: cur → prev → older → (reused as the next cur).
        core::mem::swap(&mut self.older, &mut self.prev);
        core::mem::swap(&mut self.prev, &mut self.cur);
        self.last
    }
}

/// Median |r₃ − 2r₂ + r₁| over the keys present in all three sorted sweeps (a merge join),
/// m; `None` with fewer than [`MIN_MATCHED`] matches.
pub fn median_change(older: &[Return], prev: &[Return], cur: &[Return]) -> Option<f32> {
    let mut h = MedianAbs::new(BIN_M);
    let (mut i, mut j, mut k) = (0, 0, 0);
    while i < older.len() && j < prev.len() && k < cur.len() {
        let (a, b, c) = (older[i].0, prev[j].0, cur[k].0);
        if a == b && b == c {
            h.add(cur[k].1 - 2.0 * prev[j].1 + older[i].1);
            i += 1;
            j += 1;
            k += 1;
        } else {
            // Advance every sweep that is behind the largest key.
            let top = a.max(b).max(c);
            i += usize::from(a < top);
            j += usize::from(b < top);
            k += usize::from(c < top);
        }
    }
    (h.len() >= MIN_MATCHED).then(|| h.median()).flatten()
}
