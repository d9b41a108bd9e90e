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

/// Fewest rays that must hit on all three sweeps before the change is evidence.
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
#[derive(Debug)]
pub struct LidarMonitor {
    last: f32,
    /// The sweeps before the last and the last, each sorted by key.
    older: Vec<Return>,
    prev: Vec<Return>,
    /// This sweep's, built in place (all three allocated once, at construction).
    cur: Vec<Return>,
}

impl Clone for LidarMonitor {
    /// A copy whose buffers have the full capacity again (a derived clone would size them to
    /// their contents and cut every later sweep to that length).
    fn clone(&self) -> Self {
        let copy = |v: &Vec<Return>| {
            let mut c = Vec::with_capacity(MAX_RETURNS);
            c.extend_from_slice(v);
            c
        };
        LidarMonitor {
            last: self.last,
            older: copy(&self.older),
            prev: copy(&self.prev),
            cur: copy(&self.cur),
        }
    }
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
/// columns are 0.2° and 2° apart), from the direction, which the ray fixes exactly. The angles
/// come from polynomials accurate to 10⁻⁵ rad, far inside the 0.05° that rounding to the key
/// tolerates, at a fraction of `asin` and `atan2`'s cost (every ray of a sweep is keyed).
fn key(p: &[f32; 3]) -> Option<Return> {
    let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    if !(r.is_finite() && r > 0.0) {
        return None;
    }
    let el = asin_small(p[2] / r).to_degrees();
    let mut az = atan2_fast(p[1], p[0]).to_degrees();
    if az < 0.0 {
        az += 360.0;
    }
    // Rounding by truncation of x + 0.5 (every x here is ≥ 0): `round` is a library call on a
    // baseline x86-64 target, and this runs once per ray.
    let ch = (el + 15.0) / 2.0 + 0.5;
    if !(0.0..16.0).contains(&ch) {
        return None;
    }
    Some((ch as u32 * 4000 + (az * 10.0 + 0.5) as u32, r))
}

/// asin(x) for |x| ≤ sin 20° (the LiDAR's ±15° channels), by its series to x⁷: error < 3·10⁻⁶
/// rad there; larger |x| fall outside every channel anyway.
fn asin_small(x: f32) -> f32 {
    let x2 = x * x;
    x * (1.0 + x2 * (1.0 / 6.0 + x2 * (3.0 / 40.0 + x2 * (5.0 / 112.0))))
}

/// atan2(y, x) from a minimax polynomial of atan on [0, 1] (error < 10⁻⁵ rad) and the octant.
fn atan2_fast(y: f32, x: f32) -> f32 {
    use core::f32::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    let (num, den) = if ax >= ay { (ay, ax) } else { (ax, ay) };
    if den == 0.0 {
        return 0.0;
    }
    let t = num / den;
    let t2 = t * t;
    let mut a = t
        * (0.999_866
            + t2 * (-0.330_299_5 + t2 * (0.180_141 + t2 * (-0.085_133_0 + t2 * 0.020_835_1))));
    if ay > ax {
        a = FRAC_PI_2 - a;
    }
    if x < 0.0 {
        a = PI - a;
    }
    if y < 0.0 {
        -a
    } else {
        a
    }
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
        self.cur
            .extend(scan.points.iter().filter_map(key).take(MAX_RETURNS));
        // A driver's canonical (channel, column) order is already sorted but for the ghosts at
        // the end and the azimuth wrap; sorting only when needed keeps the common case linear.
        if !self.cur.windows(2).all(|w| w[0].0 <= w[1].0) {
            self.cur.sort_unstable_by_key(|r| r.0);
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_angles_match_libm_well_inside_the_key_rounding() {
        let mut worst = 0.0f32;
        for i in 0..3600 {
            let a = (i as f32 * 0.1 - 180.0).to_radians();
            let (y, x) = (3.0 * a.sin(), 3.0 * a.cos());
            let mut d = (atan2_fast(y, x) - y.atan2(x)).abs();
            if d > core::f32::consts::PI {
                d = 2.0 * core::f32::consts::PI - d;
            }
            worst = worst.max(d);
        }
        assert!(worst < 2e-5, "atan2 error {worst}");
        for i in 0..=400 {
            let x = (i as f32 / 400.0 - 0.5) * 0.7;
            assert!((asin_small(x) - x.asin()).abs() < 2e-5, "asin({x})");
        }
    }
}
