//! The inference runtime's input validation and episode state handling.

use aeronav_models::config::{AgentConfig, Preset};
use aeronav_models::detector::score_batch;
use aeronav_models::features::{single_input, Observation};
use aeronav_models::rng::SplitMix64;
use aeronav_models::{Agent, InferenceRuntime, ModelError};
use fsw::icd::{ImuSample, NavEstimate, RadiationSample};

fn frame(rng: &mut SplitMix64) -> (ImuSample, NavEstimate, RadiationSample) {
    let imu = ImuSample {
        gyro_radps: [rng.next_f32() * 0.1, 0.0, -0.02],
        accel_mps2: [0.01, rng.next_f32() * 0.1, 0.0],
        mag_ref_body: [1.0, 0.0, 0.0],
        valid: true,
    };
    let nav = NavEstimate {
        goal_pos_body_m: [100.0, 2.0, -1.0],
        vel_body_mps: [0.5, 0.0, 0.0],
        att_q_ib: [1.0, 0.0, 0.0, 0.0],
        valid: true,
        ..NavEstimate::default()
    };
    let rad = RadiationSample {
        dose_rate_ugy_s: 3.0,
        valid: true,
    };
    (imu, nav, rad)
}

/// A LiDAR grid and a camera frame of uniform noise in the runtime's sizes.
fn random_bulk(rt: &InferenceRuntime, rng: &mut SplitMix64) -> (Vec<f32>, Vec<f32>) {
    let lidar = (0..rt.lidar_len()).map(|_| rng.next_f32()).collect();
    let camera = (0..rt.camera_len()).map(|_| rng.next_f32()).collect();
    (lidar, camera)
}

#[test]
fn mod_012_runtime_rejects_bad_observations_without_advancing_state() {
    let mut rt =
        InferenceRuntime::new(Agent::new(&AgentConfig::ta_ppo(Preset::Small), 43).unwrap())
            .unwrap();
    let lidar = vec![0.0f32; rt.lidar_len()];
    let camera = vec![0.5f32; rt.camera_len()];
    let mut rng = SplitMix64::new(1);
    let (imu, nav, radiation) = frame(&mut rng);
    let good = Observation {
        lidar: &lidar,
        camera: &camera,
        imu,
        nav,
        radiation,
    };
    let short = &camera[1..];
    let bad_len = Observation {
        camera: short,
        ..good
    };
    assert!(matches!(
        rt.decide(&bad_len),
        Err(ModelError::Input { name: "camera", .. })
    ));
    let mut nan_lidar = lidar.clone();
    nan_lidar[17] = f32::NAN;
    let bad_nan = Observation {
        lidar: &nan_lidar,
        ..good
    };
    assert!(matches!(
        rt.decide(&bad_nan),
        Err(ModelError::Input { name: "lidar", .. })
    ));
    let mut inf_imu = good;
    inf_imu.imu.gyro_radps[1] = f32::INFINITY;
    assert!(matches!(
        rt.decide(&inf_imu),
        Err(ModelError::Input {
            name: "imu/nav",
            ..
        })
    ));
    // Rejected frames did not advance the LSTM: the first good decision equals a fresh runtime's.
    let first = rt.decide(&good).unwrap();
    let mut fresh = InferenceRuntime::new(
        Agent::new_inference(&AgentConfig::ta_ppo(Preset::Small), 43).unwrap(),
    )
    .unwrap();
    // Training-mode and inference-mode parameters give the same decision bit for bit.
    assert_eq!(first, fresh.decide(&good).unwrap());
    let second = rt.decide(&good).unwrap();
    assert_ne!(
        first.value, second.value,
        "the critic's state carries across decisions"
    );
    rt.reset_episode().unwrap();
    assert_eq!(first, rt.decide(&good).unwrap());
}

#[test]
fn mod_012_token_inputs_zero_a_blacked_out_sensor_and_scale_the_rest() {
    use aeronav_models::features::{imu_features, radiation_features};
    let (imu, nav, rad) = frame(&mut SplitMix64::new(3));
    let f = imu_features(&imu, &nav);
    assert_eq!(f[9], 1.0, "goal x 100 m / 100 m");
    assert_eq!(f[12], 0.25, "0.5 m/s / 2 m/s");
    assert_eq!((f[19], f[20]), (1.0, 1.0));
    let g = nav.goal_pos_body_m;
    let range = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
    assert_eq!(
        f[21],
        g[0] / (range + 3.0),
        "near-field goal: g / (|g| + 3 m)"
    );
    let v = nav.vel_body_mps;
    let speed = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    assert_eq!(
        f[24],
        v[0] / (speed + 0.25),
        "near-field velocity: v / (|v| + 0.25 m/s)"
    );
    let near = imu_features(
        &imu,
        &NavEstimate {
            goal_pos_body_m: [0.5, 0.0, 0.0],
            ..nav
        },
    );
    assert!((near[21] - 0.5 / 3.5).abs() < 1e-7 && near[9] == 0.005);
    let dark = imu_features(
        &ImuSample {
            valid: false,
            ..imu
        },
        &nav,
    );
    assert!(dark[..9].iter().all(|&v| v == 0.0) && dark[19] == 0.0 && dark[9] == 1.0);
    assert_eq!(radiation_features(&rad), [4.0f32.ln(), 1.0]);
    assert_eq!(
        radiation_features(&RadiationSample {
            valid: false,
            ..rad
        }),
        [0.0, 0.0]
    );
}

#[test]
fn mod_001_paper_preset_runtime_decides_with_every_score() {
    let mut rt = InferenceRuntime::new(
        Agent::new_inference(&with_channel_vaes(AgentConfig::ta_ppo(Preset::Paper)), 44).unwrap(),
    )
    .unwrap();
    assert_eq!(
        (rt.lidar_len(), rt.camera_len()),
        (32 * 32 * 8, 192 * 160 * 4)
    );
    let mut rng = SplitMix64::new(45);
    let (lidar, camera) = random_bulk(&rt, &mut rng);
    let (imu, nav, radiation) = frame(&mut rng);
    let obs = Observation {
        lidar: &lidar,
        camera: &camera,
        imu,
        nav,
        radiation,
    };
    let d = rt.decide(&obs).unwrap();
    let s = d.scores.unwrap();
    assert!(s.overall.is_finite() && s.overall > 0.0);
    assert!(s.channel.iter().all(|c| c.is_finite() && *c > 0.0));
    assert!(d.action.to_array().iter().all(|a| a.abs() <= 1.0) && d.value.is_finite());
}

/// `cfg` with channel VAEs of its VAE's shape.
fn with_channel_vaes(mut cfg: AgentConfig) -> AgentConfig {
    cfg.channel_vae = cfg.vae.clone();
    cfg
}

/// MOD-020: a decision's scores come from its own one encoder pass: the overall score and each
/// channel's score equal the VAEs' scores of that input's `Encoder::latents` bit for bit; with
/// the channel scores off (the fused detector's runtime) the action and the overall score are
/// unchanged and the channel scores zero; and the detector (five VAEs, no encoder pass) costs a
/// small share of the perception.
#[test]
fn mod_020_every_score_comes_from_the_decisions_own_pass() {
    let agent =
        Agent::new_inference(&with_channel_vaes(AgentConfig::ta_ppo(Preset::Small)), 46).unwrap();
    let mut full = InferenceRuntime::new(agent).unwrap();
    let mut lean = full.fork();
    lean.set_channel_scores(false);
    let (grid, cam, ch, ..) = full.agent().encoder.input_shape();
    let mut rng = SplitMix64::new(47);
    let (mut detector, mut perception) = (0.0f64, 0.0f64);
    for _ in 0..20 {
        let (lidar, camera) = random_bulk(&full, &mut rng);
        let (imu, nav, radiation) = frame(&mut rng);
        let obs = Observation {
            lidar: &lidar,
            camera: &camera,
            imu,
            nav,
            radiation,
        };
        let (a, t) = full.decide_timed(&obs).unwrap();
        let b = lean.decide(&obs).unwrap();
        let (sa, sb) = (a.scores.unwrap(), b.scores.unwrap());
        let input = single_input(
            &obs,
            &[1, grid[0], grid[1], grid[2]],
            &[1, cam[1], cam[0], ch],
            &candle_core::Device::Cpu,
        )
        .unwrap();
        let reference = score_batch(full.agent(), &input).unwrap().unwrap()[0];
        assert_eq!(sa.overall.to_bits(), reference.overall.to_bits());
        assert_eq!(
            sa.channel.map(f32::to_bits),
            reference.channel.map(f32::to_bits)
        );
        assert!(sa.channel.iter().all(|c| *c > 0.0));
        assert_eq!(sa.overall.to_bits(), sb.overall.to_bits());
        assert_eq!(a.action, b.action);
        assert_eq!(sb.channel, [0.0; 4]);
        detector += t.detector.as_secs_f64();
        perception += t.perception.as_secs_f64();
    }
    // A second encoder pass anywhere in the detector would cost about the perception's time.
    assert!(
        detector < 0.5 * perception,
        "detector {detector:.4} s against perception {perception:.4} s"
    );
}

/// MOD-034: a decision split into its perception half (`perceive`: encoder and detector) and its
/// policy half (`act`: the heads on the held z_perct), as the flight stack's rate groups run it,
/// is the one-call decision bit for bit, for the candle and the fixed-memory runtime, over a
/// sequence that carries the LSTM state; `act` without a perceived frame, twice on one, or after
/// a refused frame is `NotPerceived` and moves no state.
#[test]
fn mod_034_perceive_then_act_is_decide() {
    let agent = Agent::new_inference(&AgentConfig::ta_ppo(Preset::Small), 77).unwrap();
    let mut whole = InferenceRuntime::new(agent).unwrap();
    let mut split = whole.fork();
    let mut fixed_whole = aeronav_models::FixedRuntime::new(whole.agent()).unwrap();
    let mut fixed_split = fixed_whole.fork();
    assert!(matches!(split.act(), Err(ModelError::NotPerceived)));
    assert!(matches!(fixed_split.act(), Err(ModelError::NotPerceived)));
    let mut rng = SplitMix64::new(5);
    for step in 0..6 {
        let (lidar, camera) = random_bulk(&whole, &mut rng);
        let (imu, nav, radiation) = frame(&mut rng);
        let obs = Observation {
            lidar: &lidar,
            camera: &camera,
            imu,
            nav,
            radiation,
        };
        if step == 3 {
            // A refused frame holds nothing to act on.
            let short = Observation {
                camera: &camera[1..],
                ..obs
            };
            assert!(split.perceive(&short).is_err());
            assert!(matches!(split.act(), Err(ModelError::NotPerceived)));
            assert!(fixed_split.perceive(&short).is_err());
            assert!(matches!(fixed_split.act(), Err(ModelError::NotPerceived)));
        }
        for (d, (scores, (action, value))) in [
            (
                whole.decide(&obs).unwrap(),
                (split.perceive(&obs).unwrap(), split.act().unwrap()),
            ),
            (
                fixed_whole.decide(&obs).unwrap(),
                (
                    fixed_split.perceive(&obs).unwrap(),
                    fixed_split.act().unwrap(),
                ),
            ),
        ] {
            assert!(scores.is_some(), "ta-ppo carries its detector");
            assert_eq!(
                (d.action, d.value.to_bits(), d.scores),
                (action, value.to_bits(), scores)
            );
        }
        assert!(matches!(split.act(), Err(ModelError::NotPerceived)));
        assert!(matches!(fixed_split.act(), Err(ModelError::NotPerceived)));
    }
}

/// MOD-037: neither flight runtime takes an agent whose critic reads privileged plant state
/// (an asymmetric critic): each refuses it with a configuration error at construction instead
/// of failing every decision, which the flight core would answer with the MPC fallback.
#[test]
fn mod_037_runtimes_refuse_an_asymmetric_critic() {
    let mut cfg = AgentConfig::ta_ppo(Preset::Small);
    cfg.actor_critic.critic_privileged = 44;
    let agent = Agent::new_inference(&cfg, 5).unwrap();
    assert!(matches!(agent.check_flyable(), Err(ModelError::Config(_))));
    assert!(matches!(
        aeronav_models::FixedRuntime::new(&agent),
        Err(ModelError::Config(_))
    ));
    assert!(matches!(
        InferenceRuntime::new(agent),
        Err(ModelError::Config(_))
    ));
    let plain = Agent::new_inference(&AgentConfig::ta_ppo(Preset::Small), 5).unwrap();
    assert!(plain.check_flyable().is_ok());
    assert!(aeronav_models::FixedRuntime::new(&plain).is_ok());
    assert!(InferenceRuntime::new(plain).is_ok());
}
