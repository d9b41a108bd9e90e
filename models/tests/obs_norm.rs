//! MOD-018: the running normalization of the unscaled inputs (`models::obs_norm`). Unfitted it is the identity and old configs are unchanged; fitted it z-scores the
//! LiDAR grid and each camera channel with the data's moments and clips at ±clip; the running
//! merge is the moments of all the data; the statistics travel in the weight file and no
//! gradient reaches them; bad inputs are typed errors.

mod common;

use aeronav_models::config::{AgentConfig, Preset};
use aeronav_models::obs_norm::{ObsNormConfig, STATS_PARAM};
use aeronav_models::{Agent, ModelError};
use candle_core::{Device, Tensor};
use common::{input, vec_f32};

const GRID: [usize; 3] = [32, 32, 8];

fn cam_res() -> [usize; 2] {
    match &AgentConfig::ta_ppo(Preset::Small).encoder {
        aeronav_models::config::EncoderConfig::Vit(p) => p.camera_res,
        _ => unreachable!("ta-ppo is a ViT agent"),
    }
}

fn with_norm(preset_cfg: AgentConfig) -> AgentConfig {
    AgentConfig {
        obs_norm: Some(ObsNormConfig::standard()),
        ..preset_cfg
    }
}

fn bits(t: &Tensor) -> Vec<u32> {
    vec_f32(t).into_iter().map(f32::to_bits).collect()
}

#[test]
fn mod_018_unfitted_normalization_is_the_identity_and_old_configs_are_unchanged() {
    let plain_cfg = AgentConfig::ta_ppo(Preset::Small);
    // Every weight file before the field: its config JSON has no such key, so it still loads.
    assert!(!plain_cfg.to_json().contains("obs_norm"));
    let normed_cfg = with_norm(plain_cfg.clone());
    assert!(normed_cfg.to_json().contains("obs_norm"));
    for cfg in [
        AgentConfig::ta_ppo(Preset::Small),
        AgentConfig::vanilla_ppo(Preset::Small),
    ] {
        let plain = Agent::new(&cfg, 7).unwrap();
        let normed = Agent::new(&with_norm(cfg), 7).unwrap();
        // The statistics draw nothing from the seed: every other parameter is the same.
        for (name, var) in plain.store().vars() {
            let other = &normed.store().vars()[name];
            assert_eq!(bits(var.as_tensor()), bits(other.as_tensor()), "{name}");
        }
        assert_eq!(normed.store().vars().len(), plain.store().vars().len() + 1);
        // Hit counts and depths above the clip: an unfitted layer must not clip them either.
        let mut x = input(GRID, cam_res(), 2, 3);
        x.lidar = (x.lidar * 100.0).unwrap();
        x.camera = (x.camera * 50.0).unwrap();
        let (a, b) = (
            plain.encoder.forward(&x).unwrap(),
            normed.encoder.forward(&x).unwrap(),
        );
        assert_eq!(bits(&a), bits(&b), "count 0 must pass the input through");
    }
}

/// Population mean and variance in f64.
fn moments(v: &[f32]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
    let var = v.iter().map(|&x| (f64::from(x) - m).powi(2)).sum::<f64>() / n;
    (m, var)
}

#[test]
fn mod_018_fit_and_update_are_the_data_moments_and_apply_z_scores_and_clips() {
    let agent = Agent::new(&with_norm(AgentConfig::ta_ppo(Preset::Small)), 2).unwrap();
    let norm = agent.encoder.obs_norm().expect("configured");
    let [w, h] = cam_res();
    let lidar_len: usize = GRID.iter().product();
    let cam_len = w * h * 4;
    // Two batches with different moments: sparse hit counts, depth in metres beside RGB.
    let batch = |obs: usize, seed: u64| {
        let mut rng = aeronav_models::rng::SplitMix64::new(seed);
        let lidar: Vec<f32> = (0..obs * lidar_len)
            .map(|_| {
                let u = rng.next_f32();
                if u > 0.97 {
                    (u * 100.0).floor() - 90.0
                } else {
                    0.0
                }
            })
            .collect();
        let camera: Vec<f32> = (0..obs * cam_len)
            .map(|i| {
                let u = rng.next_f32();
                if i % 4 == 3 {
                    50.0 * u + seed as f32
                } else {
                    u
                }
            })
            .collect();
        (lidar, camera)
    };
    let (l1, c1) = batch(2, 11);
    let (l2, c2) = batch(3, 12);
    let m1 = norm.moments(&l1, &c1, 2).unwrap();
    norm.fit(&m1).unwrap();
    let stats = norm.stats().unwrap();
    assert_eq!(stats.len(), 5);
    let channel =
        |c: &[f32], k: usize| -> Vec<f32> { c.iter().skip(k).step_by(4).copied().collect() };
    let check = |stats: &[[f32; 3]], l: &[f32], c: &[f32], count: f32| {
        let groups: Vec<Vec<f32>> = std::iter::once(l.to_vec())
            .chain((0..4).map(|k| channel(c, k)))
            .collect();
        for (row, g) in stats.iter().zip(&groups) {
            let (m, v) = moments(g);
            assert_eq!(row[0], count);
            assert!(
                (f64::from(row[1]) - m).abs() <= 1e-5 * m.abs().max(1.0),
                "{row:?} mean {m}"
            );
            assert!(
                (f64::from(row[2]) - v).abs() <= 1e-5 * v.max(1.0),
                "{row:?} var {v}"
            );
        }
    };
    check(&stats, &l1, &c1, 2.0);
    // The running merge of the second batch is the moments of both together.
    let m2 = norm.moments(&l2, &c2, 3).unwrap();
    norm.update(&m2).unwrap();
    let (l12, c12) = ([l1.clone(), l2].concat(), [c1.clone(), c2].concat());
    check(&norm.stats().unwrap(), &l12, &c12, 5.0);
    // And the chunked merge of InputMoments gives the same.
    let merged = m1.merge(
        &norm
            .moments(&l12[2 * lidar_len..], &c12[2 * cam_len..], 3)
            .unwrap(),
    );
    assert_eq!(merged.observations(), 5.0);
    norm.fit(&merged).unwrap();
    check(&norm.stats().unwrap(), &l12, &c12, 5.0);

    // apply: (x − mean) / sqrt(var + eps), clipped at ±10; IMU and radiation untouched.
    let stats = norm.stats().unwrap();
    let mut x = input(GRID, cam_res(), 1, 5);
    let mut raw_lidar = vec_f32(&x.lidar);
    raw_lidar[0] = 1.0e4; // far out: clipped
    x.lidar = Tensor::from_vec(raw_lidar.clone(), x.lidar.dims(), &Device::Cpu).unwrap();
    let y = norm.apply(&x).unwrap();
    let z = |v: f32, r: [f32; 3]| ((v - r[1]) / (r[2] + 1e-8).sqrt()).clamp(-10.0, 10.0);
    let got = vec_f32(&y.lidar);
    assert_eq!(got[0], 10.0);
    for (g, v) in got.iter().zip(&raw_lidar).skip(1) {
        assert!(
            (g - z(*v, stats[0])).abs() <= 1e-5,
            "{g} vs {}",
            z(*v, stats[0])
        );
    }
    let raw_cam = vec_f32(&x.camera);
    for (i, (g, v)) in vec_f32(&y.camera).iter().zip(&raw_cam).enumerate() {
        let want = z(*v, stats[1 + i % 4]);
        assert!((g - want).abs() <= 1e-5, "camera {i}: {g} vs {want}");
    }
    assert_eq!(bits(&y.imu), bits(&x.imu));
    assert_eq!(bits(&y.radiation), bits(&x.radiation));
    // The layer is in the encoder's path: fitted, z changes.
    let plain = Agent::new(&AgentConfig::ta_ppo(Preset::Small), 2).unwrap();
    assert_ne!(
        bits(&plain.encoder.forward(&x).unwrap()),
        bits(&agent.encoder.forward(&x).unwrap())
    );
}

#[test]
fn mod_018_statistics_travel_in_the_weights_and_take_no_gradient() {
    let agent = Agent::new(&with_norm(AgentConfig::vanilla_ppo(Preset::Small)), 4).unwrap();
    let norm = agent.encoder.obs_norm().unwrap();
    let x = input(GRID, cam_res(), 2, 9);
    let (l, c) = (vec_f32(&x.lidar), vec_f32(&x.camera));
    norm.fit(&norm.moments(&l, &c, 2).unwrap()).unwrap();
    let z = agent.encoder.forward(&x).unwrap();
    // No optimizer can move the statistics: the loss has no gradient for them.
    let grads = z.sum_all().unwrap().backward().unwrap();
    let stats_var = &agent.store().vars()[STATS_PARAM];
    assert!(grads.get(stats_var.as_tensor()).is_none());
    assert!(grads
        .get(agent.store().vars()["cnn.fc.weight"].as_tensor())
        .is_some());
    // Saved and loaded (training and inference networks alike), the same statistics and z.
    let bytes = agent.to_bytes().unwrap();
    for back in [
        Agent::from_bytes(&bytes).unwrap(),
        Agent::from_bytes_with_mode(&bytes, aeronav_models::params::ParamMode::Inference).unwrap(),
    ] {
        assert_eq!(
            back.encoder.obs_norm().unwrap().stats().unwrap(),
            norm.stats().unwrap()
        );
        assert_eq!(bits(&back.encoder.forward(&x).unwrap()), bits(&z));
    }
    // A file without the statistics does not load into a network that has them, nor the reverse.
    let plain = Agent::new(&AgentConfig::vanilla_ppo(Preset::Small), 4).unwrap();
    let mut normed = Agent::new(&with_norm(AgentConfig::vanilla_ppo(Preset::Small)), 4).unwrap();
    assert!(normed.load_bytes_into(&plain.to_bytes().unwrap()).is_err());
    let mut plain = plain;
    assert!(plain.load_bytes_into(&bytes).is_err());
}

#[test]
fn mod_018_bad_inputs_are_typed_errors() {
    for cfg in [
        ObsNormConfig {
            clip: 0.0,
            ..ObsNormConfig::standard()
        },
        ObsNormConfig {
            eps: f32::NAN,
            ..ObsNormConfig::standard()
        },
    ] {
        let c = AgentConfig {
            obs_norm: Some(cfg),
            ..AgentConfig::ta_ppo(Preset::Small)
        };
        assert!(matches!(Agent::new(&c, 1), Err(ModelError::Config(_))));
    }
    let agent = Agent::new(&with_norm(AgentConfig::ta_ppo(Preset::Small)), 1).unwrap();
    let norm = agent.encoder.obs_norm().unwrap();
    let before = norm.stats().unwrap();
    let [w, h] = cam_res();
    let (lidar, camera) = (vec![0.0f32; GRID.iter().product()], vec![0.0f32; w * h * 4]);
    let mut nan = lidar.clone();
    nan[5] = f32::NAN;
    assert!(matches!(
        norm.moments(&nan, &camera, 1),
        Err(ModelError::Input { name: "lidar", .. })
    ));
    assert!(norm.moments(&lidar, &camera, 1).is_ok());
    for (l, c, n) in [
        (&lidar[1..], &camera[..], 1),
        (&lidar[..], &camera[1..], 1),
        (&lidar[..], &camera[..], 2),
        (&lidar[..0], &camera[..0], 0),
    ] {
        assert!(
            matches!(
                norm.moments(l, c, n),
                Err(ModelError::Input {
                    name: "obs_norm",
                    ..
                })
            ),
            "{} {} {n}",
            l.len(),
            c.len()
        );
    }
    assert_eq!(
        norm.stats().unwrap(),
        before,
        "a refused batch changes nothing"
    );
    let mut x = input(GRID, cam_res(), 1, 2);
    x.camera = x.camera.narrow(3, 0, 3).unwrap();
    assert!(matches!(
        agent.encoder.forward(&x),
        Err(ModelError::Input { name: "camera", .. })
    ));
}
