//! Actor, critic, VAE detector and the baselines' networks.
#![allow(clippy::needless_range_loop)] // index arithmetic over flattened [B, A] buffers

mod common;

use aeronav_models::actor_critic::{Actor, Critic};
use aeronav_models::config::{ActorCriticConfig, AgentConfig, Preset, SacConfig, VaeConfig};
use aeronav_models::detector::{calibrate, score_batch, TauCalibration};
use aeronav_models::params::ParamStore;
use aeronav_models::rng::SplitMix64;
use aeronav_models::sac::SacNetworks;
use aeronav_models::vae::Vae;
use aeronav_models::Agent;
use candle_core::{Device, Tensor};
use common::{input, max_abs_diff, normal, vec_f32};

#[test]
fn mod_008_actor_log_prob_and_entropy_match_the_gaussian_closed_form() {
    let cfg = ActorCriticConfig::small();
    let mut store = ParamStore::new(1);
    let actor = Actor::new(&mut store, &cfg).unwrap();
    let mut rng = SplitMix64::new(2);
    let z = normal(&mut rng, &[3, cfg.z_dim]);
    let a = normal(&mut rng, &[3, 6]);
    let lp = vec_f32(&actor.log_prob(&z, &a).unwrap());
    let mu = vec_f32(&actor.mean(&z).unwrap());
    let ls = vec_f32(actor.log_std());
    assert_eq!(actor.log_std().dims(), &[6], "log-std is state-independent");
    let av = vec_f32(&a);
    for b in 0..3 {
        let mut want = 0.0f64;
        for i in 0..6 {
            let s = (ls[i] as f64).exp();
            let d = (av[b * 6 + i] - mu[b * 6 + i]) as f64 / s;
            want += -0.5 * d * d - ls[i] as f64 - 0.5 * (2.0 * std::f64::consts::PI).ln();
        }
        assert!((lp[b] as f64 - want).abs() < 1e-4, "{} vs {want}", lp[b]);
    }
    let h = actor.entropy().unwrap().to_scalar::<f32>().unwrap() as f64;
    let want: f64 = ls
        .iter()
        .map(|&l| l as f64 + 0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln())
        .sum();
    assert!((h - want).abs() < 1e-5);
}

#[test]
fn mod_009_lstm_critic_carries_state_and_resets() {
    let cfg = ActorCriticConfig::small();
    let mut store = ParamStore::new(3);
    let critic = Critic::new(&mut store, &cfg).unwrap();
    assert!(critic.has_lstm());
    let z = normal(&mut SplitMix64::new(4), &[1, cfg.z_dim]);
    let s0 = critic.initial_state(1).unwrap();
    let (v1, s1) = critic.step(&z, &s0).unwrap();
    let (v2, _) = critic.step(&z, &s1).unwrap();
    assert!(
        max_abs_diff(&v1, &v2) > 0.0,
        "same z, carried state: value must differ"
    );
    let (v1b, _) = critic.step(&z, &critic.initial_state(1).unwrap()).unwrap();
    assert_eq!(
        vec_f32(&v1),
        vec_f32(&v1b),
        "reset restores the episode-start value"
    );

    // A replayed rollout with an episode start mid-way equals stepping with a reset there.
    let zs = normal(&mut SplitMix64::new(5), &[4, 1, cfg.z_dim]);
    let starts = Tensor::new(&[[1f32], [0.], [1.], [0.]], &Device::Cpu).unwrap();
    let (seq, _) = critic.forward_sequence(&zs, &starts, &s1).unwrap();
    let mut s = critic.initial_state(1).unwrap();
    let mut manual = Vec::new();
    for t in 0..4 {
        if t == 2 {
            s = critic.initial_state(1).unwrap();
        }
        let (v, n) = critic.step(&zs.get(t).unwrap(), &s).unwrap();
        manual.extend(vec_f32(&v));
        s = n;
    }
    let seq = vec_f32(&seq);
    for (a, b) in seq.iter().zip(&manual) {
        assert!((a - b).abs() < 1e-6, "{seq:?} vs {manual:?}");
    }
}

#[test]
fn mod_009_no_lstm_ablation_is_memoryless_mlp() {
    let mut cfg = ActorCriticConfig::paper();
    cfg.use_lstm = false;
    let mut store = ParamStore::new(6);
    let critic = Critic::new(&mut store, &cfg).unwrap();
    assert!(!critic.has_lstm());
    // Exactly the paper's MLP 256 → 128 → 1.
    assert_eq!(store.num_params(), (256 * 128 + 128) + (128 + 1));
    let z = normal(&mut SplitMix64::new(7), &[2, 256]);
    let (v1, s1) = critic.step(&z, &critic.initial_state(2).unwrap()).unwrap();
    let (v2, _) = critic.step(&z, &s1).unwrap();
    assert_eq!(vec_f32(&v1), vec_f32(&v2));
}

#[test]
fn mod_010_vae_loss_and_score_match_their_definitions() {
    let cfg = VaeConfig::small();
    let mut store = ParamStore::new(8);
    let vae = Vae::new(&mut store, &cfg).unwrap();
    let mut rng = SplitMix64::new(9);
    let z = normal(&mut rng, &[5, cfg.z_dim]);
    let eps = normal(&mut rng, &[5, cfg.latent]);
    let l = vae.loss(&z, &eps).unwrap();
    let total = l.total.to_scalar::<f32>().unwrap();
    let recon = l.recon.to_scalar::<f32>().unwrap();
    let kl = l.kl.to_scalar::<f32>().unwrap();
    assert!(kl >= 0.0 && recon > 0.0);
    assert!((total - (recon + 0.5 * kl)).abs() < 1e-4 * total.abs().max(1.0));
    // Score uses w = μ: recompute by hand from the encoder and decoder.
    let (mu, logvar) = vae.encode(&z).unwrap();
    let zhat = vae.decode(&mu).unwrap();
    let (zv, zh, m, lv) = (vec_f32(&z), vec_f32(&zhat), vec_f32(&mu), vec_f32(&logvar));
    let score = vec_f32(&vae.score(&z).unwrap());
    for b in 0..5 {
        let d = cfg.z_dim;
        let r: f32 = (0..d)
            .map(|i| (zv[b * d + i] - zh[b * d + i]).powi(2))
            .sum();
        let k = cfg.latent;
        let kl: f32 = (0..k)
            .map(|i| 0.5 * (m[b * k + i].powi(2) + lv[b * k + i].exp() - 1.0 - lv[b * k + i]))
            .sum();
        assert!(
            (score[b] - (r + kl)).abs() < 1e-3 * (r + kl),
            "{} vs {}",
            score[b],
            r + kl
        );
    }
}

#[test]
fn mod_010_detector_scores_single_equal_batched_and_fill_every_channel() {
    let mut cfg = AgentConfig::ta_ppo(Preset::Small);
    cfg.channel_vae = cfg.vae.clone();
    let agent = Agent::new(&cfg, 10).unwrap();
    let (grid, cam, ..) = agent.encoder.input_shape();
    let batch = input(grid, cam, 3, 11);
    let all = score_batch(&agent, &batch).unwrap().unwrap();
    assert_eq!(all.len(), 3);
    for (i, s) in all.iter().enumerate() {
        let one = aeronav_models::tokenizers::PerceptionInput {
            lidar: batch.lidar.narrow(0, i, 1).unwrap(),
            camera: batch.camera.narrow(0, i, 1).unwrap(),
            imu: batch.imu.narrow(0, i, 1).unwrap(),
            radiation: batch.radiation.narrow(0, i, 1).unwrap(),
        };
        let single = score_batch(&agent, &one).unwrap().unwrap()[0];
        assert!((single.overall - s.overall).abs() <= 1e-4 * s.overall.abs().max(1.0));
        for c in 0..4 {
            assert!((single.channel[c] - s.channel[c]).abs() <= 1e-4 * s.channel[c].abs().max(1.0));
            assert!(s.channel[c].is_finite() && s.channel[c] > 0.0);
        }
        // Per-channel scores differ from each other: they score different latents.
        assert!(s.channel[0] != s.channel[1] && s.channel[2] != s.channel[3]);
    }
}

#[test]
fn mod_010_tau_calibration_is_mean_plus_k_sigma() {
    let cal = calibrate(&[1.0, 2.0, 3.0, 4.0], TauCalibration::PAPER_K).unwrap();
    assert!((cal.mu - 2.5).abs() < 1e-6);
    assert!((cal.sigma - (5.0f32 / 3.0).sqrt()).abs() < 1e-6);
    assert!((cal.tau_fault() - (2.5 + 3.2 * (5.0f32 / 3.0).sqrt())).abs() < 1e-5);
    assert!(calibrate(&[1.0], 3.2).is_err());
    assert!(calibrate(&[1.0, f32::NAN], 3.2).is_err());
    assert!(calibrate(&[1.0, 2.0], -1.0).is_err());
}

#[test]
fn mod_011_cnn_encoder_feeds_the_ta_ppo_heads_and_masks_channels() {
    let agent = Agent::new(&AgentConfig::without_vit(Preset::Small), 12).unwrap();
    let (grid, cam, ..) = agent.encoder.input_shape();
    let a = input(grid, cam, 2, 13);
    let z = agent.encoder.forward(&a).unwrap();
    assert_eq!(z.dims(), &[2, 64]);
    let mut b = a.clone();
    b.lidar = (b.lidar * 2.0).unwrap();
    let (ca, cb) = (
        agent.encoder.latents(&a).unwrap().z_channel,
        agent.encoder.latents(&b).unwrap().z_channel,
    );
    assert!(max_abs_diff(&ca[0], &cb[0]) > 0.0);
    for c in 1..4 {
        assert_eq!(max_abs_diff(&ca[c], &cb[c]), 0.0);
    }
    let vanilla = AgentConfig::vanilla_ppo(Preset::Small);
    assert!(vanilla.vae.is_none() && !vanilla.actor_critic.use_lstm);
}

#[test]
fn mod_011_sac_actions_are_squashed_and_log_prob_has_the_tanh_correction() {
    let sac = SacNetworks::new(&SacConfig::new(Preset::Small), 14).unwrap();
    let cnn = sac.config().encoder.clone();
    let x = input(cnn.lidar_grid, cnn.camera_res, 4, 15);
    let z = sac.encoder.forward(&x).unwrap();
    let eps = (normal(&mut SplitMix64::new(16), &[4, 6]) * 3.0).unwrap();
    let (a, lp) = sac.actor.sample(&z, &eps).unwrap();
    assert!(vec_f32(&a).iter().all(|v| v.abs() < 1.0));
    let (mu, log_std) = sac.actor.dist(&z).unwrap();
    let (av, mv, sv, ev, lpv) = (
        vec_f32(&a),
        vec_f32(&mu),
        vec_f32(&log_std),
        vec_f32(&eps),
        vec_f32(&lp),
    );
    for b in 0..4 {
        let mut want = 0.0f64;
        for i in 0..6 {
            let k = b * 6 + i;
            assert!(sv[k] >= -5.0 && sv[k] <= 2.0);
            let u = mv[k] as f64 + (sv[k] as f64).exp() * ev[k] as f64;
            assert!((u.tanh() - av[k] as f64).abs() < 1e-5);
            want += -0.5 * (ev[k] as f64).powi(2)
                - sv[k] as f64
                - 0.5 * (2.0 * std::f64::consts::PI).ln()
                - (1.0 - u.tanh().powi(2) + 1e-6).ln();
        }
        assert!(
            (lpv[b] as f64 - want).abs() < 1e-3 * want.abs().max(1.0),
            "{} vs {want}",
            lpv[b]
        );
    }
    // Targets start as copies; Polyak with τ = 1 keeps them copies after the critics move.
    let q = sac.q1.forward(&z, &a).unwrap();
    assert_eq!(
        vec_f32(&q),
        vec_f32(&sac.q1_target.forward(&z, &a).unwrap())
    );
    assert!(
        max_abs_diff(&q, &sac.q2.forward(&z, &a).unwrap()) > 0.0,
        "twin critics differ"
    );
    sac.update_targets(0.5).unwrap();
    assert_eq!(
        vec_f32(&q),
        vec_f32(&sac.q1_target.forward(&z, &a).unwrap())
    );
}

/// MOD-014: a decision tokenizes (or runs the CNN branches) once: z_perct and the channel latents
/// from one `Encoder::features` equal `forward` and `latents` bit for bit, for both encoders, and
/// one encoder's features fed to the other are an error, not a latent.
#[test]
fn mod_014_shared_features_give_the_same_latents_bit_for_bit() {
    let vit = Agent::new(&AgentConfig::ta_ppo(Preset::Small), 15).unwrap();
    let cnn = Agent::new(&AgentConfig::without_vit(Preset::Small), 16).unwrap();
    for agent in [&vit, &cnn] {
        let (grid, cam, ..) = agent.encoder.input_shape();
        let x = input(grid, cam, 2, 17);
        let f = agent.encoder.features(&x).unwrap();
        let z = vec_f32(&agent.encoder.forward(&x).unwrap());
        assert_eq!(vec_f32(&agent.encoder.z_from(&f).unwrap()), z);
        let (shared, separate) = (
            agent.encoder.latents_from(&f).unwrap(),
            agent.encoder.latents(&x).unwrap(),
        );
        assert_eq!(vec_f32(&shared.z_perct), z);
        for (a, b) in shared.z_channel.iter().zip(&separate.z_channel) {
            assert_eq!(vec_f32(a), vec_f32(b));
        }
    }
    let (grid, cam, ..) = vit.encoder.input_shape();
    let vit_features = vit.encoder.features(&input(grid, cam, 1, 18)).unwrap();
    assert!(cnn.encoder.z_from(&vit_features).is_err());
    assert!(cnn.encoder.latents_from(&vit_features).is_err());
}
