//! The feature cache, the teacher's share of a minibatch and a run from given networks, on
//! the toy task (whose "encoder" is the identity, so a cached run must equal the plain one).

use super::core::SacHyper;
use super::nets::{SacNets, ToyNets};
use super::replay::Replay;
use super::toy_env::ToySacEnv;
use super::trainer::{draw_minibatch, SacRunConfig, SacTrainer};
use crate::rng::TrainRng;
use crate::toy::{TOY_ACTION_DIM, TOY_OBS_DIM};
use models::params::ParamStore;

fn bits(store: &ParamStore) -> Vec<(String, Vec<u32>)> {
    store
        .vars()
        .iter()
        .map(|(k, v)| {
            let x = v
                .as_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            (k.clone(), x.iter().map(|f| f.to_bits()).collect())
        })
        .collect()
}

/// Imitation, critic warm-up and online SAC with eviction (150 teacher steps, 400 online,
/// capacity 500), the toy's encoder "frozen".
fn cfg(cache: bool) -> SacRunConfig {
    SacRunConfig {
        seed: 21,
        teacher_samples: 150,
        bc_updates: 30,
        bc_batch: 32,
        bc_loss: Default::default(),
        dagger: Default::default(),
        actor_bc_kappa: Some(2.5),
        actor_bc_labels: false,
        critic_warmup_updates: 20,
        timesteps: 400,
        update_every: 2,
        updates_per_round: 2,
        batch_size: 32,
        replay_capacity: 500,
        learning_starts: 0,
        log_every: 50,
        hyper: SacHyper {
            lr_actor: 1e-3,
            lr_critic: 1e-3,
            lr_alpha: 1e-3,
            frozen_encoder: true,
            ..SacHyper::standard(TOY_ACTION_DIM)
        },
        cache_features: cache,
        teacher_fraction: 0.0,
        start_from: None,
    }
}

fn trainer(c: SacRunConfig) -> crate::error::Result<SacTrainer<ToySacEnv, ToyNets>> {
    let nets = ToyNets::new(TOY_OBS_DIM, TOY_ACTION_DIM, 32, c.seed)?;
    SacTrainer::new(c, ToySacEnv::default(), nets)
}

fn run(c: SacRunConfig) -> SacTrainer<ToySacEnv, ToyNets> {
    let mut t = trainer(c).unwrap();
    t.run(&mut |_| {}).unwrap();
    t
}

/// TRN-087: with the identity encoder, where every cached z equals what the encoder would
/// give, a cached run (its updates and the TD3+BC term reading z from the cache) is the plain
/// run bit for bit, and both the teacher's and the online transitions were read from it.
#[test]
fn trn_087_a_cached_run_reads_the_encoders_features_and_equals_the_plain_run() {
    let plain = run(cfg(false));
    let cached = run(cfg(true));
    assert_eq!(plain.replay_with_features(), 0);
    assert_eq!(cached.replay_with_features(), cached.replay_len());
    assert_eq!(cached.replay_len(), 500);
    assert_eq!(
        bits(plain.learner.nets.store()),
        bits(cached.learner.nets.store())
    );
    assert_eq!(
        plain.learner.alpha().unwrap().to_bits(),
        cached.learner.alpha().unwrap().to_bits()
    );
    assert_eq!(plain.rows().len(), cached.rows().len());
    for (a, b) in plain.rows().iter().zip(cached.rows()) {
        assert!(a.same_as(b), "{a:?} vs {b:?}");
    }
    // Not vacuous: the κ term moved the actor (without it the run differs).
    let no_bc = run(SacRunConfig {
        actor_bc_kappa: None,
        ..cfg(true)
    });
    assert_ne!(
        bits(no_bc.learner.nets.store()),
        bits(cached.learner.nets.store())
    );
}

/// TRN-087: a cached run stopped mid-episode and resumed (its cache rebuilt by re-flying the
/// log) equals the straight cached run bit for bit.
#[test]
fn trn_087_a_cached_run_resumes_bit_for_bit() {
    let straight = run(cfg(true));
    let path = std::env::temp_dir().join(format!(
        "aeronav-sac-cache-{}.safetensors",
        std::process::id()
    ));
    let mut first = trainer(cfg(true)).unwrap();
    first.run_until(173, &mut |_| {}).unwrap();
    first.save_checkpoint(&path).unwrap();
    drop(first);
    let nets = ToyNets::new(TOY_OBS_DIM, TOY_ACTION_DIM, 32, 999).unwrap();
    let mut resumed = SacTrainer::resume(cfg(true), ToySacEnv::default(), nets, &path).unwrap();
    resumed.run(&mut |_| {}).unwrap();
    std::fs::remove_file(&path).ok();
    assert_eq!(
        bits(straight.learner.nets.store()),
        bits(resumed.learner.nets.store())
    );
}

/// TRN-087, TRN-088, TRN-089: settings that cannot run are refused before anything flies.
#[test]
fn trn_087_settings_that_cannot_run_are_refused() {
    let refused = |c: SacRunConfig| trainer(c).is_err();
    let mut unfrozen = cfg(true);
    unfrozen.hyper.frozen_encoder = false;
    assert!(refused(unfrozen), "a cache over an encoder that trains");
    assert!(refused(SacRunConfig {
        actor_bc_labels: true,
        dagger: super::dagger::SacDagger {
            rounds: 1,
            ..Default::default()
        },
        ..cfg(true)
    }));
    for f in [-0.1, 1.0, f64::NAN] {
        assert!(
            refused(SacRunConfig {
                teacher_fraction: f,
                ..cfg(false)
            }),
            "teacher fraction {f}"
        );
    }
    assert!(refused(SacRunConfig {
        teacher_fraction: 0.5,
        teacher_samples: 0,
        bc_updates: 0,
        actor_bc_kappa: None,
        ..cfg(false)
    }));
    assert!(refused(SacRunConfig {
        start_from: Some("start.safetensors".into()),
        ..cfg(false) // clones 30 steps
    }));
    assert!(!refused(SacRunConfig {
        start_from: Some("start.safetensors".into()),
        bc_updates: 0,
        ..cfg(false)
    }));
}

/// TRN-088: a minibatch with a teacher share f draws round(f·B) indices from the teacher's
/// transitions and the rest from the online ones; f = 0, or a buffer holding one kind only,
/// is the uniform draw.
#[test]
fn trn_088_the_teacher_share_splits_the_minibatch() {
    let idx = draw_minibatch(&mut TrainRng::keyed(3), 100, 1000, 64, 0.5);
    assert_eq!(idx.len(), 64);
    assert_eq!(idx.iter().filter(|&&i| i < 100).count(), 32);
    assert!(idx.iter().all(|&i| i < 1000));
    let idx = draw_minibatch(&mut TrainRng::keyed(3), 100, 1000, 10, 0.25);
    assert_eq!(idx.iter().filter(|&&i| i < 100).count(), 3); // round(2.5) = 3
    for (n_teacher, f) in [(100, 0.0), (1000, 0.5), (0, 0.5)] {
        assert_eq!(
            draw_minibatch(&mut TrainRng::keyed(3), n_teacher, 1000, 64, f),
            Replay::<()>::draw(&mut TrainRng::keyed(3), 1000, 64),
            "{n_teacher} {f}"
        );
    }
    // Uniform over everything, a teacher index turns up about a tenth of the time; with the
    // share, half.
    let uniform = draw_minibatch(&mut TrainRng::keyed(4), 100, 1000, 4000, 0.0);
    let share = uniform.iter().filter(|&&i| i < 100).count();
    assert!((300..500).contains(&share), "{share}");
}

/// TRN-088: the share changes the run (it is read), and a run with it is deterministic.
#[test]
fn trn_088_a_run_with_a_teacher_share_is_deterministic_and_differs() {
    let c = SacRunConfig {
        teacher_fraction: 0.5,
        ..cfg(true)
    };
    let a = run(c.clone());
    let b = run(c);
    assert_eq!(bits(a.learner.nets.store()), bits(b.learner.nets.store()));
    let uniform = run(cfg(true));
    assert_ne!(
        bits(a.learner.nets.store()),
        bits(uniform.learner.nets.store())
    );
}
