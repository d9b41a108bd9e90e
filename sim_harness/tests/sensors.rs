//! Sensor geometry and models against analytic answers (SIM-010..SIM-018).

use aeronav_sim::config::{
    EnvConfig, SensorConfig, VehicleConfig, WorldConfig, VLP16_ELEVATIONS_DEG,
};
use aeronav_sim::debris::{DebrisShape, DebrisSpec};
use aeronav_sim::plant::{DebrisView, Plant};
use aeronav_sim::rng::{SimRng, Stream};
use aeronav_sim::sensors::camera::{Camera, CameraNoise, Lighting, AMBIENT};
use aeronav_sim::sensors::imu::Imu;
use aeronav_sim::sensors::lidar::{Lidar, LidarNoise, VoxelGrid};
use aeronav_sim::sensors::radiation::Dosimeter;
use aeronav_sim::{Env, Scenario};
use fsw::icd::ActuatorCommand;
use rapier3d::math::{Pose, Rotation, Vector};

fn spec(shape: DebrisShape, position: [f32; 3], albedo: f32) -> DebrisSpec {
    DebrisSpec {
        shape,
        position,
        rotation: [0.0; 3],
        linvel: [0.0; 3],
        angvel: [0.0; 3],
        density: 1000.0,
        albedo: [albedo; 3],
        specular: 0.0,
        near_segment: false,
    }
}

fn plant_with(debris: &[DebrisSpec]) -> (Plant, Vec<DebrisView>) {
    let plant = Plant::new(
        &VehicleConfig::default(),
        [8.0; 3],
        &WorldConfig::default(),
        0.05,
        Pose::IDENTITY,
        debris,
        SimRng::new(0, Stream::Perturbation),
    );
    let mut views = Vec::new();
    plant.debris_views(&mut views);
    (plant, views)
}

/// First root of |t·d − c|² = r² for unit d.
fn sphere_hit(d: [f32; 3], c: [f32; 3], r: f32) -> f32 {
    let dc = d[0] * c[0] + d[1] * c[1] + d[2] * c[2];
    let cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
    dc - (dc * dc - cc + r * r).sqrt()
}

#[test]
fn sim_010_vlp16_channel_elevations_and_columns() {
    let paper = SensorConfig::paper();
    let lidar = Lidar::new(&paper.lidar, SimRng::new(1, Stream::Lidar));
    assert_eq!(lidar.columns(), 1800, "0.2 deg resolution is 1,800 columns");
    assert_eq!(paper.lidar.rays_per_scan(), 28_800);
    let el = lidar.elevations_rad();
    for (k, e) in el.iter().enumerate() {
        let expect = (-15.0 + 2.0 * k as f32).to_radians();
        assert!((e - expect).abs() < 1e-6, "channel {k}: {e} vs {expect}");
        assert_eq!(VLP16_ELEVATIONS_DEG[k], -15.0 + 2.0 * k as f32);
        // The ray's elevation angle is the channel's, in every column.
        for col in [0, 450, 901, 1799] {
            let d = lidar.ray_dir_body(k, col);
            assert!((d[2].asin() - expect).abs() < 1e-5);
            let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            assert!((n - 1.0).abs() < 1e-6);
            let az = d[1].atan2(d[0]).rem_euclid(std::f32::consts::TAU);
            let expect_az = (col as f32 * 0.2).to_radians();
            assert!(
                (az - expect_az).abs() < 1e-4,
                "col {col}: {az} vs {expect_az}"
            );
        }
    }
    let train = SensorConfig::train();
    assert!(train.lidar.columns() < paper.lidar.columns() / 4);
}

/// SIM-018: the elevation table is sin/cos in double rounded to f32 — what an optimizing build
/// folds over the constant table — so a dev build (which would call glibc's `sinf` at run
/// time, one ulp off at −13°) flies the release build's rays bit for bit.
#[test]
fn sim_018_elevation_table_is_the_same_in_every_build() {
    let lidar = Lidar::new(&SensorConfig::paper().lidar, SimRng::new(1, Stream::Lidar));
    for (k, e) in VLP16_ELEVATIONS_DEG.iter().enumerate() {
        let r = f64::from(std::hint::black_box(e.to_radians()));
        // Column 0: azimuth 0, cos 1 exactly, so the direction is (cos e, 0, sin e).
        let d = lidar.ray_dir_body(k, 0);
        assert_eq!(
            d[2].to_bits(),
            (r.sin() as f32).to_bits(),
            "sin, channel {k}"
        );
        assert_eq!(
            d[0].to_bits(),
            (r.cos() as f32).to_bits(),
            "cos, channel {k}"
        );
    }
}

#[test]
fn sim_011_lidar_ray_hits_sphere_and_box_at_analytic_range() {
    let ball_c = [20.0, 0.0, 0.0];
    let box_c = [0.0, 30.0, 0.0];
    let (plant, views) = plant_with(&[
        spec(DebrisShape::Ball(2.0), ball_c, 0.5),
        spec(DebrisShape::Cuboid([1.0, 1.0, 5.0]), box_c, 0.5),
    ]);
    let mut lidar = Lidar::new(&SensorConfig::paper().lidar, SimRng::new(1, Stream::Lidar));
    let cols = lidar.columns();
    let ranges = lidar.true_ranges(&plant.vehicle_pose(), &views, plant.debris());
    // Channel 8 (+1 deg), column 0 (azimuth 0) meets the ball.
    let d = lidar.ray_dir_body(8, 0);
    let expect = sphere_hit(d, ball_c, 2.0);
    let got = ranges[8 * cols];
    assert!((got - expect).abs() < 1e-3, "ball: {got} vs {expect}");
    // Channel 7 (-1 deg), column 450 (azimuth 90 deg) meets the box face y = 29.
    let expect = 29.0 / 1f32.to_radians().cos();
    let got = ranges[7 * cols + 450];
    assert!((got - expect).abs() < 1e-3, "box: {got} vs {expect}");
    // The top channel passes over the ball (angular radius asin(0.1) = 5.7 deg).
    assert!(ranges[15 * cols].is_infinite());
    // Every finite range is the sphere's or the box's analytic answer.
    let mut hits = 0;
    for ch in 0..16 {
        for col in 0..cols {
            let r = ranges[ch * cols + col];
            if r.is_finite() {
                hits += 1;
                let d = lidar.ray_dir_body(ch, col);
                let p = [d[0] * r, d[1] * r, d[2] * r];
                let on_ball = ((p[0] - 20.0).powi(2) + p[1].powi(2) + p[2].powi(2)).sqrt();
                let in_box = (p[0].abs() <= 1.0 + 1e-3)
                    && ((p[1] - 30.0).abs() <= 1.0 + 1e-3)
                    && (p[2].abs() <= 5.0 + 1e-3);
                assert!(
                    (on_ball - 2.0).abs() < 1e-3 || in_box,
                    "ray {ch},{col} at {p:?}"
                );
            }
        }
    }
    assert!(hits > 100, "{hits} hits");
}

#[test]
fn sim_011_culled_lidar_matches_rapier_query_pipeline() {
    let mut cfg = EnvConfig::paper();
    cfg.sensors.lidar.horizontal_res_deg = 1.0;
    cfg.world.debris_count = (80, 80);
    let mut env = Env::new(cfg.clone()).expect("valid config");
    let mut total_hits = 0;
    for seed in 0..3 {
        env.reset(seed);
        // One step so the broad phase behind the query pipeline is built.
        env.step(&ActuatorCommand::ZERO, false).expect("step");
        let plant = env.plant().expect("reset");
        let pose = plant.vehicle_pose();
        let mut views = Vec::new();
        plant.debris_views(&mut views);
        let mut lidar = Lidar::new(&cfg.sensors.lidar, SimRng::new(1, Stream::Lidar));
        let culled = lidar.true_ranges(&pose, &views, plant.debris());
        let o = [pose.translation.x, pose.translation.y, pose.translation.z];
        for ch in 0..16 {
            for col in 0..lidar.columns() {
                let db = lidar.ray_dir_body(ch, col);
                let d = pose.rotation * Vector::new(db[0], db[1], db[2]);
                let bvh = plant.cast_ray_bvh(o, [d.x, d.y, d.z], 100.0);
                let c = culled[ch * lidar.columns() + col];
                match bvh {
                    Some(b) => {
                        total_hits += 1;
                        assert!(
                            (c - b).abs() < 1e-4 * b.max(1.0),
                            "ray {ch},{col}: {c} vs {b}"
                        );
                    }
                    None => assert!(c.is_infinite(), "ray {ch},{col}: culled {c}, BVH none"),
                }
            }
        }
    }
    assert!(total_hits > 0, "the check saw no hits");
}

#[test]
fn sim_012_voxel_grid_of_known_points() {
    let pts = [
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0],
        [-50.0, -50.0, -12.5],
        [49.99, 49.99, 12.49],
        [10.0, -20.0, 3.0],
        [50.0, 0.0, 0.0],   // upper faces are exclusive: outside
        [0.0, 0.0, -12.6],  // below the grid
        [-70.0, 10.0, 0.0], // beyond x
    ];
    let (g, inside) = VoxelGrid::from_points(&pts);
    assert_eq!(inside, 5);
    assert_eq!(g.total(), 5);
    assert_eq!(g.get(16, 16, 4), 2);
    assert_eq!(g.get(0, 0, 0), 1);
    assert_eq!(g.get(31, 31, 7), 1);
    // (10 + 50) / 3.125 = 19.2, (−20 + 50) / 3.125 = 9.6, (3 + 12.5) / 3.125 = 4.96.
    assert_eq!(g.get(19, 9, 4), 1);
    assert_eq!(g.as_slice().len(), 32 * 32 * 8);
    assert_eq!(VoxelGrid::index(19, 9, 4), (19 * 32 + 9) * 8 + 4);
    assert_eq!(g.as_slice()[VoxelGrid::index(19, 9, 4)], 1);
}

#[test]
fn sim_013_lidar_range_noise_is_uniform_and_max_range_holds() {
    let (plant, views) = plant_with(&[
        spec(DebrisShape::Ball(2.0), [20.0, 0.0, 0.0], 0.5),
        spec(DebrisShape::Ball(3.0), [0.0, -120.0, 0.0], 0.5), // beyond 100 m
    ]);
    let mut lidar = Lidar::new(&SensorConfig::train().lidar, SimRng::new(3, Stream::Lidar));
    let pose = plant.vehicle_pose();
    let truth = lidar.true_ranges(&pose, &views, plant.debris());
    let cols = lidar.columns();
    let noise = LidarNoise {
        range_noise_max_m: 0.15,
        ..Default::default()
    };
    let mut errs = Vec::new();
    for k in 0..200 {
        let scan = lidar.scan(k, &pose, &views, plant.debris(), &noise);
        assert!(scan.valid);
        for p in &scan.points {
            let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            // Match each return to its ray by direction.
            let el = (p[2] / r).asin().to_degrees();
            let ch = ((el + 15.0) / 2.0).round() as usize;
            let az = p[1].atan2(p[0]).rem_euclid(std::f32::consts::TAU);
            let col = (az / (std::f32::consts::TAU / cols as f32)).round() as usize % cols;
            let t = truth[ch * cols + col];
            assert!(t.is_finite(), "return without a true hit");
            assert!(r < 100.0, "return beyond max range");
            errs.push(r - t);
        }
    }
    assert!(errs.len() > 1000);
    let (mn, mx) = errs
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &e| (a.min(e), b.max(e)));
    assert!(mn >= -1e-4 && mx <= 0.15 + 1e-4, "errors in [{mn}, {mx}]");
    let mean = errs.iter().sum::<f32>() / errs.len() as f32;
    assert!((mean - 0.075).abs() < 0.005, "mean error {mean}");
}

#[test]
fn sim_014_camera_depth_and_shading_match_analytic() {
    let c = [10.0, 0.0, 0.0];
    let (plant, views) = plant_with(&[spec(DebrisShape::Ball(2.0), c, 0.5)]);
    let cfg = SensorConfig::train().camera;
    let mut cam = Camera::new(&cfg, SimRng::new(1, Stream::Camera));
    let pose = plant.vehicle_pose();
    let sun = [-1.0, 0.0, 0.0]; // behind the camera: the visible face is lit
    for intensity in [1.0f32, 0.0] {
        let light = Lighting {
            sun_dir_inertial: sun,
            sun_intensity: intensity,
            glint: false,
        };
        let img = cam.render(
            0,
            &pose,
            &views,
            plant.debris(),
            &light,
            &CameraNoise::default(),
        );
        assert!(img.valid);
        assert_eq!(img.pixels.len(), cfg.width * cfg.height);
        let mut hits = 0;
        for v in 0..cfg.height {
            for u in 0..cfg.width {
                let d = cam.pixel_dir_body(u, v);
                let px = img.pixels[v * cfg.width + u];
                let dc = d[0] * c[0];
                let disc = dc * dc - 100.0 + 4.0;
                if disc < -1e-2 {
                    assert_eq!(px, [0.0; 4], "pixel {u},{v} should see black space");
                } else if disc > 1e-2 {
                    hits += 1;
                    let t = sphere_hit(d, c, 2.0);
                    assert!((px[3] - t * d[0]).abs() < 1e-3, "depth at {u},{v}");
                    let n = [(t * d[0] - c[0]) / 2.0, t * d[1] / 2.0, t * d[2] / 2.0];
                    let lambert = (-n[0]).max(0.0);
                    let expect = 0.5 * (AMBIENT + intensity * lambert);
                    for ch in 0..3 {
                        assert!(
                            (px[ch] - expect).abs() < 1e-3,
                            "rgb at {u},{v}: {px:?} vs {expect}"
                        );
                    }
                }
            }
        }
        // asin(0.2) = 11.5 deg half-angle: a disc of roughly (2·11.5/87·96)² · π/4 pixels.
        assert!(hits > 300, "{hits} pixels on the ball");
    }
}

#[test]
fn sim_015_imu_gyro_noise_bias_accel_and_reference() {
    let sigma = 0.03f32.to_radians();
    let mut imu = Imu::new(sigma, false, SimRng::new(9, Stream::Imu));
    let omega = [0.1, -0.2, 0.3];
    let q_ib = Rotation::from_axis_angle(Vector::Z, 0.5);
    let a_i = [0.2, 0.0, -0.1];
    let a_b = q_ib * Vector::new(a_i[0], a_i[1], a_i[2]);
    let n = 4000;
    let mut sum = [0.0f64; 3];
    let mut sq = [0.0f64; 3];
    for _ in 0..n {
        let s = imu.sample(omega, a_i, q_ib);
        assert!(s.valid);
        for k in 0..3 {
            let e = (s.gyro_radps[k] - omega[k]) as f64;
            sum[k] += e;
            sq[k] += e * e;
        }
        let m = s.mag_ref_body;
        assert!(((m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt() - 1.0).abs() < 1e-5);
        assert!((s.accel_mps2[0] - a_b.x).abs() < 6e-3);
        assert!((s.accel_mps2[2] - a_b.z).abs() < 6e-3);
    }
    for k in 0..3 {
        let mean = sum[k] / n as f64;
        let std = (sq[k] / n as f64 - mean * mean).sqrt();
        assert!(
            mean.abs() < 4.0 * sigma as f64 / (n as f64).sqrt(),
            "axis {k} mean {mean}"
        );
        assert!(
            (std / sigma as f64 - 1.0).abs() < 0.05,
            "axis {k} std {std}"
        );
    }
    let jump = [0.3f32.to_radians(), 0.0, -0.2f32.to_radians()];
    imu.add_bias(jump);
    assert_eq!(imu.bias_radps(), jump);
    let mut s0 = 0.0f64;
    for _ in 0..n {
        s0 += (imu.sample(omega, a_i, q_ib).gyro_radps[0] - omega[0]) as f64;
    }
    let mean = s0 / n as f64;
    assert!((mean - jump[0] as f64).abs() < 4.0 * sigma as f64 / (n as f64).sqrt());
}

#[test]
fn sim_016_radiation_background_spikes_ghosts_and_speckle() {
    let mut dos = Dosimeter::new(0.1, 0.0, SimRng::new(2, Stream::Radiation));
    let mut mean = 0.0;
    for k in 0..1000 {
        let r = dos.read(k as f64 * 0.05, 0.05, None);
        assert!(r.sample.valid);
        assert_eq!(r.spike_intensity, 0.0);
        mean += r.sample.dose_rate_ugy_s / 1000.0;
    }
    assert!((mean - 0.1).abs() < 0.002, "background {mean}");
    let r = dos.read(60.0, 0.05, Some(50.0));
    assert!(
        r.sample.dose_rate_ugy_s > 0.1 * 40.0,
        "spike dose {}",
        r.sample.dose_rate_ugy_s
    );
    assert!((r.spike_intensity - 0.5).abs() < 1e-6);
    // Natural spikes happen at their rate.
    let mut dos = Dosimeter::new(0.1, 1.0, SimRng::new(4, Stream::Radiation));
    let spiking = (0..2000)
        .filter(|k| dos.read(*k as f64 * 0.05, 0.05, None).spike_intensity > 0.0)
        .count();
    assert!(spiking > 100, "{spiking} spike steps");

    let (plant, views) = plant_with(&[]);
    let pose = plant.vehicle_pose();
    let mut lidar = Lidar::new(&SensorConfig::paper().lidar, SimRng::new(5, Stream::Lidar));
    let quiet = lidar.scan(0, &pose, &views, plant.debris(), &LidarNoise::default());
    assert!(quiet.points.is_empty() && lidar.ghosts_in_last_scan() == 0);
    let spike = LidarNoise {
        spike_intensity: 1.0,
        ..Default::default()
    };
    let noisy = lidar.scan(0, &pose, &views, plant.debris(), &spike);
    let ghosts = lidar.ghosts_in_last_scan();
    assert!(ghosts > 10, "{ghosts} ghosts");
    assert_eq!(noisy.points.len(), ghosts as usize);

    let cfg = SensorConfig::train().camera;
    let mut cam = Camera::new(&cfg, SimRng::new(6, Stream::Camera));
    let light = Lighting {
        sun_dir_inertial: [0.0, 0.0, 1.0],
        sun_intensity: 1.0,
        glint: false,
    };
    let calm = cam.render(
        0,
        &pose,
        &views,
        plant.debris(),
        &light,
        &CameraNoise::default(),
    );
    assert!(calm.pixels.iter().all(|p| *p == [0.0; 4]));
    let hot = cam.render(
        0,
        &pose,
        &views,
        plant.debris(),
        &light,
        &CameraNoise {
            spike_intensity: 1.0,
            fault_sigma: 0.0,
        },
    );
    let speckles = hot.pixels.iter().filter(|p| p[0] == 1.0).count();
    assert!(speckles > 5, "{speckles} speckles");
}

#[test]
fn sim_017_beacon_fix_at_one_hz_near_truth() {
    let mut cfg = EnvConfig::train();
    cfg.world.debris_count = (0, 0);
    cfg.faults = aeronav_sim::config::FaultConfig::none();
    let mut env = Env::new(cfg).expect("valid config");
    let sc = Scenario {
        start_m: [0.0, 0.0, 0.0],
        goal_m: [60.0, 0.0, 0.0],
        att_q_bi: Some([1.0, 0.0, 0.0, 0.0]),
        debris: vec![],
    };
    let (obs, _) = env.reset_scenario(1, &sc).expect("scenario");
    assert!(obs.frame.beacon.fresh);
    for k in 1..=60u32 {
        let s = env.step(&ActuatorCommand::ZERO, false).expect("step");
        let b = s.obs.frame.beacon;
        assert_eq!(b.fresh, k % 20 == 0, "step {k}");
        let sigma = 0.1 + 0.01 * 60.0;
        assert!((b.range_m - s.info.distance_to_goal_m).abs() < 5.0 * sigma);
        assert!(b.azimuth_rad.abs() < 5.0 * 0.5f32.to_radians());
        assert!(b.elevation_rad.abs() < 5.0 * 0.5f32.to_radians());
    }
}

#[test]
fn sim_014_specular_glint_brightens_the_highlight() {
    let c = [10.0, 0.0, 0.0];
    let mut shiny = spec(DebrisShape::Ball(2.0), c, 0.5);
    shiny.specular = 1.0;
    let (plant, views) = plant_with(&[shiny]);
    let cfg = SensorConfig::train().camera;
    let mut cam = Camera::new(&cfg, SimRng::new(1, Stream::Camera));
    let pose = plant.vehicle_pose();
    let brightest = |cam: &mut Camera, glint: bool| {
        let light = Lighting {
            sun_dir_inertial: [-1.0, 0.0, 0.0],
            sun_intensity: 1.0,
            glint,
        };
        let img = cam.render(
            0,
            &pose,
            &views,
            plant.debris(),
            &light,
            &CameraNoise::default(),
        );
        img.pixels.iter().map(|p| p[0]).fold(0.0f32, f32::max)
    };
    let matte = brightest(&mut cam, false);
    let glint = brightest(&mut cam, true);
    assert!(
        (matte - 0.5 * (AMBIENT + 1.0)).abs() < 2e-3,
        "matte peak {matte}"
    );
    assert!(glint > 0.99, "glint peak {glint}");
}
