//! The error-state EKF itself: propagation, the two updates, gating and the output.

use super::config::{NavConfig, NavError};
use super::model::{
    beacon_h, from_range_bearing, from_range_bearing_jacobian, mag_h, range_bearing, skew, wrap_pi,
    IB, IP, ITH, IV, N_X,
};
use crate::vehicle::DT_S;
use fsw::icd::{BeaconFix, ImuSample, NavEstimate, SensorFrame};
use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector3};

type Cov = SMatrix<f64, N_X, N_X>;

/// Innovation test ratios of the latest update of each aiding source, in PX4 EKF2's form:
/// `ν² / (gate² · S)` per component. Above 1 the measurement was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InnovationRatios {
    /// Beacon range, azimuth, elevation.
    pub beacon: [f32; 3],
    /// Reference vector x, y, z.
    pub mag: [f32; 3],
}

/// What the filter accepted and rejected since it was created.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NavCounters {
    /// IMU samples flagged invalid by the sensor (blackout).
    pub imu_missing: u32,
    /// IMU samples rejected because a value was non-finite or beyond the sensor's range.
    pub imu_rejected_invalid: u32,
    /// Beacon fixes rejected as non-finite or outside the sensor's domain.
    pub beacon_rejected_invalid: u32,
    /// Beacon fixes rejected by the innovation gate.
    pub beacon_rejected_gate: u32,
    /// Beacon fixes fused.
    pub beacon_fused: u32,
    /// Position resets to the beacon fix after repeated gate rejections.
    pub beacon_resets: u32,
    /// Reference vectors rejected as non-finite or far from unit length.
    pub mag_rejected_invalid: u32,
    /// Reference vectors rejected by the innovation gate.
    pub mag_rejected_gate: u32,
    /// Reference vectors fused.
    pub mag_fused: u32,
    /// Frames whose time stamp did not advance (or jumped more than 1 s): nominal Δt used.
    pub time_faults: u32,
    /// Updates undone because they produced a non-finite state or covariance.
    pub numerical_faults: u32,
}

/// One cycle's output: the estimate for the policies and the MPC, plus what fault handling reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavOutput {
    /// The ICD estimate.
    pub estimate: NavEstimate,
    /// Innovation test ratios.
    pub ratios: InnovationRatios,
    /// Acceptance counters.
    pub counters: NavCounters,
}

/// The navigation EKF. See the module documentation of [`crate::nav`] for states and frames.
#[derive(Debug, Clone)]
pub struct NavFilter {
    cfg: NavConfig,
    p_i: Vector3<f64>,
    v_i: Vector3<f64>,
    q_ib: UnitQuaternion<f64>,
    b_g: Vector3<f64>,
    cov: Cov,
    position_known: bool,
    last_stamp_us: Option<u64>,
    last_omega_b: Vector3<f64>,
    beacon_rejects_in_row: u32,
    ratios: InnovationRatios,
    counters: NavCounters,
}

/// Gyro full scale, rad/s (2000 °/s, a common MEMS range): a larger reading is corrupt.
pub const GYRO_RANGE_RADPS: f32 = 35.0;
/// Accelerometer full scale, m/s² (16 g): the vehicle's own 0.2 m/s² is far inside it.
pub const ACCEL_RANGE_MPS2: f32 = 160.0;

/// Passes of the iterated measurement update (1 would be the plain EKF).
pub const UPDATE_ITERATIONS: usize = 3;

/// Position variance placeholder before the first fix: large, so nothing trusts it.
const UNKNOWN_POS_VAR: f64 = 1e6;

impl NavFilter {
    /// A filter at rest with attitude prior `q_ib0`; position comes from the first beacon fix.
    pub fn new(cfg: NavConfig, q_ib0: UnitQuaternion<f64>) -> Result<Self, NavError> {
        cfg.validate()?;
        let qn = q_ib0.quaternion().norm();
        if !q_ib0.coords.iter().all(|x| x.is_finite()) || (qn - 1.0).abs() > 1e-6 {
            return Err(NavError::InvalidPrior("attitude"));
        }
        let mut cov = Cov::zeros();
        for i in 0..3 {
            cov[(IP + i, IP + i)] = UNKNOWN_POS_VAR;
            cov[(IV + i, IV + i)] = cfg.init_vel_sigma_mps.powi(2);
            cov[(ITH + i, ITH + i)] = cfg.init_att_sigma_rad.powi(2);
            cov[(IB + i, IB + i)] = cfg.init_bias_sigma_radps.powi(2);
        }
        Ok(NavFilter {
            cfg,
            p_i: Vector3::zeros(),
            v_i: Vector3::zeros(),
            q_ib: q_ib0,
            b_g: Vector3::zeros(),
            cov,
            position_known: false,
            last_stamp_us: None,
            last_omega_b: Vector3::zeros(),
            beacon_rejects_in_row: 0,
            ratios: InnovationRatios::default(),
            counters: NavCounters::default(),
        })
    }

    /// A filter whose position relative to the goal (in `I`) is already known to `pos_sigma_m`.
    pub fn with_position(
        cfg: NavConfig,
        q_ib0: UnitQuaternion<f64>,
        p_i0: Vector3<f64>,
        pos_sigma_m: f64,
    ) -> Result<Self, NavError> {
        let finite = p_i0.iter().all(|x| x.is_finite()) && pos_sigma_m.is_finite();
        if !(finite && pos_sigma_m > 0.0) {
            return Err(NavError::InvalidPrior("position"));
        }
        let mut f = NavFilter::new(cfg, q_ib0)?;
        f.p_i = p_i0;
        for i in 0..3 {
            f.cov[(IP + i, IP + i)] = pos_sigma_m * pos_sigma_m;
        }
        f.position_known = true;
        Ok(f)
    }

    /// One GNC cycle: propagate with the frame's IMU sample, then fuse the reference vector and
    /// (when fresh) the beacon fix.
    pub fn step(&mut self, frame: &SensorFrame) -> NavOutput {
        let dt = match self.last_stamp_us {
            None => DT_S,
            Some(prev) => {
                let d = frame.stamp_us.wrapping_sub(prev);
                if frame.stamp_us <= prev || d > 1_000_000 {
                    self.counters.time_faults += 1;
                    DT_S
                } else {
                    d as f64 * 1e-6
                }
            }
        };
        self.last_stamp_us = Some(frame.stamp_us);
        let imu_ok = self.predict(&frame.imu, dt);
        if imu_ok {
            self.fuse_mag(&frame.imu.mag_ref_body);
        }
        if frame.beacon.fresh {
            self.fuse_beacon(&frame.beacon);
        }
        self.output(frame.stamp_us)
    }

    /// Propagates by `dt` seconds. Returns whether the IMU sample was usable; an unusable one
    /// (blackout, non-finite, or beyond the sensor's range) is counted and replaced by the last
    /// rate with no specific force, under inflated process noise. A `dt` outside (0, 1] s is
    /// counted as a time fault and replaced by the nominal 50 ms.
    pub fn predict(&mut self, imu: &ImuSample, dt: f64) -> bool {
        let dt = if dt.is_finite() && dt > 0.0 && dt <= 1.0 {
            dt
        } else {
            self.counters.time_faults += 1;
            DT_S
        };
        let in_range = imu
            .gyro_radps
            .iter()
            .all(|w| w.is_finite() && w.abs() <= GYRO_RANGE_RADPS)
            && imu
                .accel_mps2
                .iter()
                .all(|a| a.is_finite() && a.abs() <= ACCEL_RANGE_MPS2);
        let usable = imu.valid && in_range;
        if !imu.valid {
            self.counters.imu_missing += 1;
        } else if !in_range {
            self.counters.imu_rejected_invalid += 1;
        }
        let (omega, f_b, scale) = if usable {
            let w = Vector3::from(imu.gyro_radps.map(f64::from)) - self.b_g;
            (w, Vector3::from(imu.accel_mps2.map(f64::from)), 1.0)
        } else {
            (
                self.last_omega_b,
                Vector3::zeros(),
                self.cfg.blackout_noise_scale,
            )
        };
        self.last_omega_b = omega;

        let r_bi = self.q_ib.to_rotation_matrix().into_inner();
        let a_i = r_bi.transpose() * f_b;
        self.p_i += self.v_i * dt + a_i * (0.5 * dt * dt);
        self.v_i += a_i * dt;
        let dq = UnitQuaternion::from_scaled_axis(-omega * dt);
        self.q_ib = dq * self.q_ib;

        let mut f = Cov::identity();
        let rt_fx = r_bi.transpose() * skew(&f_b);
        f.fixed_view_mut::<3, 3>(IP, IV)
            .copy_from(&(Matrix3::identity() * dt));
        f.fixed_view_mut::<3, 3>(IP, ITH)
            .copy_from(&(rt_fx * (0.5 * dt * dt)));
        f.fixed_view_mut::<3, 3>(IV, ITH).copy_from(&(rt_fx * dt));
        f.fixed_view_mut::<3, 3>(ITH, ITH)
            .copy_from(dq.to_rotation_matrix().matrix());
        f.fixed_view_mut::<3, 3>(ITH, IB)
            .copy_from(&(Matrix3::identity() * dt));

        let c = &self.cfg;
        let s_acc2 = (c.accel_noise_mps2 * scale).powi(2) + c.perturb_accel_mps2.powi(2);
        let s_th2 = (c.gyro_noise_radps * scale * dt).powi(2);
        let s_b2 = c.gyro_bias_walk.powi(2) * dt;
        let mut q = Cov::zeros();
        for i in 0..3 {
            q[(IP + i, IP + i)] = s_acc2 * 0.25 * dt.powi(4);
            q[(IP + i, IV + i)] = s_acc2 * 0.5 * dt.powi(3);
            q[(IV + i, IP + i)] = s_acc2 * 0.5 * dt.powi(3);
            q[(IV + i, IV + i)] = s_acc2 * dt * dt;
            q[(ITH + i, ITH + i)] = s_th2;
            q[(IB + i, IB + i)] = s_b2;
        }
        self.cov = f * self.cov * f.transpose() + q;
        self.cov = (self.cov + self.cov.transpose()) * 0.5;
        if !self.position_known {
            // Before the first fix the position block is a placeholder: keep it fixed and
            // uncorrelated so that nothing learns from it.
            for i in 0..3 {
                for j in 0..N_X {
                    self.cov[(IP + i, j)] = 0.0;
                    self.cov[(j, IP + i)] = 0.0;
                }
                self.cov[(IP + i, IP + i)] = UNKNOWN_POS_VAR;
            }
        }
        usable
    }

    /// Fuses the IMU's body-frame reference vector. Returns whether it was fused.
    pub fn fuse_mag(&mut self, m_b: &[f32; 3]) -> bool {
        let m = Vector3::from(m_b.map(f64::from));
        let n = m.norm();
        if !n.is_finite() || !(0.5..=1.5).contains(&n) {
            self.counters.mag_rejected_invalid += 1;
            return false;
        }
        let m_i = Vector3::from(self.cfg.mag_ref_inertial);
        let model = |_p: &Vector3<f64>, q: &UnitQuaternion<f64>| {
            let m_hat = q * m_i;
            Some((m - m_hat, mag_h(&m_hat)))
        };
        let r = Matrix3::identity() * self.cfg.mag_noise.powi(2);
        let Some((ok, ratios)) = self.gated_update(model, &r, self.cfg.mag_gate) else {
            self.counters.mag_rejected_invalid += 1;
            return false;
        };
        self.ratios.mag = ratios;
        if ok {
            self.counters.mag_fused += 1;
        } else {
            self.counters.mag_rejected_gate += 1;
        }
        ok
    }

    /// Fuses a beacon fix (range, azimuth, elevation). Returns whether it was fused (or used to
    /// initialize or reset the position).
    pub fn fuse_beacon(&mut self, fix: &BeaconFix) -> bool {
        let (r, az, el) = (
            f64::from(fix.range_m),
            f64::from(fix.azimuth_rad),
            f64::from(fix.elevation_rad),
        );
        let half_pi = core::f64::consts::FRAC_PI_2;
        let valid = r.is_finite()
            && az.is_finite()
            && el.is_finite()
            && r > 1e-2
            && r < 1e5
            && el.abs() <= half_pi + 1e-6;
        if !valid {
            self.counters.beacon_rejected_invalid += 1;
            return false;
        }
        let az = wrap_pi(az);
        let sig_r = self.cfg.range_sigma_m + self.cfg.range_sigma_frac * r;
        let sig_b = self.cfg.bearing_sigma_rad;
        let rz = Matrix3::from_diagonal(&Vector3::new(sig_r * sig_r, sig_b * sig_b, sig_b * sig_b));
        if !self.position_known {
            self.reset_position_to_fix(r, az, el, &rz);
            self.counters.beacon_fused += 1;
            return true;
        }
        let model = |p: &Vector3<f64>, q: &UnitQuaternion<f64>| {
            let r_bi = q.to_rotation_matrix().into_inner();
            let g_hat = r_bi * -p;
            let h = beacon_h(&g_hat, &r_bi)?;
            let z_hat = range_bearing(&g_hat);
            let nu = Vector3::new(r - z_hat.x, wrap_pi(az - z_hat.y), el - z_hat.z);
            Some((nu, h))
        };
        let Some((ok, ratios)) = self.gated_update(model, &rz, self.cfg.beacon_gate) else {
            // Straight above or below, or at the goal: bearing is singular; skip, do not count
            // it against the gate.
            self.counters.beacon_rejected_invalid += 1;
            return false;
        };
        self.ratios.beacon = ratios;
        if ok {
            self.beacon_rejects_in_row = 0;
            self.counters.beacon_fused += 1;
            return true;
        }
        self.counters.beacon_rejected_gate += 1;
        self.beacon_rejects_in_row += 1;
        if self.beacon_rejects_in_row >= self.cfg.beacon_reset_after {
            // The estimate has walked away from a sensor that keeps disagreeing with it (e.g. an
            // absorbed bias jump gone wrong): as PX4 does with GPS, re-anchor to the measurement.
            self.reset_position_to_fix(r, az, el, &rz);
            self.beacon_rejects_in_row = 0;
            self.counters.beacon_resets += 1;
            return true;
        }
        false
    }

    /// Sets the position from a fix, `p = −Rᵀ g(z)`, with its covariance and its correlation
    /// with the attitude error (`δp = −Rᵀ δg − Rᵀ [g]× δθ`). Velocity is left as it is.
    fn reset_position_to_fix(&mut self, r: f64, az: f64, el: f64, rz: &Matrix3<f64>) {
        let r_bi = self.q_ib.to_rotation_matrix().into_inner();
        let g = from_range_bearing(r, az, el);
        let jz = from_range_bearing_jacobian(r, az, el);
        let rt = r_bi.transpose();
        let a_th = -rt * skew(&g);
        let p_thth = self.cov.fixed_view::<3, 3>(ITH, ITH).into_owned();
        let p_pp = rt * jz * rz * jz.transpose() * r_bi + a_th * p_thth * a_th.transpose();
        let mut cross = SMatrix::<f64, 3, N_X>::zeros();
        // Cov(δp, δx) = A_θ Cov(δθ, δx): the fix noise is independent of every other state.
        let rows_th = self.cov.fixed_view::<3, N_X>(ITH, 0).into_owned();
        cross.copy_from(&(a_th * rows_th));
        self.p_i = -(rt * g);
        for i in 0..3 {
            for j in 0..N_X {
                self.cov[(IP + i, j)] = cross[(i, j)];
                self.cov[(j, IP + i)] = cross[(i, j)];
            }
        }
        self.cov.fixed_view_mut::<3, 3>(IP, IP).copy_from(&p_pp);
        self.cov = (self.cov + self.cov.transpose()) * 0.5;
        self.position_known = true;
    }

    /// Gate on the prior innovation, then an iterated update: the measurement is relinearized
    /// about the updated estimate (IEKF, [`UPDATE_ITERATIONS`] passes) so that a large prior
    /// error — the attitude at start-up — is not fused through a Jacobian taken at the wrong
    /// point, which would hand spurious information to the weakly observed directions.
    /// The covariance takes a Joseph-form update at the final linearization.
    /// Returns `None` when the model is singular at the estimate, else (fused, PX4 ratios).
    fn gated_update<M>(&mut self, model: M, r: &Matrix3<f64>, gate: f64) -> Option<(bool, [f32; 3])>
    where
        M: Fn(&Vector3<f64>, &UnitQuaternion<f64>) -> Option<(Vector3<f64>, SMatrix<f64, 3, N_X>)>,
    {
        let (nu0, h0) = model(&self.p_i, &self.q_ib)?;
        let s = h0 * self.cov * h0.transpose() + r;
        let ratios = [0, 1, 2].map(|i| (nu0[i] * nu0[i] / (gate * gate * s[(i, i)])) as f32);
        // A NaN ratio (non-finite S) counts as a failed test, not a pass.
        if ratios.iter().any(|t| t.is_nan() || *t > 1.0) {
            return Some((false, ratios));
        }
        let mut dx = SVector::<f64, N_X>::zeros();
        let (mut nu, mut h) = (nu0, h0);
        let mut k = SMatrix::<f64, N_X, 3>::zeros();
        for pass in 0..UPDATE_ITERATIONS {
            if pass > 0 {
                let (p, q) = self.boxplus(&dx);
                (nu, h) = model(&p, &q)?;
            }
            let s = h * self.cov * h.transpose() + r;
            let Some(s_inv) = s.try_inverse() else {
                self.counters.numerical_faults += 1;
                return Some((false, ratios));
            };
            k = self.cov * h.transpose() * s_inv;
            dx = k * (nu + h * dx);
        }
        let ikh = Cov::identity() - k * h;
        let cov = ikh * self.cov * ikh.transpose() + k * r * k.transpose();
        let cov = (cov + cov.transpose()) * 0.5;
        if !dx.iter().chain(cov.iter()).all(|x| x.is_finite()) {
            self.counters.numerical_faults += 1;
            return Some((false, ratios));
        }
        let (p, q) = self.boxplus(&dx);
        self.p_i = p;
        self.q_ib = q;
        self.v_i += dx.fixed_rows::<3>(IV);
        self.b_g += dx.fixed_rows::<3>(IB);
        self.cov = cov;
        Some((true, ratios))
    }

    /// Position and attitude of the estimate corrected by the error state `dx`.
    fn boxplus(&self, dx: &SVector<f64, N_X>) -> (Vector3<f64>, UnitQuaternion<f64>) {
        let p = self.p_i + dx.fixed_rows::<3>(IP);
        let q = UnitQuaternion::from_scaled_axis(dx.fixed_rows::<3>(ITH).into_owned()) * self.q_ib;
        (p, q)
    }

    /// The ICD estimate at `stamp_us`.
    pub fn estimate(&self, stamp_us: u64) -> NavEstimate {
        let r_bi = self.q_ib.to_rotation_matrix().into_inner();
        let goal_b = r_bi * -self.p_i;
        let vel_b = r_bi * self.v_i;
        let p_pp_b = r_bi * self.cov.fixed_view::<3, 3>(IP, IP) * r_bi.transpose();
        let sig = [0, 1, 2].map(|i| libm::sqrt(p_pp_b[(i, i)].max(0.0)));
        let att_sig = (0..3)
            .map(|i| libm::sqrt(self.cov[(ITH + i, ITH + i)].max(0.0)))
            .fold(0.0, f64::max);
        let q = self.q_ib.quaternion();
        let finite = self.cov.iter().all(|x| x.is_finite())
            && goal_b.iter().chain(vel_b.iter()).all(|x| x.is_finite())
            && q.coords.iter().all(|x| x.is_finite())
            && self.last_omega_b.iter().all(|x| x.is_finite());
        let valid = self.position_known
            && finite
            && sig.iter().all(|s| *s <= self.cfg.max_valid_pos_sigma_m)
            && att_sig <= self.cfg.max_valid_att_sigma_rad;
        NavEstimate {
            stamp_us,
            goal_pos_body_m: goal_b.map(|x| x as f32).into(),
            vel_body_mps: vel_b.map(|x| x as f32).into(),
            att_q_ib: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            omega_body_radps: self.last_omega_b.map(|x| x as f32).into(),
            pos_sigma_m: sig.map(|x| x as f32),
            valid,
        }
    }

    fn output(&self, stamp_us: u64) -> NavOutput {
        NavOutput {
            estimate: self.estimate(stamp_us),
            ratios: self.ratios,
            counters: self.counters,
        }
    }

    /// Error-state covariance, order `[δp, δv, δθ, δb_g]` (position and velocity in `I`).
    pub fn covariance(&self) -> &SMatrix<f64, N_X, N_X> {
        &self.cov
    }
    /// Vehicle position relative to the goal, in `I`, m.
    pub fn position_i(&self) -> Vector3<f64> {
        self.p_i
    }
    /// Vehicle velocity relative to the goal, in `I`, m/s.
    pub fn velocity_i(&self) -> Vector3<f64> {
        self.v_i
    }
    /// Attitude estimate `q_ib`.
    pub fn attitude(&self) -> UnitQuaternion<f64> {
        self.q_ib
    }
    /// Gyro-bias estimate, rad/s.
    pub fn gyro_bias(&self) -> Vector3<f64> {
        self.b_g
    }
    /// Latest innovation test ratios.
    pub fn ratios(&self) -> InnovationRatios {
        self.ratios
    }
    /// Acceptance counters.
    pub fn counters(&self) -> NavCounters {
        self.counters
    }

    /// Flips one bit of the state estimate, as a radiation upset would (fault injection for the
    /// SIL's `seu` fault; flight code never calls it). `pick` chooses uniformly among the 9 × 64
    /// bits of position, velocity and gyro bias; the attitude is left out, since a unit
    /// quaternion with one bit flipped is no longer one and the filter stores it normalized.
    pub fn flip_state_bit(&mut self, pick: u64) -> StateFlip {
        let component = (pick / 64 % 9) as usize;
        let bit = (pick % 64) as u32;
        let slot = match component {
            0..=2 => &mut self.p_i[component],
            3..=5 => &mut self.v_i[component - 3],
            _ => &mut self.b_g[component - 6],
        };
        let before = *slot;
        *slot = f64::from_bits(before.to_bits() ^ (1 << bit));
        StateFlip {
            component,
            bit,
            before,
            after: *slot,
        }
    }
}

/// One bit flipped in the state estimate by [`NavFilter::flip_state_bit`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateFlip {
    /// 0–2 position, 3–5 velocity, 6–8 gyro bias (x, y, z each).
    pub component: usize,
    /// Bit of the f64, 0 (mantissa's lowest) to 63 (sign).
    pub bit: u32,
    /// The value before the flip.
    pub before: f64,
    /// The value after.
    pub after: f64,
}
