//! Navigation EKF: consistency (NEES) over a Monte Carlo set, bias convergence after a gyro-bias
//! jump, rejection of non-finite measurements, determinism.

use fsw::icd::{BeaconFix, ImuSample, SensorFrame};
use gnc::nav::model::{range_bearing, skew};
use gnc::nav::{NavConfig, NavFilter};
use gnc::sim::Rng;
use gnc::vehicle::DT_S;
use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector3};

/// Truth of one run and the sensor frames it produces, following the filter's stated sensor
/// model: gyro and accelerometer are the means over the interval ending at the stamp, the
/// reference vector and the beacon are taken at the stamp.
struct Truth {
    p_i: Vector3<f64>,
    v_i: Vector3<f64>,
    q_ib: UnitQuaternion<f64>,
    b_g: Vector3<f64>,
    t: f64,
    k: u64,
}

impl Truth {
    fn frame(&mut self, cfg: &NavConfig, rng: &mut Rng) -> SensorFrame {
        let t = self.t;
        // The reference trajectory: a slow tumble and a gentle, varying thrust.
        let omega = Vector3::new(
            0.05 * (0.2 * t).sin(),
            0.04 * (0.15 * t).cos(),
            0.03 * (0.1 * t + 1.0).sin(),
        );
        let f_b = Vector3::new(0.05 * (0.1 * t).sin(), 0.03 * (0.07 * t).cos(), 0.02);
        let w_p = Vector3::from(rng.normal3(cfg.perturb_accel_mps2));
        let a_i = self.q_ib.inverse() * f_b + w_p;
        let dt = DT_S;
        self.p_i += self.v_i * dt + a_i * (0.5 * dt * dt);
        self.v_i += a_i * dt;
        self.q_ib = UnitQuaternion::from_scaled_axis(-omega * dt) * self.q_ib;
        let gyro = omega + self.b_g + Vector3::from(rng.normal3(cfg.gyro_noise_radps));
        let accel = f_b + Vector3::from(rng.normal3(cfg.accel_noise_mps2));
        self.b_g += Vector3::from(rng.normal3(cfg.gyro_bias_walk * dt.sqrt()));
        self.t += dt;
        self.k += 1;
        let m = self.q_ib * Vector3::from(cfg.mag_ref_inertial)
            + Vector3::from(rng.normal3(cfg.mag_noise));
        let fresh = self.k % 20 == 1;
        let beacon = if fresh {
            let z = range_bearing(&(self.q_ib * -self.p_i));
            let sr = cfg.range_sigma_m + cfg.range_sigma_frac * z.x;
            BeaconFix {
                range_m: (z.x + sr * rng.normal()) as f32,
                azimuth_rad: (z.y + cfg.bearing_sigma_rad * rng.normal()) as f32,
                elevation_rad: (z.z + cfg.bearing_sigma_rad * rng.normal()) as f32,
                fresh: true,
            }
        } else {
            BeaconFix::default()
        };
        SensorFrame {
            stamp_us: self.k * 50_000,
            seq: self.k as u32,
            imu: ImuSample {
                gyro_radps: gyro.map(|x| x as f32).into(),
                accel_mps2: accel.map(|x| x as f32).into(),
                mag_ref_body: m.map(|x| x as f32).into(),
                valid: true,
            },
            beacon,
            ..SensorFrame::default()
        }
    }
}

/// A run's truth and a filter whose initial errors are drawn from its own initial covariance.
fn start(cfg: &NavConfig, rng: &mut Rng) -> (Truth, NavFilter) {
    let q_true = UnitQuaternion::from_scaled_axis(Vector3::from(rng.normal3(0.8)));
    let dth = Vector3::from(rng.normal3(cfg.init_att_sigma_rad));
    // R_true = Exp(δθ) R_est  ⇒  q_est = Exp(−δθ) q_true.
    let q_est = UnitQuaternion::from_scaled_axis(-dth) * q_true;
    let dir = Vector3::from(rng.normal3(1.0)).normalize();
    let truth = Truth {
        p_i: dir * rng.range(90.0, 110.0),
        v_i: Vector3::from(rng.normal3(cfg.init_vel_sigma_mps)),
        q_ib: q_true,
        b_g: Vector3::from(rng.normal3(cfg.init_bias_sigma_radps)),
        t: 0.0,
        k: 0,
    };
    let f = NavFilter::new(*cfg, q_est).expect("default config and a unit prior are valid");
    (truth, f)
}

/// The error in the quantities the filter can observe, and its covariance `J P Jᵀ`.
///
/// Rotating the whole scene about the reference vector's inertial direction `m_I` — the
/// attitude by −φ about `m_B`, the position and velocity by φ about `m_I` around the goal —
/// changes no measurement (the beacon is seen in `B`, the reference vector is that axis, the
/// accelerometer rotates along). That gauge direction is unobservable, so an EKF's estimate of
/// it is meaningless and its covariance there is known to shrink spuriously; NEES over the full
/// inertial state would test that artefact, not the navigation. Everything the policies and the
/// MPC consume is gauge-invariant: the goal position and velocity in `B`, the tilt of the
/// attitude away from `m_B` (two axes) and the gyro bias. Those 11 errors are tested.
fn invariant_error(
    truth: &Truth,
    f: &NavFilter,
    m_i: &Vector3<f64>,
) -> (SVector<f64, 11>, SMatrix<f64, 11, 11>) {
    let r_t = truth.q_ib.to_rotation_matrix().into_inner();
    let r_e = f.attitude().to_rotation_matrix().into_inner();
    let g_e = r_e * -f.position_i();
    let vb_e = r_e * f.velocity_i();
    let m_b = r_e * m_i;
    let e1 = m_b.cross(&Vector3::new(0.3, -0.5, 0.8)).normalize();
    let e2 = m_b.cross(&e1).normalize();
    let dth = (truth.q_ib * f.attitude().inverse()).scaled_axis();
    let mut e = SVector::<f64, 11>::zeros();
    e.fixed_rows_mut::<3>(0)
        .copy_from(&(r_t * -truth.p_i - g_e));
    e.fixed_rows_mut::<3>(3)
        .copy_from(&(r_t * truth.v_i - vb_e));
    e[6] = e1.dot(&dth);
    e[7] = e2.dot(&dth);
    e.fixed_rows_mut::<3>(8)
        .copy_from(&(truth.b_g - f.gyro_bias()));
    // Linearization of the same quantities in the error state [δp, δv, δθ, δb]:
    // δg = −R δp − [g]× δθ, δv_B = R δv − [v_B]× δθ, tilt = Eᵀ δθ.
    let mut j = SMatrix::<f64, 11, 12>::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&-r_e);
    j.fixed_view_mut::<3, 3>(0, 6).copy_from(&-skew(&g_e));
    j.fixed_view_mut::<3, 3>(3, 3).copy_from(&r_e);
    j.fixed_view_mut::<3, 3>(3, 6).copy_from(&-skew(&vb_e));
    j.fixed_view_mut::<1, 3>(6, 6).copy_from(&e1.transpose());
    j.fixed_view_mut::<1, 3>(7, 6).copy_from(&e2.transpose());
    j.fixed_view_mut::<3, 3>(8, 9)
        .copy_from(&Matrix3::identity());
    (e, j * f.covariance() * j.transpose())
}

/// Wilson–Hilferty approximation of the chi-square quantile with `k` degrees of freedom at the
/// standard-normal quantile `z` (accurate to well under 1% for k in the hundreds).
fn chi2_quantile(k: f64, z: f64) -> f64 {
    let c = 2.0 / (9.0 * k);
    k * (1.0 - c + z * c.sqrt()).powi(3)
}

#[test]
fn gnc_001_nees_within_chi_square_bounds() {
    const RUNS: usize = 20;
    const STEPS: usize = 600; // 30 s per run
    let cfg = NavConfig::default();
    let mut rng = Rng::new(2026);
    let m_i = Vector3::from(cfg.mag_ref_inertial);
    let mut nees_sum = vec![0.0; STEPS];
    for _ in 0..RUNS {
        let (mut truth, mut f) = start(&cfg, &mut rng);
        for (k, sum) in nees_sum.iter_mut().enumerate() {
            let frame = truth.frame(&cfg, &mut rng);
            let out = f.step(&frame);
            assert!(out.estimate.valid || k == 0);
            let (e, p) = invariant_error(&truth, &f, &m_i);
            let p_inv = p.try_inverse().expect("covariance stays positive definite");
            *sum += (e.transpose() * p_inv * e)[(0, 0)];
        }
        assert_eq!(f.counters().beacon_rejected_invalid, 0);
    }
    // Σ over runs of NEES ~ χ²(11·RUNS) when the filter is consistent; 95% two-sided bounds.
    let dof = (11 * RUNS) as f64;
    let lo = chi2_quantile(dof, -1.959_964) / RUNS as f64;
    let hi = chi2_quantile(dof, 1.959_964) / RUNS as f64;
    let anees: Vec<f64> = nees_sum.iter().map(|s| s / RUNS as f64).collect();
    let inside = anees.iter().filter(|a| (lo..=hi).contains(*a)).count();
    let frac = inside as f64 / STEPS as f64;
    let mean = anees.iter().sum::<f64>() / STEPS as f64;
    println!("ANEES bounds [{lo:.2}, {hi:.2}], mean {mean:.2}, inside {frac:.3}");
    assert!(
        frac >= 0.90,
        "only {frac:.3} of the time points inside [{lo:.2}, {hi:.2}]"
    );
    assert!((lo..=hi).contains(&mean), "time-averaged ANEES {mean:.2}");
}

#[test]
fn gnc_002_gyro_bias_converges_after_jump() {
    // Gyro noise of 0.03 rad/s per sample (SPEC §3) sets a floor of about 0.05 °/s per axis on
    // what any filter can know of the bias, so convergence is judged against the filter's own
    // σ (which must itself be small against the jump) over a few runs.
    let cfg = NavConfig::default();
    // Within the fault space's U(0.1, 0.5) °/s per axis.
    let jump = Vector3::new(0.4, -0.3, 0.35) * core::f64::consts::PI / 180.0;
    let mut mean_final = 0.0;
    const SEEDS: [u64; 4] = [77, 78, 79, 80];
    for seed in SEEDS {
        let mut rng = Rng::new(seed);
        let (mut truth, mut f) = start(&cfg, &mut rng);
        truth.b_g = Vector3::zeros();
        let mut err_at_jump = 0.0;
        for k in 0..1600 {
            if k == 400 {
                truth.b_g += jump; // at 20 s: a persistent bias jump (SPEC §4)
                err_at_jump = (truth.b_g - f.gyro_bias()).norm();
            }
            let frame = truth.frame(&cfg, &mut rng);
            let out = f.step(&frame);
            assert!(out.estimate.valid || k == 0);
        }
        let err = truth.b_g - f.gyro_bias();
        let sig: Vec<f64> = (9..12).map(|i| f.covariance()[(i, i)].sqrt()).collect();
        println!(
            "seed {seed}: bias error {:?} deg/s, sigma {:?} deg/s",
            err.map(f64::to_degrees).as_slice(),
            sig.iter().map(|s| s.to_degrees()).collect::<Vec<_>>()
        );
        assert!(err_at_jump > 0.8 * jump.norm());
        for i in 0..3 {
            assert!(
                sig[i] < 0.25 * jump.abs().min(),
                "σ {} too wide to mean anything",
                sig[i]
            );
            assert!(
                err[i].abs() < 3.0 * sig[i],
                "axis {i}: {} vs 3σ {}",
                err[i],
                3.0 * sig[i]
            );
        }
        mean_final += err.norm() / SEEDS.len() as f64;
    }
    println!(
        "mean final error {:.3} of the jump",
        mean_final / jump.norm()
    );
    assert!(
        mean_final < 0.3 * jump.norm(),
        "mean error {mean_final} of jump {}",
        jump.norm()
    );
}

#[test]
fn gnc_003_non_finite_measurements_rejected_and_counted() {
    let cfg = NavConfig::default();
    let mut rng = Rng::new(5);
    let (mut truth, mut a) = start(&cfg, &mut rng);
    for _ in 0..100 {
        let frame = truth.frame(&cfg, &mut rng);
        a.step(&frame);
    }
    let mut b = a.clone();
    let frame = truth.frame(&cfg, &mut rng);
    // Reference: the same frame with no beacon fix and a reference vector that fails the
    // unit-norm check, i.e. neither aiding source fused.
    let mut without = frame;
    without.beacon = BeaconFix::default();
    without.imu.mag_ref_body = [0.0; 3];
    let mut bad = frame;
    bad.beacon = BeaconFix {
        range_m: f32::NAN,
        azimuth_rad: 0.1,
        elevation_rad: 0.0,
        fresh: true,
    };
    bad.imu.mag_ref_body[1] = f32::INFINITY;
    let out_a = a.step(&without);
    let out_b = b.step(&bad);
    // The non-finite fix and vector are counted and leave the state exactly as if they had
    // not arrived.
    assert_eq!(out_b.counters.beacon_rejected_invalid, 1);
    assert_eq!(
        out_b.counters.mag_rejected_invalid,
        out_a.counters.mag_rejected_invalid
    );
    assert_eq!(out_a.counters.beacon_rejected_invalid, 0);
    assert_eq!(out_a.estimate, out_b.estimate);
    assert_eq!(a.covariance(), b.covariance());
    assert!(out_b.estimate.valid);
    // A non-finite IMU sample is not propagated: the estimate stays finite and valid.
    let mut nan_imu = truth.frame(&cfg, &mut rng);
    nan_imu.imu.gyro_radps[0] = f32::NAN;
    nan_imu.imu.accel_mps2[2] = f32::NEG_INFINITY;
    let out = b.step(&nan_imu);
    assert_eq!(out.counters.imu_rejected_invalid, 1);
    let est = out.estimate;
    assert!(est.valid);
    for x in est
        .goal_pos_body_m
        .iter()
        .chain(est.vel_body_mps.iter())
        .chain(est.att_q_ib.iter())
        .chain(est.omega_body_radps.iter())
        .chain(est.pos_sigma_m.iter())
    {
        assert!(x.is_finite());
    }
    assert!(b.covariance().iter().all(|x| x.is_finite()));
}

#[test]
fn gnc_003_nan_beacon_leaves_state_untouched() {
    let cfg = NavConfig::default();
    let mut rng = Rng::new(9);
    let (mut truth, mut a) = start(&cfg, &mut rng);
    for _ in 0..50 {
        let frame = truth.frame(&cfg, &mut rng);
        a.step(&frame);
    }
    let mut b = a.clone();
    let mut frame = truth.frame(&cfg, &mut rng);
    frame.beacon.fresh = false;
    let mut bad = frame;
    bad.beacon = BeaconFix {
        range_m: 50.0,
        azimuth_rad: f32::NAN,
        elevation_rad: 0.0,
        fresh: true,
    };
    let oa = a.step(&frame);
    let ob = b.step(&bad);
    assert_eq!(oa.estimate, ob.estimate);
    assert_eq!(ob.counters.beacon_rejected_invalid, 1);
    assert_eq!(a.covariance(), b.covariance());
}

#[test]
fn gnc_004_innovation_ratios_in_px4_form_and_gate_rejects_outlier() {
    let cfg = NavConfig::default();
    let mut rng = Rng::new(11);
    let (mut truth, mut f) = start(&cfg, &mut rng);
    for _ in 0..200 {
        let frame = truth.frame(&cfg, &mut rng);
        f.step(&frame);
    }
    let good = f.ratios().beacon;
    assert!(good.iter().all(|r| *r >= 0.0 && *r <= 1.0), "{good:?}");
    // A fix 30 m off in range is far outside the 5σ gate.
    let z = range_bearing(&(f.attitude() * -f.position_i()));
    let before = f.counters().beacon_rejected_gate;
    let fused = f.fuse_beacon(&BeaconFix {
        range_m: (z.x + 30.0) as f32,
        azimuth_rad: z.y as f32,
        elevation_rad: z.z as f32,
        fresh: true,
    });
    assert!(!fused);
    assert_eq!(f.counters().beacon_rejected_gate, before + 1);
    assert!(f.ratios().beacon[0] > 1.0);
}

#[test]
fn gnc_005_filter_is_deterministic() {
    let run = || {
        let cfg = NavConfig::default();
        let mut rng = Rng::new(3);
        let (mut truth, mut f) = start(&cfg, &mut rng);
        let mut last = None;
        for _ in 0..300 {
            let frame = truth.frame(&cfg, &mut rng);
            last = Some(f.step(&frame));
        }
        (last, *f.covariance())
    };
    let (a, pa) = run();
    let (b, pb) = run();
    assert_eq!(a, b);
    assert_eq!(pa.as_slice(), pb.as_slice());
}

#[test]
fn gnc_006_imu_blackout_degrades_gracefully_and_recovers() {
    // SPEC §4: a blackout of 2–6 s may hit the IMU. The filter coasts, says it is less sure,
    // and is consistent again once samples return.
    let cfg = NavConfig::default();
    let m_i = Vector3::from(cfg.mag_ref_inertial);
    let mut rng = Rng::new(41);
    let (mut truth, mut f) = start(&cfg, &mut rng);
    let mut sigma_before = 0.0;
    let mut sigma_peak: f64 = 0.0;
    for k in 0..800 {
        let mut frame = truth.frame(&cfg, &mut rng);
        if (300..400).contains(&k) {
            frame.imu = ImuSample::default(); // 5 s blackout: zero frame, valid = false
        }
        let out = f.step(&frame);
        let sig = f.covariance()[(6, 6)].sqrt();
        if k == 299 {
            sigma_before = sig;
        }
        if (300..400).contains(&k) {
            sigma_peak = sigma_peak.max(sig);
            assert!(out.estimate.valid, "a 5 s coast keeps the estimate usable");
        }
    }
    assert_eq!(f.counters().imu_missing, 100);
    assert!(
        sigma_peak > 2.0 * sigma_before,
        "{sigma_peak} vs {sigma_before}"
    );
    // 20 s after the blackout: the observable errors are consistent again (χ²(11) 99.9 %).
    let (e, p) = invariant_error(&truth, &f, &m_i);
    let nees = (e.transpose() * p.try_inverse().expect("positive definite") * e)[(0, 0)];
    assert!(nees < 31.3, "NEES {nees}");
}

#[test]
fn gnc_004_repeated_gate_rejections_reset_position_to_beacon() {
    let cfg = NavConfig::default();
    let mut rng = Rng::new(12);
    let (mut truth, mut f) = start(&cfg, &mut rng);
    for _ in 0..100 {
        let frame = truth.frame(&cfg, &mut rng);
        f.step(&frame);
    }
    // The beacon now consistently says the goal is 30 m farther than the filter believes.
    let g = f.attitude() * -f.position_i();
    let z = range_bearing(&(g * ((g.norm() + 30.0) / g.norm())));
    let fix = BeaconFix {
        range_m: z.x as f32,
        azimuth_rad: z.y as f32,
        elevation_rad: z.z as f32,
        fresh: true,
    };
    for i in 0..cfg.beacon_reset_after {
        let fused = f.fuse_beacon(&fix);
        assert_eq!(fused, i + 1 == cfg.beacon_reset_after, "fix {i}");
    }
    assert_eq!(f.counters().beacon_resets, 1);
    let g_after = f.attitude() * -f.position_i();
    assert!(
        (g_after.norm() - z.x).abs() < 1e-3,
        "{} vs {}",
        g_after.norm(),
        z.x
    );
    assert!(f.estimate(0).valid);
}

mod arbitrary_frames {
    use super::*;
    use proptest::prelude::*;

    fn any_frame() -> impl Strategy<Value = SensorFrame> {
        let f = proptest::num::f32::ANY;
        (
            any::<u64>(),
            proptest::array::uniform3(f),
            proptest::array::uniform3(f),
            proptest::array::uniform3(f),
            any::<bool>(),
            proptest::array::uniform3(f),
            any::<bool>(),
        )
            .prop_map(|(stamp_us, g, a, m, valid, b, fresh)| SensorFrame {
                stamp_us,
                imu: ImuSample {
                    gyro_radps: g,
                    accel_mps2: a,
                    mag_ref_body: m,
                    valid,
                },
                beacon: BeaconFix {
                    range_m: b[0],
                    azimuth_rad: b[1],
                    elevation_rad: b[2],
                    fresh,
                },
                ..SensorFrame::default()
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// GNC-003: whatever arrives, nothing non-finite reaches the state or the output.
        #[test]
        fn gnc_003_arbitrary_frames_never_poison_the_filter(
            frames in proptest::collection::vec(any_frame(), 1..30)) {
            let cfg = NavConfig::default();
            let mut f = NavFilter::with_position(
                cfg, UnitQuaternion::identity(), Vector3::new(50.0, -20.0, 10.0), 1.0)
                .expect("finite prior");
            for frame in &frames {
                let est = f.step(frame).estimate;
                let all = est.goal_pos_body_m.iter()
                    .chain(est.vel_body_mps.iter())
                    .chain(est.att_q_ib.iter())
                    .chain(est.omega_body_radps.iter())
                    .chain(est.pos_sigma_m.iter());
                for x in all {
                    prop_assert!(x.is_finite(), "{est:?}");
                }
                prop_assert!(f.covariance().iter().all(|x| x.is_finite()));
            }
        }
    }
}

#[test]
fn gnc_003_invalid_config_and_prior_rejected() {
    use gnc::nav::NavError;
    let cfg = NavConfig::default();
    let q = UnitQuaternion::identity();
    let bad = NavConfig {
        mag_noise: f64::NAN,
        ..cfg
    };
    assert_eq!(
        NavFilter::new(bad, q).err(),
        Some(NavError::InvalidConfig("mag_noise"))
    );
    let bad = NavConfig {
        beacon_gate: 0.0,
        ..cfg
    };
    assert_eq!(
        NavFilter::new(bad, q).err(),
        Some(NavError::InvalidConfig("beacon_gate"))
    );
    let bad = NavConfig {
        mag_ref_inertial: [1.0, 1.0, 0.0],
        ..cfg
    };
    assert_eq!(
        NavFilter::new(bad, q).err(),
        Some(NavError::InvalidConfig("mag_ref_inertial"))
    );
    let nan_q = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
    assert_eq!(
        NavFilter::new(cfg, nan_q).err(),
        Some(NavError::InvalidPrior("attitude"))
    );
    let p = Vector3::new(f64::INFINITY, 0.0, 0.0);
    assert_eq!(
        NavFilter::with_position(cfg, q, p, 1.0).err(),
        Some(NavError::InvalidPrior("position"))
    );
    assert!(NavFilter::with_position(cfg, q, Vector3::zeros(), -1.0).is_err());
    assert!(NavFilter::new(cfg, q).is_ok());
}
