//! The job's plant settings and the adopted imitation (TRN-039, TRN-040, TRN-067).

use super::*;
use crate::ppo::TrainEnv;

/// TRN-039: `--ppo-noise-start` moves only the PPO phase's curriculum start (the end and the
/// ramp stay the plant's) and refuses a scale outside [0, 1]; without it the plant's
/// curriculum is kept.
#[test]
fn trn_039_ppo_noise_start_sets_the_ppo_curriculum_start_only() {
    let env = train_env(Preset::Small);
    assert_eq!(ppo_env(&env, None).unwrap(), env);
    let full = ppo_env(&env, Some(1.0)).unwrap();
    assert_eq!(full.curriculum.start_scale, 1.0);
    assert_eq!(full.curriculum.end_scale, env.curriculum.end_scale);
    assert_eq!(
        full.curriculum.ramp_timesteps,
        env.curriculum.ramp_timesteps
    );
    assert_eq!(full.curriculum.noise_scale(10_240), 1.0);
    assert!(env.curriculum.noise_scale(10_240) < 0.22);
    for bad in [1.5, -0.1, f32::NAN] {
        assert!(ppo_env(&env, Some(bad)).is_err(), "{bad}");
    }
}

/// TRN-040: the plant's identity, which a PPO checkpoint records, is its curriculum, so a
/// resume with another `--ppo-noise-start` is refused; a checkpoint from before the record
/// reads as the default start.
#[test]
fn trn_040_the_plant_identity_is_its_curriculum() {
    let env = train_env(Preset::Small);
    let plant = |cfg: &EnvConfig| PlantEnv::new(cfg.clone(), sil_nav_config()).unwrap();
    let default = plant(&env);
    let full = plant(&ppo_env(&env, Some(1.0)).unwrap());
    assert_ne!(default.identity(), full.identity());
    assert!(
        full.identity().contains("start_scale=1 "),
        "{}",
        full.identity()
    );
    assert_eq!(full.legacy_identity(), default.identity());
    assert_eq!(default.legacy_identity(), default.identity());
    let near = plant(&ppo_env(&env, Some(0.2 + f32::EPSILON)).unwrap());
    assert_ne!(near.identity(), default.identity());
}

/// TRN-067: `--imitation-from` carries the input statistics with the encoder, and refuses
/// an imitation whose input normalization differs from the run's (either way round).
#[test]
fn trn_067_imitation_from_carries_and_checks_the_input_statistics() {
    let plain_cfg = agent_config(Method::PpoCnn, Preset::Small).unwrap();
    let normed_cfg = models::AgentConfig {
        obs_norm: Some(ObsNormConfig::standard()),
        ..plain_cfg.clone()
    };
    let dir = std::env::temp_dir().join(format!("aeronav-trn067-job-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (plain_path, normed_path) = (
        dir.join("plain.safetensors"),
        dir.join("normed.safetensors"),
    );
    models::Agent::new(&plain_cfg, 1)
        .unwrap()
        .save(&plain_path)
        .unwrap();
    let src = models::Agent::new(&normed_cfg, 1).unwrap();
    let norm = src.encoder.obs_norm().unwrap();
    let (lidar, camera) = (vec![3.0f32; 32 * 32 * 8], {
        let (w, h) = match &normed_cfg.encoder {
            models::config::EncoderConfig::Cnn(c) => (c.camera_res[0], c.camera_res[1]),
            _ => unreachable!("ppo-cnn is a CNN agent"),
        };
        (0..w * h * 4).map(|i| i as f32 % 7.0).collect::<Vec<f32>>()
    });
    norm.fit(&norm.moments(&lidar, &camera, 1).unwrap())
        .unwrap();
    src.save(&normed_path).unwrap();
    let net =
        |cfg: &models::AgentConfig| AgentNet::new(models::Agent::new(cfg, 2).unwrap()).unwrap();
    let normed = net(&normed_cfg);
    adopt_imitation(&normed, &normed_path).unwrap();
    assert_eq!(
        normed.agent().encoder.obs_norm().unwrap().stats().unwrap(),
        norm.stats().unwrap()
    );
    assert!(adopt_imitation(&net(&normed_cfg), &plain_path).is_err());
    assert!(adopt_imitation(&net(&plain_cfg), &normed_path).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

/// TRN-083: `--failure-penalty` puts α_f into the PPO phase's reward only, names it in the
/// plant's identity (so a resume with another α_f is refused), leaves the identity of a run
/// without it as it was, and refuses a negative or non-finite penalty.
#[test]
fn trn_083_failure_penalty_is_the_ppo_plant_s_and_part_of_its_identity() {
    let env = train_env(Preset::Small);
    assert_eq!(with_terminal_terms(env.clone(), None, None).unwrap(), env);
    let charged = with_terminal_terms(env.clone(), Some(500.0), None).unwrap();
    assert_eq!(charged.reward.failure, 500.0);
    assert_eq!(
        EnvConfig {
            reward: env.reward.clone(),
            ..charged.clone()
        },
        env
    );
    let plant = |cfg: &EnvConfig| PlantEnv::new(cfg.clone(), sil_nav_config()).unwrap();
    let (plain, with) = (plant(&env), plant(&charged));
    assert!(!plain.identity().contains("failure"));
    assert!(
        with.identity().ends_with(" failure_penalty=500"),
        "{}",
        with.identity()
    );
    assert!(with.identity().starts_with(&plain.identity()));
    for bad in [-1.0, f32::NAN, f32::INFINITY] {
        assert!(
            with_terminal_terms(env.clone(), Some(bad), None).is_err(),
            "{bad}"
        );
    }
}

/// TRN-086: `--success-bonus` puts α_s into the PPO phase's reward only, beside α_f, names it
/// in the plant's identity after the failure term (so a resume with another α_s is refused),
/// and refuses a negative or non-finite bonus.
#[test]
fn trn_086_success_bonus_is_the_ppo_plant_s_and_part_of_its_identity() {
    let env = train_env(Preset::Small);
    let paid = with_terminal_terms(env.clone(), None, Some(300.0)).unwrap();
    assert_eq!((paid.reward.success, paid.reward.failure), (300.0, 0.0));
    assert_eq!(
        EnvConfig {
            reward: env.reward.clone(),
            ..paid.clone()
        },
        env
    );
    let both = with_terminal_terms(env.clone(), Some(200.0), Some(300.0)).unwrap();
    assert_eq!((both.reward.success, both.reward.failure), (300.0, 200.0));
    let plant = |cfg: &EnvConfig| PlantEnv::new(cfg.clone(), sil_nav_config()).unwrap();
    let plain = plant(&env).identity();
    assert!(!plain.contains("success"));
    assert_eq!(
        plant(&paid).identity(),
        format!("{plain} success_bonus=300")
    );
    assert_eq!(
        plant(&both).identity(),
        format!("{plain} failure_penalty=200 success_bonus=300")
    );
    for bad in [-1.0, f32::NAN, f32::INFINITY] {
        assert!(
            with_terminal_terms(env.clone(), None, Some(bad)).is_err(),
            "{bad}"
        );
    }
}

/// TRN-084: `--ppo-init-std` sets the actor's σ per action component (one value: all of them)
/// and refuses a list of another length or a value that is not finite and positive.
#[test]
fn trn_084_ppo_init_std_sets_sigma_per_component() {
    let cfg = crate::methods::agent_config(Method::TaPpo, Preset::Small).unwrap();
    let net = AgentNet::new(models::Agent::new(&cfg, 1).unwrap()).unwrap();
    let sigma = |net: &AgentNet| -> Vec<f32> {
        net.agent()
            .actor
            .log_std()
            .exp()
            .unwrap()
            .to_vec1()
            .unwrap()
    };
    let want = [0.3, 0.3, 0.3, 0.03, 0.03, 0.03];
    set_action_std(&net, &want).unwrap();
    for (g, w) in sigma(&net).iter().zip(want) {
        assert!((g - w).abs() < 1e-6, "{g} vs {w}");
    }
    set_action_std(&net, &[0.2]).unwrap();
    assert!(sigma(&net).iter().all(|g| (g - 0.2).abs() < 1e-6));
    for bad in [vec![0.1, 0.2], vec![0.0], vec![f32::NAN], vec![-0.1]] {
        assert!(set_action_std(&net, &bad).is_err(), "{bad:?}");
    }
    assert!(
        sigma(&net).iter().all(|g| (g - 0.2).abs() < 1e-6),
        "a refused call changed σ"
    );
}
