//! IMU monitor: a missing sample, and the consistency of the bias-corrected gyro with the
//! reference vector (a gyro bias jump).
//!
//! The reference vector `m` is a fixed inertial direction seen in `B`, so it turns in `B` at
//! −ω: propagated from a window's first sample with the filter's rate (gyro − b̂), it should
//! track the measured `m` to within the sensor's noise. A bias error δb the filter has not yet
//! absorbed makes the residual grow linearly at |δb × m|; the monitor fits that slope by least
//! squares over windows of 1, 2, 4 and 8 s and scores the largest in σ of its own estimate.
//! Longer windows see smaller biases (the slope's σ falls as T^−3/2): at the shipped τ a 0.5 °/s
//! jump perpendicular to `m` shows within about 1.5 s, a 0.1 °/s one within about 8 s
//! (STK-005). A bias along `m` itself is invisible to this test.

use fsw::icd::{ImuSample, NavEstimate};

use super::MISSING_SCORE;

/// Window lengths, samples (1, 2, 4 and 8 s at 20 Hz).
pub const WINDOWS: [usize; 4] = [20, 40, 80, 160];
/// Samples kept: the longest window.
const CAPACITY: usize = WINDOWS[WINDOWS.len() - 1];
/// Noise of the reference vector per component (the sensor's 5·10⁻³).
pub const REF_NOISE: f32 = 5e-3;
/// Cycles after the first sample before the test scores (20 s at 20 Hz): until then the
/// navigation filter is still learning the turn-on bias, and the test would flag that.
pub const WARM_UP_CYCLES: u32 = 400;

#[derive(Debug, Clone, Copy)]
struct Sample {
    m: [f32; 3],
    /// The rotation from this sample's body frame back to the previous sample's (trapezoidal
    /// rate over the step; back in time m turns at +ω), made once when the sample arrives.
    back: Mat3,
    omega: [f32; 3],
}

const EMPTY: Sample = Sample {
    m: [0.0; 3],
    back: IDENTITY,
    omega: [0.0; 3],
};

/// The IMU channel's score: the largest residual slope over the windows, σ, from
/// [`WARM_UP_CYCLES`] after the first sample (0 before); a missing or non-finite sample, or a fit
/// that overflows, scores [`MISSING_SCORE`]; a missing sample restarts the history.
#[derive(Debug, Clone)]
pub struct GyroMonitor {
    ring: [Sample; CAPACITY],
    /// Index of the newest sample.
    head: usize,
    len: usize,
    dt_s: f32,
    /// Valid samples seen since start, saturating (never reset: the filter's bias estimate
    /// outlives a blackout).
    seen: u32,
}

impl GyroMonitor {
    /// A monitor for samples `dt_s` apart.
    pub fn new(dt_s: f32) -> Self {
        GyroMonitor {
            ring: [EMPTY; CAPACITY],
            head: 0,
            len: 0,
            dt_s,
            seen: 0,
        }
    }

    /// Scores one cycle's IMU sample with the filter's bias-corrected rate.
    pub fn score(&mut self, imu: &ImuSample, nav: &NavEstimate) -> f32 {
        let finite = imu
            .mag_ref_body
            .iter()
            .chain(&nav.omega_body_radps)
            .all(|v| v.is_finite());
        if !(imu.valid && finite) {
            self.len = 0;
            return MISSING_SCORE;
        }
        let omega = nav.omega_body_radps;
        let back = if self.len == 0 {
            IDENTITY
        } else {
            let prev = self.ring[self.head].omega;
            rotation(
                &core::array::from_fn(|i| 0.5 * (prev[i] + omega[i])),
                self.dt_s,
            )
        };
        self.head = (self.head + 1) % CAPACITY;
        self.ring[self.head] = Sample {
            m: imu.mag_ref_body,
            back,
            omega,
        };
        self.len = (self.len + 1).min(CAPACITY);
        self.seen = self.seen.saturating_add(1);
        if self.seen < WARM_UP_CYCLES {
            return 0.0;
        }
        let mut score = 0.0f32;
        for &w in WINDOWS.iter().filter(|&&w| w <= self.len) {
            let s = self.window_score(w);
            // Rates finite but absurd enough to overflow the fit are no evidence of health.
            if s.is_nan() {
                return MISSING_SCORE;
            }
            score = score.max(s);
        }
        score
    }

    /// The sample `age` cycles before the newest.
    fn at(&self, age: usize) -> &Sample {
        &self.ring[(self.head + CAPACITY - age) % CAPACITY]
    }

    /// |slope| of the reference vector, seen in the window's first body frame, over the last
    /// `w` samples, in σ of the slope estimate.
    ///
    /// Each sample is turned back into the first frame with the rates in between, so with a
    /// true rate every sample is that frame's `m` plus its own noise, and the least-squares
    /// slope is zero within its σ; an unabsorbed bias error δb makes it grow at |δb × m|.
    fn window_score(&self, w: usize) -> f32 {
        // u = C m, C the rotation from the current body frame back to the first one.
        let mut c = IDENTITY;
        let (mut st, mut stt) = (0.0f32, 0.0f32);
        let mut su = [0.0f32; 3];
        let mut stu = [0.0f32; 3];
        for age in (0..w).rev() {
            let s = self.at(age);
            if age != w - 1 {
                c = mat_mul(&c, &s.back);
            }
            let u = mat_vec(&c, &s.m);
            let t = (w - 1 - age) as f32 * self.dt_s;
            st += t;
            stt += t * t;
            for i in 0..3 {
                su[i] += u[i];
                stu[i] += t * u[i];
            }
        }
        let n = w as f32;
        let sxx = stt - st * st / n;
        if sxx <= 0.0 {
            return 0.0;
        }
        let slope2: f32 = (0..3)
            .map(|i| {
                let b = (stu[i] - st * su[i] / n) / sxx;
                b * b
            })
            .sum();
        // σ of each slope component: noise / √Sxx; two components carry the signal.
        let sigma = REF_NOISE / sxx.sqrt();
        slope2.sqrt() / sigma
    }
}

type Mat3 = [[f32; 3]; 3];

const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    core::array::from_fn(|i| core::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

fn mat_vec(a: &Mat3, v: &[f32; 3]) -> [f32; 3] {
    core::array::from_fn(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
}

/// The rotation matrix of the rotation vector `omega · dt` (Rodrigues).
fn rotation(omega: &[f32; 3], dt: f32) -> Mat3 {
    let a = [omega[0] * dt, omega[1] * dt, omega[2] * dt];
    let th = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    if th < 1e-12 {
        return IDENTITY;
    }
    let u = [a[0] / th, a[1] / th, a[2] / th];
    let (s, c) = th.sin_cos();
    let k: Mat3 = [[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]];
    core::array::from_fn(|i| {
        core::array::from_fn(|j| {
            let uu = u[i] * u[j];
            let id = if i == j { 1.0 } else { 0.0 };
            c * id + s * k[i][j] + (1.0 - c) * uu
        })
    })
}
