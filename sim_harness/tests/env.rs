//! Dynamics, debris, faults, randomization, reward and the environment API
//! (SIM-001..SIM-007, SIM-020..SIM-021, SIM-030..SIM-035, SIM-040, SIM-050, SIM-060).

use std::cell::RefCell;

use aeronav_sim::config::{EnvConfig, FaultConfig, VehicleConfig, WorldConfig};
use aeronav_sim::debris::{self, distance_to_segment, DebrisShape, DebrisSpec};
use aeronav_sim::faults::{self, FaultEffect, FaultKind, BLACKOUT_CHANNELS};
use aeronav_sim::plant::Plant;
use aeronav_sim::randomization::{Curriculum, DomainRandomization};
use aeronav_sim::rng::{SimRng, Stream};
use aeronav_sim::sensors::lidar::Lidar;
use aeronav_sim::{Env, Observation, Scenario, SimError, Step, VecEnv};
use fsw::icd::{ActuatorCommand, Channel, ImuSample};
use rapier3d::math::Pose;

/// A quiet, analytic plant: no perturbation, no randomization, no faults, no debris.
fn quiet_cfg() -> EnvConfig {
    let mut cfg = EnvConfig::train();
    cfg.world.perturbation_mps2 = 0.0;
    cfg.world.debris_count = (0, 0);
    cfg.randomization = DomainRandomization::nominal();
    cfg.faults = FaultConfig::none();
    cfg
}

fn ball(r: f32, position: [f32; 3], linvel: [f32; 3]) -> DebrisSpec {
    DebrisSpec {
        shape: DebrisShape::Ball(r),
        position,
        rotation: [0.0; 3],
        linvel,
        angvel: [0.0; 3],
        density: 500.0,
        albedo: [0.5; 3],
        specular: 0.0,
        near_segment: true,
    }
}

fn scenario(start: [f32; 3], goal: [f32; 3], debris: Vec<DebrisSpec>) -> Scenario {
    Scenario {
        start_m: start,
        goal_m: goal,
        att_q_bi: Some([1.0, 0.0, 0.0, 0.0]),
        debris,
    }
}

fn cmd(a: [f32; 6]) -> ActuatorCommand {
    ActuatorCommand::from_array(a)
}

fn norm(v: [f32; 3]) -> f32 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[test]
fn sim_001_free_flyer_with_zero_command_keeps_momentum() {
    let mut cfg = quiet_cfg();
    // Asymmetric inertia (the ±10% randomization) so the attitude motion is non-trivial.
    cfg.vehicle.inertia_kgm2 = [7.3, 8.0, 8.7];
    let mut env = Env::new(cfg.clone()).expect("config");
    env.reset_scenario(1, &scenario([0.0; 3], [80.0, 0.0, 0.0], vec![]))
        .expect("scenario");
    let v0 = [0.3, -0.1, 0.2];
    env.plant_mut()
        .expect("reset")
        .set_vehicle_velocity(v0, [0.2, -0.1, 0.15]);
    let (p0, l0) = env
        .plant()
        .expect("reset")
        .vehicle_momentum(cfg.vehicle.inertia_kgm2);
    let x0 = env.plant().expect("reset").vehicle_state().position_m;
    let steps = 400;
    for _ in 0..steps {
        env.step(&ActuatorCommand::ZERO, false).expect("step");
    }
    let plant = env.plant().expect("reset");
    let (p1, l1) = plant.vehicle_momentum(cfg.vehicle.inertia_kgm2);
    assert!(
        norm(sub(p1, p0)) <= 1e-5 * norm(p0),
        "linear momentum {p0:?} -> {p1:?}"
    );
    assert!(
        norm(sub(l1, l0)) <= 1e-3 * norm(l0),
        "angular momentum {l0:?} -> {l1:?}"
    );
    let t = steps as f32 * cfg.dt_s;
    let x1 = plant.vehicle_state().position_m;
    for k in 0..3 {
        assert!(
            (x1[k] - (x0[k] + v0[k] * t)).abs() < 1e-3,
            "axis {k}: {x1:?}"
        );
    }
    // The body rates do change (the motion is a genuine torque-free precession).
    let w = plant.vehicle_state().omega_body_radps;
    assert!((w[0] - 0.2).abs() + (w[1] + 0.1).abs() > 1e-3, "{w:?}");
}

#[test]
fn sim_002_body_frame_force_and_torque_scaled_and_saturated() {
    let cfg = quiet_cfg();
    let mut env = Env::new(cfg.clone()).expect("config");
    // Body +x along inertial +y (90 deg about z): [w, x, y, z].
    let h = std::f32::consts::FRAC_1_SQRT_2;
    let mut sc = scenario([0.0; 3], [0.0, 80.0, 0.0], vec![]);
    sc.att_q_bi = Some([h, 0.0, 0.0, h]);
    let (obs, _) = env.reset_scenario(1, &sc).expect("scenario");
    // ICD conventions: q_ib rotates I → B, so inertial +y reads as body +x; the goal (on +y)
    // is dead ahead for the beacon.
    let q = env.plant().expect("reset").vehicle_state().att_q_ib;
    let q_ib = rapier3d::math::Rotation::from_xyzw(q[1], q[2], q[3], q[0]);
    let y_in_b = q_ib * rapier3d::math::Vector::Y;
    assert!((y_in_b.x - 1.0).abs() < 1e-6, "{y_in_b:?}");
    assert!(obs.frame.beacon.azimuth_rad.abs() < 5.0 * 0.5f32.to_radians());
    let n = 40;
    for _ in 0..n {
        let s = env
            .step(&cmd([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]), false)
            .expect("step");
        assert!(!s.info.action_clipped);
        // The accelerometer reads the thrust along body +x (noise σ 1e-3).
        let acc = s.obs.frame.imu.accel_mps2;
        assert!(
            (acc[0] - 0.1).abs() < 5e-3 && acc[1].abs() < 5e-3,
            "{acc:?}"
        );
    }
    let st = env.plant().expect("reset").vehicle_state();
    let t = n as f32 * cfg.dt_s;
    let a = 0.5 * fsw::icd::MAX_FORCE_N / cfg.vehicle.mass_kg;
    assert!(
        (st.velocity_mps[1] - a * t).abs() < 1e-5,
        "{:?}",
        st.velocity_mps
    );
    assert!(st.velocity_mps[0].abs() < 1e-5 && st.velocity_mps[2].abs() < 1e-5);
    assert!((st.position_m[1] - 0.5 * a * t * t).abs() < a * cfg.dt_s * t);

    // Saturation: a command of 3 is flown as 1 and reported clipped.
    env.reset_scenario(1, &sc).expect("scenario");
    let s = env
        .step(&cmd([3.0, 0.0, 0.0, 0.0, 0.0, 0.0]), false)
        .expect("step");
    assert!(s.info.action_clipped);
    let v = s.info.truth.velocity_mps[1];
    let a_max = fsw::icd::MAX_FORCE_N / cfg.vehicle.mass_kg;
    assert!((v - a_max * cfg.dt_s).abs() < 1e-6, "{v}");
    assert!((s.info.reward_terms.energy - 1.0).abs() < 1e-6);

    // Torque about body z on a principal axis: ω_z = τ/I · t.
    env.reset_scenario(1, &sc).expect("scenario");
    for _ in 0..n {
        env.step(&cmd([0.0, 0.0, 0.0, 0.0, 0.0, 0.5]), false)
            .expect("step");
    }
    let w = env.plant().expect("reset").vehicle_state().omega_body_radps;
    let alpha = 0.5 * fsw::icd::MAX_TORQUE_NM / cfg.vehicle.inertia_kgm2[2];
    assert!((w[2] - alpha * t).abs() < 1e-5, "{w:?}");
    assert!(w[0].abs() < 1e-6 && w[1].abs() < 1e-6);
}

#[test]
fn sim_003_stochastic_perturbation_is_bounded() {
    let world = WorldConfig::default();
    let mut plant = Plant::new(
        &VehicleConfig::default(),
        [8.0; 3],
        &world,
        0.05,
        Pose::IDENTITY,
        &[],
        SimRng::new(3, Stream::Perturbation),
    );
    let bound = world.perturbation_mps2;
    let mut max_abs = 0.0f32;
    let mut mean = [0.0f64; 3];
    let n = 2000;
    for _ in 0..n {
        let s = plant.step([0.0; 3], [0.0; 3]).expect("step");
        assert!(!s.collided);
        for (k, (a, m)) in s.accel_inertial.iter().zip(mean.iter_mut()).enumerate() {
            assert!(a.abs() <= bound * 1.001 + 1e-7, "axis {k}: {a}");
            max_abs = max_abs.max(a.abs());
            *m += *a as f64 / n as f64;
        }
    }
    assert!(
        max_abs > 0.9 * bound,
        "perturbation never approaches its bound: {max_abs}"
    );
    for m in mean {
        assert!(m.abs() < 0.1 * bound as f64, "biased perturbation {m}");
    }
}

#[test]
fn sim_004_debris_field_follows_spec() {
    let cfg = WorldConfig::default();
    let (start, goal) = ([-50.0, 0.0, 10.0], [50.0, 5.0, -10.0]);
    let (mut min_n, mut max_n) = (usize::MAX, 0);
    let mut kinds = [0usize; 3];
    for seed in 0..200 {
        let field = debris::generate(&cfg, start, goal, &mut SimRng::new(seed, Stream::Debris));
        let n = field.len();
        assert!((15..=80).contains(&n), "seed {seed}: {n} fragments");
        min_n = min_n.min(n);
        max_n = max_n.max(n);
        let near = field.iter().filter(|d| d.near_segment).count();
        assert!(
            near.abs_diff(n / 2) <= 1,
            "seed {seed}: {near} of {n} near the segment"
        );
        for d in &field {
            let r = d.shape.bounding_radius();
            assert!((0.5 * 0.5 * 0.5..=2.5 + 1e-4).contains(&r), "radius {r}");
            if d.near_segment {
                assert!(distance_to_segment(d.position, start, goal) <= 15.0 + 1e-3);
            }
            assert!(d.position.iter().all(|c| c.abs() <= 115.0));
            assert!(norm(d.linvel) <= 0.2 + 1e-6);
            assert!(norm(d.angvel) <= 10f32.to_radians() + 1e-6);
            assert!(norm(sub(d.position, start)) > r + cfg.start_clearance_m);
            assert!(norm(sub(d.position, goal)) > r + cfg.goal_clearance_m);
            assert!((100.0..=2700.0).contains(&d.density));
            assert!(d.albedo.iter().all(|a| (0.0..=1.0).contains(a)));
            kinds[match d.shape {
                DebrisShape::Ball(_) => 0,
                DebrisShape::Cuboid(_) => 1,
                DebrisShape::Hull(_) => 2,
            }] += 1;
        }
    }
    assert!(min_n < 25 && max_n > 70, "counts span {min_n}..{max_n}");
    assert!(kinds.iter().all(|&k| k > 500), "shape mix {kinds:?}");
}

#[test]
fn sim_004_debris_keeps_drifting_and_does_not_sleep() {
    let mut env = Env::new(quiet_cfg()).expect("config");
    let v = [0.15, -0.05, 0.1];
    let p0 = [30.0, 40.0, 0.0];
    env.reset_scenario(
        1,
        &scenario([0.0; 3], [90.0, 0.0, 0.0], vec![ball(1.0, p0, v)]),
    )
    .expect("scenario");
    let steps = 1200; // 60 s: far past rapier's sleep threshold
    for _ in 0..steps {
        env.step(&ActuatorCommand::ZERO, false).expect("step");
    }
    let mut views = Vec::new();
    env.plant().expect("reset").debris_views(&mut views);
    let p = views[0].pose.translation;
    let t = steps as f32 * 0.05;
    for (k, c) in [p.x, p.y, p.z].iter().enumerate() {
        assert!((c - (p0[k] + v[k] * t)).abs() < 1e-2, "axis {k}: {c}");
    }
}

#[test]
fn sim_005_start_at_rest_goal_at_90_to_110_m_inside_workspace() {
    let mut env = Env::new(EnvConfig::train()).expect("config");
    for seed in 0..40 {
        let (obs, info) = env.reset(seed);
        let d = norm(sub(info.goal_m, info.start_m));
        assert!((90.0..=110.0).contains(&d), "seed {seed}: {d}");
        assert!(info
            .start_m
            .iter()
            .chain(&info.goal_m)
            .all(|c| c.abs() <= 95.0));
        let st = env.plant().expect("reset").vehicle_state();
        assert_eq!(st.velocity_mps, [0.0; 3]);
        assert_eq!(st.omega_body_radps, [0.0; 3]);
        assert_eq!(st.position_m, info.start_m);
        assert_eq!(obs.frame.seq, 0);
        assert!(obs.lidar_fresh && obs.frame.beacon.fresh);
        assert!((15..=80).contains(&info.debris));
    }
}

#[test]
fn sim_006_collision_from_contact_events_ends_the_episode() {
    let mut env = Env::new(quiet_cfg()).expect("config");
    env.reset_scenario(
        1,
        &scenario(
            [0.0; 3],
            [50.0, 0.0, 0.0],
            vec![ball(1.0, [10.0, 0.0, 0.0], [0.0; 3])],
        ),
    )
    .expect("scenario");
    env.plant_mut()
        .expect("reset")
        .set_vehicle_velocity([2.0, 0.0, 0.0], [0.0; 3]);
    let mut last = None;
    for _ in 0..200 {
        let s = env.step(&ActuatorCommand::ZERO, false).expect("step");
        if s.terminated {
            last = Some(s);
            break;
        }
    }
    let s = last.expect("the vehicle must hit the fragment");
    assert!(s.info.collided && !s.info.success && !s.truncated);
    // Contact when the box face (0.5 m) meets the ball (1 m): 8.5 m at 2 m/s.
    assert!(
        (s.info.time_s - 4.25).abs() <= 0.15,
        "contact at {} s",
        s.info.time_s
    );
    assert!(s.info.reward_terms.c_obs > 0.0);
    assert_eq!(
        env.step(&ActuatorCommand::ZERO, false).unwrap_err(),
        SimError::EpisodeOver
    );
}

#[test]
fn sim_007_success_workspace_exit_and_truncation() {
    let mut cfg = quiet_cfg();
    let mut env = Env::new(cfg.clone()).expect("config");
    env.reset_scenario(1, &scenario([0.0; 3], [3.0, 0.0, 0.0], vec![]))
        .expect("scenario");
    env.plant_mut()
        .expect("reset")
        .set_vehicle_velocity([1.0, 0.0, 0.0], [0.0; 3]);
    let s = (0..100)
        .map(|_| env.step(&ActuatorCommand::ZERO, false).expect("step"))
        .find(|s| s.terminated)
        .expect("reaches the goal");
    assert!(s.info.success && s.info.distance_to_goal_m <= 0.5);
    assert!((s.info.time_s - 2.5).abs() < 0.051);

    env.reset_scenario(1, &scenario([95.0, 0.0, 0.0], [0.0; 3], vec![]))
        .expect("scenario");
    env.plant_mut()
        .expect("reset")
        .set_vehicle_velocity([2.0, 0.0, 0.0], [0.0; 3]);
    let s = (0..100)
        .map(|_| env.step(&ActuatorCommand::ZERO, false).expect("step"))
        .find(|s| s.terminated)
        .expect("leaves the workspace");
    assert!(s.info.out_of_workspace && !s.info.success && !s.truncated);

    cfg.max_steps = 30;
    let mut env = Env::new(cfg).expect("config");
    env.reset(5);
    for k in 1..=30 {
        let s = env.step(&ActuatorCommand::ZERO, false).expect("step");
        assert_eq!(s.truncated, k == 30);
        assert!(!s.terminated);
    }
    assert_eq!(
        env.step(&ActuatorCommand::ZERO, false).unwrap_err(),
        SimError::EpisodeOver
    );
}

/// FNV-1a over the bits of everything an observer sees in one step.
fn digest(obs: &Observation, extra: &[f32]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |x: u64| {
        h ^= x;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    };
    let f = &obs.frame;
    eat(f.stamp_us);
    eat(f.seq as u64);
    for v in f
        .imu
        .gyro_radps
        .iter()
        .chain(&f.imu.accel_mps2)
        .chain(&f.imu.mag_ref_body)
    {
        eat(v.to_bits() as u64);
    }
    for v in [
        f.beacon.range_m,
        f.beacon.azimuth_rad,
        f.beacon.elevation_rad,
        f.radiation.dose_rate_ugy_s,
    ] {
        eat(v.to_bits() as u64);
    }
    eat(f.lidar_returns as u64);
    eat(f.camera_valid as u64 | (f.imu.valid as u64) << 1 | (f.beacon.fresh as u64) << 2);
    if obs.lidar_fresh {
        for p in &obs.lidar.points {
            for c in p {
                eat(c.to_bits() as u64);
            }
        }
        for c in obs.lidar.grid.as_slice() {
            eat(*c as u64);
        }
    }
    if obs.camera_fresh {
        for p in &obs.camera.pixels {
            for c in p {
                eat(c.to_bits() as u64);
            }
        }
    }
    for v in extra {
        eat(v.to_bits() as u64);
    }
    h
}

fn step_digest(s: &Step) -> u64 {
    let t = &s.info.truth;
    let mut extra = vec![s.reward];
    extra.extend(t.position_m);
    extra.extend(t.velocity_mps);
    extra.extend(t.att_q_ib);
    extra.extend(t.omega_body_radps);
    digest(&s.obs, &extra)
}

fn random_action(rng: &mut SimRng) -> ActuatorCommand {
    let mut a = [0.0f32; 6];
    for x in a.iter_mut() {
        *x = rng.uniform(-1.0, 1.0) as f32;
    }
    // Mostly forward so the episode travels through the field.
    a[0] = 0.5 + 0.5 * a[0];
    ActuatorCommand::from_array(a)
}

fn run_episode(env: &mut Env, seed: u64) -> Vec<u64> {
    let (obs, _) = env.reset(seed);
    let mut out = vec![digest(&obs, &[])];
    let mut rng = SimRng::new(seed, Stream::Episode);
    loop {
        let s = env.step(&random_action(&mut rng), false).expect("step");
        out.push(step_digest(&s));
        if s.terminated || s.truncated {
            return out;
        }
    }
}

#[test]
fn sim_020_same_seed_gives_bit_identical_episode() {
    let cfg = EnvConfig::train();
    let mut a = Env::new(cfg.clone()).expect("config");
    let mut b = Env::new(cfg).expect("config");
    let ra = run_episode(&mut a, 42);
    let rb = run_episode(&mut b, 42);
    assert!(ra.len() > 200, "episode of {} steps", ra.len());
    assert_eq!(ra, rb);
    // A reused environment carries nothing over from its previous episode.
    let _ = run_episode(&mut b, 7);
    assert_eq!(run_episode(&mut b, 42), ra);
    // And the seed matters.
    assert_ne!(run_episode(&mut a, 43)[..50], ra[..50]);
}

#[test]
fn sim_020_paper_sensors_are_deterministic_too() {
    let mut cfg = EnvConfig::paper();
    cfg.max_steps = 120;
    let mut a = Env::new(cfg.clone()).expect("config");
    let mut b = Env::new(cfg).expect("config");
    let ra = run_episode(&mut a, 5);
    assert_eq!(ra, run_episode(&mut b, 5));
    assert!(ra.len() > 60);
}

#[test]
fn sim_021_vector_env_equals_sequential_stepping() {
    let mut cfg = EnvConfig::train();
    cfg.world.debris_count = (30, 60);
    let seeds = [11u64, 12, 13];
    let mut venv = VecEnv::new(&cfg, seeds.len()).expect("config");
    let mut seq: Vec<Env> = (0..seeds.len())
        .map(|_| Env::new(cfg.clone()).expect("config"))
        .collect();
    let vr = venv.reset(&seeds).expect("batch");
    for (i, e) in seq.iter_mut().enumerate() {
        assert_eq!(vr[i], e.reset(seeds[i]));
    }
    let mut rngs: Vec<SimRng> = seeds
        .iter()
        .map(|&s| SimRng::new(s, Stream::Episode))
        .collect();
    for k in 0..150 {
        let acts: Vec<ActuatorCommand> = rngs.iter_mut().map(random_action).collect();
        let switch: Vec<bool> = (0..seeds.len()).map(|i| (k + i) % 37 == 0).collect();
        let got = venv.step(&acts, &switch).expect("batch");
        for (i, e) in seq.iter_mut().enumerate() {
            assert_eq!(got[i], e.step(&acts[i], switch[i]), "env {i} step {k}");
        }
    }
    assert_eq!(
        venv.step(&[ActuatorCommand::ZERO], &[false]).unwrap_err(),
        SimError::BatchSize {
            expected: 3,
            got: 1
        }
    );
}

fn fault_cfg(kind: FaultKind) -> EnvConfig {
    let mut cfg = EnvConfig::train();
    cfg.faults.kinds = vec![kind];
    cfg.faults.onset_s = (1.0, 2.0);
    cfg.faults.step_blackout_p = 0.0;
    cfg
}

#[test]
fn sim_030_blackout_frames_are_zero() {
    let cfg = fault_cfg(FaultKind::Blackout);
    let mut env = Env::new(cfg).expect("config");
    for ch in BLACKOUT_CHANNELS {
        let (seed, info) = (0..200u64)
            .map(|s| (s, env.reset(s).1))
            .find(|(_, i)| i.faults[0].channels() == vec![ch])
            .expect("a seed with this blackout");
        env.reset(seed);
        let ev = &info.faults[0];
        let clear = ev.clear_s().expect("a blackout clears");
        let (mut inside, mut after) = (0, 0);
        loop {
            let s = env.step(&ActuatorCommand::ZERO, false).expect("step");
            let t = s.info.time_s;
            let o = &s.obs;
            if t >= ev.onset_s + 0.15 && t < clear {
                inside += 1;
                assert!(s.info.faulted[ch.index()]);
                match ch {
                    Channel::Lidar => {
                        assert!(!o.lidar.valid && o.lidar.points.is_empty());
                        assert_eq!(o.lidar.grid.total(), 0);
                        assert_eq!(o.frame.lidar_returns, 0);
                    }
                    Channel::Rgbd => {
                        assert!(!o.camera.valid && !o.frame.camera_valid);
                        assert!(o.camera.pixels.iter().all(|p| *p == [0.0; 4]));
                    }
                    _ => assert_eq!(o.frame.imu, ImuSample::default()),
                }
            }
            if t > clear + 0.15 {
                after += 1;
                assert!(o.lidar.valid && o.camera.valid && o.frame.imu.valid);
                assert!(!s.info.faulted[ch.index()]);
                break;
            }
        }
        assert!(inside >= 30, "{inside} steps inside the blackout");
        assert!(after > 0);
    }
}

#[test]
fn sim_031_gyro_bias_jump_within_0_1_to_0_5_dps_and_persists() {
    let fc = FaultConfig::evaluation();
    let mut rng = SimRng::new(1, Stream::FaultSchedule);
    let (mut lo, mut hi) = (f32::MAX, 0.0f32);
    for _ in 0..500 {
        let e = faults::sample_event_of(FaultKind::Bias, &fc, &mut rng);
        assert_eq!(e.channels(), vec![Channel::Imu]);
        assert_eq!(e.clear_s(), None, "a bias jump persists");
        let FaultEffect::GyroBias(b) = e.components[0].effect else {
            panic!("bias event without a bias effect");
        };
        let m = norm(b).to_degrees();
        assert!((0.1 - 1e-5..=0.5 + 1e-5).contains(&m), "{m} deg/s");
        lo = lo.min(m);
        hi = hi.max(m);
    }
    assert!(lo < 0.12 && hi > 0.48, "magnitudes span {lo}..{hi}");

    let mut cfg = fault_cfg(FaultKind::Bias);
    cfg.randomization = DomainRandomization::nominal();
    let mut env = Env::new(cfg).expect("config");
    let (_, info) = env.reset(3);
    let ev = &info.faults[0];
    let FaultEffect::GyroBias(jump) = ev.components[0].effect else {
        panic!("bias event without a bias effect");
    };
    assert_eq!(env.gyro_bias(), Some([0.0; 3]));
    let mut imu_faulted_after = 0;
    for _ in 0..100 {
        let s = env.step(&ActuatorCommand::ZERO, false).expect("step");
        let b = env.gyro_bias().expect("reset");
        if s.info.time_s < ev.onset_s {
            assert_eq!(b, [0.0; 3]);
        } else {
            assert_eq!(b, jump);
            assert!(s.info.faulted[Channel::Imu.index()]);
            imu_faulted_after += 1;
        }
    }
    assert!(imu_faulted_after > 50);
}

#[test]
fn sim_032_lidar_noise_sigma_in_0_2_to_0_8_and_applied() {
    let fc = FaultConfig::evaluation();
    let mut rng = SimRng::new(2, Stream::FaultSchedule);
    for _ in 0..500 {
        let e = faults::sample_event_of(FaultKind::Noise, &fc, &mut rng);
        assert_eq!(e.channels(), vec![Channel::Lidar]);
        let FaultEffect::Noise(s) = e.components[0].effect else {
            panic!("noise event without a noise effect");
        };
        assert!((0.2..=0.8).contains(&s), "sigma {s}");
        let dur = e.clear_s().expect("noise clears") - e.onset_s;
        assert!((2.0..=6.0).contains(&dur), "duration {dur}");
    }

    // In the env: LiDAR range errors during the fault have the drawn σ.
    let mut cfg = fault_cfg(FaultKind::Noise);
    cfg.world.perturbation_mps2 = 0.0;
    cfg.randomization = DomainRandomization::nominal();
    let mut env = Env::new(cfg.clone()).expect("config");
    env.set_noise_scale(0.0).expect("scale");
    let sc = scenario(
        [0.0; 3],
        [90.0, 0.0, 0.0],
        vec![ball(3.0, [20.0, 0.0, 0.0], [0.0; 3])],
    );
    let (_, info) = env.reset_scenario(4, &sc).expect("scenario");
    let ev = &info.faults[0];
    let FaultEffect::Noise(sigma) = ev.components[0].effect else {
        panic!("noise event without a noise effect");
    };
    let plant = env.plant().expect("reset");
    let mut views = Vec::new();
    plant.debris_views(&mut views);
    let mut lidar = Lidar::new(&cfg.sensors.lidar, SimRng::new(0, Stream::Lidar));
    let truth = lidar.true_ranges(&plant.vehicle_pose(), &views, plant.debris());
    let cols = lidar.columns();
    let (mut errs, mut before) = (Vec::new(), Vec::new());
    for _ in 0..200 {
        let s = env.step(&ActuatorCommand::ZERO, false).expect("step");
        if !s.obs.lidar_fresh {
            continue;
        }
        let t = s.info.time_s;
        let during = t >= ev.onset_s && t < ev.clear_s().expect("clears");
        for p in &s.obs.lidar.points {
            let r = norm(*p);
            let ch = (((p[2] / r).asin().to_degrees() + 15.0) / 2.0).round() as usize;
            let az = p[1].atan2(p[0]).rem_euclid(std::f32::consts::TAU);
            let col = (az / (std::f32::consts::TAU / cols as f32)).round() as usize % cols;
            let e = r - truth[ch * cols + col];
            if during {
                errs.push(e as f64);
            } else if t < ev.onset_s {
                before.push(e as f64);
            }
        }
    }
    assert!(
        before.iter().all(|e| e.abs() < 1e-3),
        "noise before the fault"
    );
    assert!(errs.len() > 300, "{} noisy returns", errs.len());
    let n = errs.len() as f64;
    let mean = errs.iter().sum::<f64>() / n;
    let std = (errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
    // Ranges clipped at 0 or beyond 100 m are dropped, which cannot happen at 17 m.
    assert!(
        (std / sigma as f64 - 1.0).abs() < 0.12,
        "std {std} vs sigma {sigma}"
    );
}

#[test]
fn sim_033_one_event_onset_in_10_to_90_s_reproducible_and_recorded() {
    let fc = FaultConfig::evaluation();
    let mut counts = [0usize; 4];
    let mut rng = SimRng::new(9, Stream::FaultSchedule);
    let n = 2000;
    for _ in 0..n {
        let sch = faults::schedule(&fc, &mut rng);
        assert_eq!(sch.len(), 1);
        let e = &sch[0];
        assert!((10.0..=90.0).contains(&e.onset_s), "onset {}", e.onset_s);
        for c in &e.components {
            if let Some(cl) = c.clear_s {
                assert!((2.0..=6.0).contains(&(cl - e.onset_s)));
            }
        }
        counts[FaultKind::ALL
            .iter()
            .position(|k| *k == e.kind)
            .expect("kind in F")] += 1;
    }
    for c in counts {
        let f = c as f64 / n as f64;
        assert!((0.2..=0.3).contains(&f), "kind frequencies {counts:?}");
    }
    assert!(faults::schedule(&FaultConfig::none(), &mut rng).is_empty());

    let cfg = EnvConfig::paper();
    let mut a = Env::new(cfg.clone()).expect("config");
    let mut b = Env::new(cfg.clone()).expect("config");
    for seed in 0..5 {
        let ia = a.reset(seed).1;
        assert_eq!(ia.faults, b.reset(seed).1.faults);
        assert_eq!(
            ia.faults,
            faults::schedule(&cfg.faults, &mut SimRng::new(seed, Stream::FaultSchedule))
        );
        assert_ne!(ia.faults, a.reset(seed + 100).1.faults);
    }
}

#[test]
fn sim_034_multi_hits_two_or_three_channels() {
    let fc = FaultConfig::evaluation();
    let mut rng = SimRng::new(4, Stream::FaultSchedule);
    let mut sizes = [0usize; 4];
    for _ in 0..500 {
        let e = faults::sample_event_of(FaultKind::Multi, &fc, &mut rng);
        let mut ch = e.channels();
        ch.dedup();
        assert_eq!(ch.len(), e.components.len(), "channels repeat");
        assert!((2..=3).contains(&ch.len()), "{} channels", ch.len());
        sizes[ch.len()] += 1;
        for c in &e.components {
            let ok = matches!(
                (c.channel, c.effect),
                (
                    Channel::Lidar | Channel::Rgbd,
                    FaultEffect::Blackout | FaultEffect::Noise(_)
                ) | (
                    Channel::Imu,
                    FaultEffect::Blackout | FaultEffect::GyroBias(_)
                ) | (Channel::Radiation, FaultEffect::RadiationSpike(_))
            );
            assert!(ok, "{c:?}");
        }
    }
    assert!(sizes[2] > 150 && sizes[3] > 150, "{sizes:?}");
}

#[test]
fn sim_034_multi_radiation_spike_reaches_the_frames() {
    let mut cfg = fault_cfg(FaultKind::Multi);
    cfg.randomization.radiation_spike_rate_hz = 0.0; // only the fault spikes
    let mut env = Env::new(cfg).expect("config");
    let (seed, info) = (0..200u64)
        .map(|s| (s, env.reset(s).1))
        .find(|(_, i)| i.faults[0].channels().contains(&Channel::Radiation))
        .expect("a multi event with a radiation spike");
    env.reset(seed);
    let ev = &info.faults[0];
    let clear = ev
        .components
        .iter()
        .find(|c| c.channel == Channel::Radiation)
        .and_then(|c| c.clear_s)
        .expect("a radiation spike clears");
    let bg = info.params.radiation_background_ugy_s;
    let (mut spiking, mut quiet) = (0, 0);
    for _ in 0..200 {
        let s = env.step(&ActuatorCommand::ZERO, false).expect("step");
        let t = s.info.time_s;
        let dose = s.obs.frame.radiation.dose_rate_ugy_s;
        if t >= ev.onset_s && t < clear {
            assert!(s.info.radiation_spike && s.info.faulted[Channel::Radiation.index()]);
            assert!(dose > 10.0 * bg, "dose {dose} vs background {bg}");
            spiking += 1;
        } else {
            assert!(!s.info.radiation_spike);
            assert!(dose < 2.0 * bg, "dose {dose} vs background {bg}");
            quiet += 1;
        }
    }
    assert!(
        spiking >= 30 && quiet >= 10,
        "{spiking} spiking, {quiet} quiet steps"
    );
}

#[test]
fn sim_035_per_step_blackout_p_0_05_and_switchable() {
    let mut cfg = EnvConfig::train();
    cfg.faults.scheduled = false;
    cfg.world.debris_count = (15, 15);
    let mut env = Env::new(cfg.clone()).expect("config");
    env.reset(8);
    let n = 2000;
    let mut k = 0;
    for _ in 0..n {
        let s = match env.step(&ActuatorCommand::ZERO, false) {
            Ok(s) => s,
            Err(_) => {
                env.reset(9);
                continue;
            }
        };
        if let Some(ch) = s.info.step_blackout {
            k += 1;
            assert!(BLACKOUT_CHANNELS.contains(&ch));
            match ch {
                Channel::Lidar => assert!(!s.obs.lidar.valid && s.obs.frame.lidar_returns == 0),
                Channel::Rgbd => assert!(!s.obs.frame.camera_valid),
                _ => assert!(!s.obs.frame.imu.valid),
            }
        }
        if s.truncated {
            env.reset(10);
        }
    }
    let f = k as f64 / n as f64;
    assert!((0.035..=0.065).contains(&f), "blackout frequency {f}");
    cfg.faults.step_blackout_p = 0.0;
    let mut env = Env::new(cfg).expect("config");
    env.reset(8);
    for _ in 0..500 {
        let s = env.step(&ActuatorCommand::ZERO, false).expect("step");
        assert!(s.info.step_blackout.is_none() && s.obs.frame.imu.valid);
    }
}

#[test]
fn sim_040_domain_randomization_and_curriculum_api() {
    let c = Curriculum::default();
    assert_eq!(c.noise_scale(0), 0.2);
    assert!((c.noise_scale(250_000) - 0.6).abs() < 1e-6);
    assert_eq!(c.noise_scale(500_000), 1.0);
    assert_eq!(c.noise_scale(2_000_000), 1.0);
    assert!(c.noise_scale(100_000) < c.noise_scale(100_001) + 1e-9);

    let dr = DomainRandomization::default();
    let (mut lo, mut hi) = (f32::MAX, 0.0f32);
    for seed in 0..300 {
        let p = dr.sample([8.0; 3], 1.0, &mut SimRng::new(seed, Stream::Episode));
        for i in p.inertia_kgm2 {
            assert!((7.2..=8.8).contains(&i), "inertia {i}");
            lo = lo.min(i);
            hi = hi.max(i);
        }
        assert!((0.0..=1.0).contains(&p.sun_intensity));
        assert!((norm(p.sun_dir_inertial) - 1.0).abs() < 1e-5);
        assert!((0.02..=0.2).contains(&p.radiation_background_ugy_s));
    }
    assert!(lo < 7.3 && hi > 8.7, "inertia spans {lo}..{hi}");
    let nominal =
        DomainRandomization::nominal().sample([8.0; 3], 1.0, &mut SimRng::new(1, Stream::Episode));
    assert_eq!(nominal.inertia_kgm2, [8.0; 3]);

    let mut env = Env::new(EnvConfig::train()).expect("config");
    env.set_training_timesteps(0);
    let p = env.reset(1).1.params;
    assert_eq!(p.noise_scale, 0.2);
    assert!((p.lidar_range_noise_max_m - 0.2 * 0.15).abs() < 1e-7);
    assert!((p.gyro_noise_sigma_radps - (0.2f32 * 0.03).to_radians()).abs() < 1e-9);
    env.set_training_timesteps(10_000_000);
    assert_eq!(env.reset(1).1.params.lidar_range_noise_max_m, 0.15);
    assert_eq!(
        env.set_noise_scale(1.5),
        Err(SimError::InvalidConfig("noise_scale"))
    );
    assert_eq!(
        env.set_noise_scale(f32::NAN),
        Err(SimError::InvalidConfig("noise_scale"))
    );
}

#[test]
fn sim_050_reward_decomposition_matches_hand_computation() {
    let cfg = quiet_cfg();
    let mut env = Env::new(cfg.clone()).expect("config");
    let (c, r) = ([12.0f32, 3.0, 0.0], 1.0f32);
    let goal = [30.0, 0.0, 0.0];
    env.reset_scenario(1, &scenario([0.0; 3], goal, vec![ball(r, c, [0.0; 3])]))
        .expect("scenario");
    let a = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let mut prev = [0.0f32; 3];
    let (mut saw_obs, mut saw_fault) = (false, false);
    for k in 1..=200u32 {
        let switch = k == 5 || k == 120;
        let s = env.step(&cmd(a), switch).expect("step");
        let p = s.info.truth.position_m;
        // Vehicle box (half 0.5, axis-aligned: no torque) to sphere: clamp, then subtract r.
        let dx = ((c[0] - p[0]).abs() - 0.5).max(0.0);
        let dy = ((c[1] - p[1]).abs() - 0.5).max(0.0);
        let dz = ((c[2] - p[2]).abs() - 0.5).max(0.0);
        let clearance = (dx * dx + dy * dy + dz * dz).sqrt() - r;
        let c_obs = if clearance < 5.0 {
            1.0 / clearance.max(0.05) - 1.0 / 5.0
        } else {
            0.0
        };
        let delta = norm(sub(goal, prev)) - norm(sub(goal, p));
        let energy = 1.0;
        let fault = if switch { 1.0 } else { 0.0 };
        let hand = 10.0 * delta - 5.0 * c_obs - 0.1 * energy - 2.0 * fault;
        let t = &s.info.reward_terms;
        assert!(
            (s.info.clearance_m - clearance.min(6.0)).abs() < 1e-3,
            "step {k}"
        );
        assert!((t.delta_d_goal - delta).abs() < 1e-5, "step {k}");
        assert!(
            (t.c_obs - c_obs).abs() < 1e-3,
            "step {k}: {} vs {c_obs}",
            t.c_obs
        );
        assert_eq!(t.energy, energy);
        assert_eq!(t.fault_switch, fault);
        assert!(
            (s.reward - hand).abs() < 5e-3,
            "step {k}: {} vs {hand}",
            s.reward
        );
        assert_eq!(s.reward, t.total);
        saw_obs |= c_obs > 0.0;
        saw_fault |= switch;
        prev = p;
        if s.terminated {
            break;
        }
    }
    assert!(saw_obs && saw_fault, "the script must exercise every term");
}

/// SIM-051: the failure term α_f (a training option) is charged once, on the step that ends
/// the episode in a collision; with α_f = 0 (the default) and on every other step the reward is
/// equation (4)'s, bit for bit.
#[test]
fn sim_051_failure_term_is_charged_once_on_the_collision() {
    let run = |failure: f32| {
        let mut cfg = quiet_cfg();
        cfg.reward.failure = failure;
        let mut env = Env::new(cfg).expect("config");
        let goal = [30.0, 0.0, 0.0];
        // A ball on the straight line to the goal: full thrust along +x hits it.
        env.reset_scenario(
            1,
            &scenario([0.0; 3], goal, vec![ball(1.0, [8.0, 0.0, 0.0], [0.0; 3])]),
        )
        .expect("scenario");
        let mut steps = Vec::new();
        for _ in 0..400 {
            let s = env
                .step(&cmd([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]), false)
                .expect("step");
            let end = s.terminated || s.truncated;
            steps.push((s.reward, s.info.reward_terms.failure, s.info.collided));
            if end {
                break;
            }
        }
        steps
    };
    let paper = run(0.0);
    let charged = run(100.0);
    assert_eq!(paper.len(), charged.len());
    let (last_p, last_c) = (paper[paper.len() - 1], charged[charged.len() - 1]);
    assert!(last_p.2 && last_c.2, "the script must collide");
    assert_eq!((last_p.1, last_c.1), (1.0, 1.0));
    assert!((last_c.0 - (last_p.0 - 100.0)).abs() < 1e-3);
    for (p, c) in paper.iter().zip(&charged).take(paper.len() - 1) {
        assert_eq!(p.0.to_bits(), c.0.to_bits());
        assert_eq!((p.1, c.1), (0.0, 0.0));
    }
    assert!(Env::new(EnvConfig {
        reward: aeronav_sim::reward::RewardWeights {
            failure: -1.0,
            ..Default::default()
        },
        ..quiet_cfg()
    })
    .is_err());
}

/// SIM-052: the success bonus α_s (a training option) is paid once, on the step that reaches
/// the goal, and 1_success marks that step alone; with α_s = 0 (the default) and on every other
/// step the reward is equation (4)'s, bit for bit; a negative bonus is refused.
#[test]
fn sim_052_success_bonus_is_paid_once_on_reaching_the_goal() {
    let run = |bonus: f32| {
        let mut cfg = quiet_cfg();
        cfg.reward.success = bonus;
        let mut env = Env::new(cfg).expect("config");
        // Nothing in the way: full thrust along +x passes through the 0.5 m goal sphere.
        env.reset_scenario(1, &scenario([0.0; 3], [30.0, 0.0, 0.0], vec![]))
            .expect("scenario");
        let mut steps = Vec::new();
        for _ in 0..600 {
            let s = env
                .step(&cmd([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]), false)
                .expect("step");
            let end = s.terminated || s.truncated;
            let t = s.info.reward_terms;
            steps.push((s.reward, t.success, t.failure, s.info.success));
            if end {
                break;
            }
        }
        steps
    };
    let paper = run(0.0);
    let paid = run(100.0);
    assert_eq!(paper.len(), paid.len());
    let (last_p, last_b) = (paper[paper.len() - 1], paid[paid.len() - 1]);
    assert!(last_p.3 && last_b.3, "the script must reach the goal");
    assert_eq!((last_p.1, last_b.1, last_b.2), (1.0, 1.0, 0.0));
    assert!((last_b.0 - (last_p.0 + 100.0)).abs() < 1e-3);
    for (p, b) in paper.iter().zip(&paid).take(paper.len() - 1) {
        assert_eq!(p.0.to_bits(), b.0.to_bits());
        assert_eq!((p.1, b.1), (0.0, 0.0));
    }
    assert!(Env::new(EnvConfig {
        reward: aeronav_sim::reward::RewardWeights {
            success: -1.0,
            ..Default::default()
        },
        ..quiet_cfg()
    })
    .is_err());
}

#[test]
fn sim_060_bad_actions_are_rejected_or_clipped_never_panic() {
    let mut cfg = EnvConfig::train();
    cfg.world.debris_count = (5, 10);
    assert_eq!(
        Env::new(EnvConfig {
            dt_s: f32::NAN,
            ..cfg.clone()
        })
        .err(),
        Some(SimError::InvalidConfig("dt_s"))
    );
    let mut bad_lidar = cfg.clone();
    bad_lidar.sensors.lidar.horizontal_res_deg = 0.7;
    assert!(Env::new(bad_lidar).is_err());

    let mut env = Env::new(cfg.clone()).expect("config");
    assert_eq!(
        env.step(&ActuatorCommand::ZERO, false).unwrap_err(),
        SimError::NotReset
    );
    let mut twin = Env::new(cfg.clone()).expect("config");
    env.reset(3);
    twin.reset(3);
    for (i, bad) in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY]
        .iter()
        .enumerate()
    {
        let mut a = [0.1f32; 6];
        a[(2 * i + 1) % 6] = *bad;
        match env.step(&cmd(a), false) {
            Err(SimError::NonFiniteAction { index, .. }) => assert_eq!(index, (2 * i + 1) % 6),
            other => panic!("non-finite action accepted: {other:?}"),
        }
        // The rejected call changed nothing: both copies step identically afterwards.
        assert_eq!(
            env.step(&cmd([0.2; 6]), false),
            twin.step(&cmd([0.2; 6]), false)
        );
    }
    let wild = env
        .step(&cmd([5.0, -7.0, 1e30, 0.5, -2.0, 1.0]), false)
        .expect("clipped");
    let tame = twin
        .step(&cmd([1.0, -1.0, 1.0, 0.5, -1.0, 1.0]), false)
        .expect("step");
    assert!(wild.info.action_clipped && !tame.info.action_clipped);
    assert_eq!(wild.obs, tame.obs);
    assert_eq!(wild.reward, tame.reward);

    // Any f32 whatever: an error or a step, never a panic.
    let env = RefCell::new(env);
    let mut runner = proptest::test_runner::TestRunner::new(proptest::test_runner::Config {
        cases: 96,
        ..Default::default()
    });
    let strat = proptest::array::uniform6(proptest::num::f32::ANY);
    runner
        .run(&strat, |a| {
            let mut e = env.borrow_mut();
            match e.step(&cmd(a), false) {
                Ok(s) => {
                    proptest::prop_assert!(a.iter().all(|x| x.is_finite()));
                    proptest::prop_assert!(s.reward.is_finite());
                    if s.terminated || s.truncated {
                        e.reset(4);
                    }
                }
                Err(SimError::NonFiniteAction { index, .. }) => {
                    proptest::prop_assert!(!a[index].is_finite())
                }
                Err(SimError::EpisodeOver) => {
                    e.reset(4);
                }
                Err(other) => proptest::prop_assert!(false, "unexpected error {other:?}"),
            }
            Ok(())
        })
        .expect("no bad action may do more than return an error");
}

#[test]
fn sim_006_vehicle_collider_has_collision_events_not_debris_pairs() {
    // Debris meeting debris is physics, not a vehicle collision: it must not end the episode.
    let mut env = Env::new(quiet_cfg()).expect("config");
    env.reset_scenario(
        1,
        &scenario(
            [0.0; 3],
            [90.0, 0.0, 0.0],
            vec![
                ball(1.0, [30.0, 20.0, 0.0], [0.5, 0.0, 0.0]),
                ball(1.0, [36.0, 20.0, 0.0], [-0.5, 0.0, 0.0]),
            ],
        ),
    )
    .expect("scenario");
    for _ in 0..200 {
        let s = env.step(&ActuatorCommand::ZERO, false).expect("step");
        assert!(!s.info.collided && !s.terminated);
    }
    // They did meet: unhindered they would have passed through each other to x1 − x0 = −4 m.
    let mut views = Vec::new();
    env.plant().expect("reset").debris_views(&mut views);
    let gap = views[1].pose.translation.x - views[0].pose.translation.x;
    assert!((2.0 - 1e-2..6.0).contains(&gap), "gap {gap}");
}
