//! The classical frame monitors against synthetic frames (STK-003..STK-006): a blackout, a noise
//! burst and a bias step are flagged within the stated latency at the shipped thresholds' scale;
//! clean frames at nominal statistics are not.

use fsw::icd::{ImuSample, NavEstimate, RadiationSample};
use models::rng::SplitMix64;
use stack::monitors::camera::CameraMonitor;
use stack::monitors::dose::DoseMonitor;
use stack::monitors::gyro::{GyroMonitor, WARM_UP_CYCLES};
use stack::monitors::lidar::LidarMonitor;
use stack::monitors::MISSING_SCORE;
use stack::{LidarScan, RgbdImage};

/// The shipped calibration's thresholds, rounded (models/weights/ta-ppo-fused.calibration.json).
const LIDAR_TAU: f32 = 0.22;
const CAMERA_TAU: f32 = 0.0042;
const IMU_TAU: f32 = 6.3;

/// A sweep of a wall 20 m ahead: 16 channels × 60 columns 2° apart, ranges with the nominal
/// one-sided U(0, 0.15 m) error plus Gaussian noise of σ `fault_sigma`.
fn wall_sweep(rng: &mut SplitMix64, fault_sigma: f32, t_s: f32) -> LidarScan {
    let mut points = Vec::new();
    for ch in 0..16 {
        let el = (-15.0f32 + 2.0 * ch as f32).to_radians();
        for col in 0..60 {
            let az = (-60.0f32 + 2.0 * col as f32).to_radians();
            let dir = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
            // The wall x = 20 − 0.5 t m: the vehicle closes at 0.5 m/s.
            let r0 = (20.0 - 0.5 * t_s) / dir[0];
            let r = r0 + 0.15 * rng.next_f32() + fault_sigma * rng.next_normal();
            points.push([dir[0] * r, dir[1] * r, dir[2] * r]);
        }
    }
    LidarScan {
        stamp_us: (t_s * 1e6) as u64,
        valid: true,
        points,
        ..Default::default()
    }
}

/// STK-003: the LiDAR monitor scores a clean sweep sequence below τ, a noise burst of σ = 0.2 m
/// above it by its second noisy sweep (0.1 s after the first), and a blackout at once.
#[test]
fn stk_003_lidar_monitor_flags_noise_and_blackout_not_clean_sweeps() {
    let mut rng = SplitMix64::new(3);
    let mut m = LidarMonitor::default();
    let mut worst_clean = 0.0f32;
    for k in 0..50 {
        let s = m.score(&wall_sweep(&mut rng, 0.0, k as f32 * 0.1), true);
        worst_clean = worst_clean.max(s);
    }
    assert!(
        worst_clean < 0.6 * LIDAR_TAU,
        "clean sweeps score {worst_clean}"
    );
    let _first = m.score(&wall_sweep(&mut rng, 0.2, 5.0), true);
    let second = m.score(&wall_sweep(&mut rng, 0.2, 5.1), true);
    assert!(second > LIDAR_TAU, "second noisy sweep scores {second}");
    // Between sweeps the score of the last one holds.
    assert_eq!(m.score(&wall_sweep(&mut rng, 0.0, 5.15), false), second);
    assert_eq!(m.score(&LidarScan::blank(5_200_000), false), MISSING_SCORE);
    // After the blackout the history starts again: no evidence until three sweeps match.
    assert_eq!(m.score(&wall_sweep(&mut rng, 0.0, 5.3), true), 0.0);
    assert_eq!(m.score(&wall_sweep(&mut rng, 0.0, 5.4), true), 0.0);
    let third = m.score(&wall_sweep(&mut rng, 0.0, 5.5), true);
    assert!(
        third > 0.0 && third < 0.6 * LIDAR_TAU,
        "third clean sweep scores {third}"
    );

    // A copy (the SIL's shadow stack) scores every later sweep exactly as the original, even
    // one made while its history was empty.
    let mut fresh = LidarMonitor::default();
    let mut copy = fresh.clone();
    for k in 0..6 {
        let sweep = wall_sweep(&mut rng, 0.2 * (k % 2) as f32, 6.0 + 0.1 * k as f32);
        assert_eq!(
            fresh.score(&sweep, true).to_bits(),
            copy.score(&sweep, true).to_bits()
        );
    }
    let mut later = fresh.clone();
    let sweep = wall_sweep(&mut rng, 0.2, 7.0);
    assert_eq!(
        fresh.score(&sweep, true).to_bits(),
        later.score(&sweep, true).to_bits()
    );
}

/// A lit sphere of radius 30 px on a black sky, with additive pixel noise of σ `sigma` clamped to
/// [0, 1] as the camera does, and a few white speckle pixels.
fn sphere_frame(rng: &mut SplitMix64, sigma: f32, speckle: usize) -> RgbdImage {
    let (w, h) = (96usize, 80usize);
    let mut pixels = vec![[0.0f32; 4]; w * h];
    for v in 0..h {
        for u in 0..w {
            let (x, y) = (u as f32 - 48.0, v as f32 - 40.0);
            let r2 = (x * x + y * y) / 900.0;
            if r2 < 1.0 {
                let shade = 0.03 + 0.8 * (1.0 - r2).sqrt();
                pixels[v * w + u] = [shade, shade * 0.9, shade * 0.8, 12.0];
            }
        }
    }
    for px in &mut pixels {
        for c in px.iter_mut().take(3) {
            *c = (*c + sigma * rng.next_normal()).clamp(0.0, 1.0);
        }
    }
    for _ in 0..speckle {
        let i = (rng.next_u64() % (w * h) as u64) as usize;
        pixels[i] = [1.0, 1.0, 1.0, pixels[i][3]];
    }
    RgbdImage {
        stamp_us: 0,
        valid: true,
        width: w,
        height: h,
        pixels,
    }
}

/// STK-004: the camera monitor scores a clean frame, even one with a radiation spike's
/// speckle, below τ; a frame with noise of σ = 0.2 far above it on its first frame; a blackout
/// at once.
#[test]
fn stk_004_camera_monitor_flags_noise_and_blackout_not_clean_frames() {
    let mut rng = SplitMix64::new(4);
    let mut m = CameraMonitor::default();
    let clean = m.score(&sphere_frame(&mut rng, 0.0, 0), true);
    let speckled = m.score(&sphere_frame(&mut rng, 0.0, 38), true);
    assert!(clean < CAMERA_TAU, "clean frame scores {clean}");
    assert!(speckled < CAMERA_TAU, "speckled frame scores {speckled}");
    let noisy = m.score(&sphere_frame(&mut rng, 0.2, 0), true);
    assert!(noisy > 5.0 * CAMERA_TAU, "noisy frame scores {noisy}");
    assert_eq!(m.score(&RgbdImage::blank(0, 96, 80), false), MISSING_SCORE);
    // A frame that cannot be scored (no rows, or pixels not matching its size) is not healthy.
    let mut wrong = sphere_frame(&mut rng, 0.0, 0);
    wrong.height = 0;
    assert_eq!(m.score(&wrong, true), MISSING_SCORE);
    wrong.height = 81;
    assert_eq!(m.score(&wrong, true), MISSING_SCORE);
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(v: [f32; 3]) -> [f32; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

/// Flies the gyro monitor on a body turning at a constant rate (0.05 rad/s about a tilted
/// axis), the reference vector measured with the sensor's 5·10⁻³ noise, and from `onset_s` a
/// bias error of `bias_dps` °/s perpendicular to it in the filter's rate; returns the seconds
/// from the onset to the first score above τ, and the largest score before the onset.
fn gyro_flight(bias_dps: f32, onset_s: f32, seconds: f32) -> (Option<f32>, f32) {
    let dt = 0.05f32;
    let mut rng = SplitMix64::new(5);
    let mut mon = GyroMonitor::new(dt);
    let omega = [0.03f32, -0.02, 0.035];
    let mut m = normalize([0.27, 0.53, 0.80]);
    let (mut first, mut worst_before) = (None, 0.0f32);
    for k in 0..(seconds / dt) as usize {
        let t = k as f32 * dt;
        // m turns at −ω in B (exact for this small step to first order; renormalized).
        let d = cross(omega, m);
        m = normalize([m[0] - d[0] * dt, m[1] - d[1] * dt, m[2] - d[2] * dt]);
        let meas = normalize(std::array::from_fn(|i| m[i] + 5e-3 * rng.next_normal()));
        let mut rate = omega;
        if t >= onset_s {
            let perp = normalize(cross(m, [0.0, 0.0, 1.0]));
            for i in 0..3 {
                rate[i] += bias_dps.to_radians() * perp[i];
            }
        }
        let imu = ImuSample {
            mag_ref_body: meas,
            valid: true,
            ..Default::default()
        };
        let nav = NavEstimate {
            omega_body_radps: rate,
            ..Default::default()
        };
        let s = mon.score(&imu, &nav);
        if t < onset_s {
            worst_before = worst_before.max(s);
        } else if s > IMU_TAU && first.is_none() {
            first = Some(t - onset_s);
        }
    }
    (first, worst_before)
}

/// STK-005: the gyro monitor stays below τ on a clean turning flight, scores nothing during its
/// warm-up, flags a 0.5 °/s bias error within 1.5 s and a 0.1 °/s one within 8 s; a missing
/// sample scores at once.
#[test]
fn stk_005_gyro_monitor_flags_a_bias_step_within_its_latency() {
    let (none, clean) = gyro_flight(0.0, 1e9, 90.0);
    assert_eq!(none, None);
    assert!(clean < 0.8 * IMU_TAU, "clean flight scores {clean}");
    let (big, before) = gyro_flight(0.5, 40.0, 60.0);
    assert!(before < IMU_TAU);
    assert!(
        big.is_some_and(|l| l <= 1.5),
        "0.5 °/s flagged after {big:?} s"
    );
    let (small, _) = gyro_flight(0.1, 40.0, 60.0);
    assert!(
        small.is_some_and(|l| l <= 8.0),
        "0.1 °/s flagged after {small:?} s"
    );

    let mut mon = GyroMonitor::new(0.05);
    let imu = ImuSample {
        mag_ref_body: [1.0, 0.0, 0.0],
        valid: true,
        ..Default::default()
    };
    let nav = NavEstimate::default();
    for _ in 0..WARM_UP_CYCLES - 1 {
        assert_eq!(mon.score(&imu, &nav), 0.0);
    }
    assert_eq!(mon.score(&ImuSample::default(), &nav), MISSING_SCORE);
    let nan = NavEstimate {
        omega_body_radps: [f32::NAN, 0.0, 0.0],
        ..Default::default()
    };
    assert_eq!(mon.score(&imu, &nan), MISSING_SCORE);
}

/// STK-006: the dosimeter monitor scores a steady background near 0 and a 20× spike far above
/// its 3.2 clean level; a missing or non-positive sample scores [`MISSING_SCORE`].
#[test]
fn stk_006_dose_monitor_flags_a_spike() {
    let mut rng = SplitMix64::new(6);
    let mut m = DoseMonitor::default();
    let sample = |d: f32| RadiationSample {
        dose_rate_ugy_s: d,
        valid: true,
    };
    let mut worst = 0.0f32;
    for _ in 0..400 {
        worst = worst.max(m.score(&sample(0.1 * (1.0 + 0.05 * rng.next_normal()))));
    }
    assert!(worst < 5.0, "background scores {worst}");
    assert!(m.score(&sample(2.1)) > 40.0);
    assert_eq!(m.score(&sample(0.0)), MISSING_SCORE);
    assert_eq!(
        m.score(&RadiationSample {
            dose_rate_ugy_s: 0.1,
            valid: false
        }),
        MISSING_SCORE
    );
}

/// STK-007: a LiDAR sweep or camera frame still held more than 0.5 s after it was taken (the
/// sensor stopped delivering) scores as missing; a recent one does not.
#[test]
fn stk_007_stale_payloads_score_as_missing() {
    use fsw::icd::SensorFrame;
    use stack::monitors::{FrameMonitors, STALE_AFTER_US};
    use stack::SensorInput;
    let mut rng = SplitMix64::new(7);
    let mut input = SensorInput {
        frame: SensorFrame {
            stamp_us: 0,
            ..Default::default()
        },
        lidar: std::sync::Arc::new(wall_sweep(&mut rng, 0.0, 0.0)),
        lidar_fresh: true,
        camera: std::sync::Arc::new(sphere_frame(&mut rng, 0.0, 0)),
        camera_fresh: true,
    };
    let mut m = FrameMonitors::new(0.05);
    let recent = m.score(&input, &NavEstimate::default());
    assert!(recent[0] < MISSING_SCORE && recent[1] < MISSING_SCORE);
    input.frame.stamp_us = STALE_AFTER_US + 1;
    input.lidar_fresh = false;
    input.camera_fresh = false;
    let stale = m.score(&input, &NavEstimate::default());
    assert_eq!((stale[0], stale[1]), (MISSING_SCORE, MISSING_SCORE));
}
