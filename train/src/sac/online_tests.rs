//! The online phase's options on the toy task: the feature cache (the toy's "encoder" is the
//! identity, so a cached run must equal the plain one), the teacher's share of a minibatch, a
//! run from given networks, and the advantage-weighted actor.

use super::core::{ActorTerm, Awr, SacHyper, SacLearner, UpdateParts};
use super::nets::{SacNets, ToyNets};
use super::replay::Replay;
use super::replay::Transition;
use super::tests::param_bits as bits;
use super::toy_env::ToySacEnv;
use super::trainer::{draw_minibatch, SacRunConfig, SacTrainer};
use crate::rng::TrainRng;
use crate::toy::{TOY_ACTION_DIM, TOY_OBS_DIM};
use models::candle_core::{Device, Tensor};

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
        actor_awr: None,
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

/// 64 toy transitions with random states and a smooth law of them as actions.
fn random_replay() -> Replay<Vec<f32>> {
    let mut rng = TrainRng::keyed(11);
    let mut r = Replay::new(64);
    for _ in 0..64 {
        let o = vec![rng.normal(), rng.normal()];
        r.push(Transition {
            obs: o.clone(),
            action: vec![0.9 * (0.8 * o[0] - 0.5 * o[1]).tanh()],
            reward: -o[0] * o[0],
            terminated: false,
            next_obs: vec![o[0] * 0.9, o[1] * 0.9],
            teacher: false,
            features: None,
        });
    }
    r
}

/// A toy learner; `other_critic` scales its critics by 3.
fn learner(other_critic: bool) -> SacLearner<ToyNets> {
    let nets = ToyNets::new(2, 1, 16, 7).unwrap();
    if other_critic {
        for (k, v) in nets.store().vars() {
            if k.starts_with("sac.q") {
                v.set(&(v.as_tensor() * 3.0).unwrap()).unwrap();
            }
        }
    }
    let hyper = SacHyper {
        lr_actor: 1e-2,
        ..SacHyper::standard(1)
    };
    SacLearner::new(nets, hyper).unwrap()
}

fn under(l: &SacLearner<ToyNets>, prefix: &str) -> Vec<(String, Vec<u32>)> {
    bits(l.nets.store())
        .into_iter()
        .filter(|(k, _)| k.starts_with(prefix))
        .collect()
}

/// TRN-090: the advantage-weighted actor loss equals the one worked on the host from the
/// critic it read (min(exp(A/λ), 20) per transition, A = min Q(z, a) − min Q(z, tanh μ(z)),
/// times the component weight and the squared error); with λ so large that every weight is 1
/// the actor's step does not depend on the critic, with λ = 0.1 it does; α and the log-std
/// head do not move; repeated steps fit the buffer's actions.
#[test]
fn trn_090_the_advantage_weighted_actor_matches_its_formula_and_reads_the_critic() {
    let replay = random_replay();
    let dev = Device::Cpu;
    let w = Tensor::new(&[[2.0f32]], &dev).unwrap();
    let idx: Vec<usize> = (0..64).collect();
    let b = replay.batch(&learner(false).nets, &idx, &dev).unwrap();
    let step = |l: &mut SacLearner<ToyNets>, lambda: f64| {
        let awr = ActorTerm::Awr(Awr {
            lambda,
            weights: w.clone(),
        });
        l.update(&b, &mut TrainRng::keyed(5), UpdateParts::All, awr)
            .unwrap()
    };

    // By hand: the critic step alone (same noise), then the formula over the actor as it was.
    let lambda = 0.1;
    let mut moved = learner(false);
    let loss = step(&mut moved, lambda).actor_loss;
    let mut critic_only = learner(false);
    critic_only
        .update(
            &b,
            &mut TrainRng::keyed(5),
            UpdateParts::CriticOnly,
            ActorTerm::Sac,
        )
        .unwrap();
    let n = &critic_only.nets;
    let col = |t: Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let mean = n.actor().mean_action(&b.obs).unwrap();
    let (q1b, q2b) = n.q(&b.obs, &b.action).unwrap();
    let (q1m, q2m) = n.q(&b.obs, &mean).unwrap();
    let (q1b, q2b, q1m, q2m) = (col(q1b), col(q2b), col(q1m), col(q2m));
    let (mean, act) = (col(mean), col(b.action.clone()));
    let mut hand = 0.0f64;
    for i in 0..64 {
        let adv = f64::from(q1b[i].min(q2b[i])) - f64::from(q1m[i].min(q2m[i]));
        let wt = (adv / lambda).exp().min(20.0);
        hand += wt * 2.0 * (f64::from(mean[i]) - f64::from(act[i])).powi(2);
    }
    hand /= 64.0;
    assert!(
        (f64::from(loss) - hand).abs() < 1e-5 * hand.max(1.0),
        "{loss} vs {hand}"
    );
    assert!(hand > 0.0);

    // All weights 1: the step is the regression alone, whatever the critic.
    let (mut a, mut c) = (learner(false), learner(true));
    step(&mut a, 1e12);
    step(&mut c, 1e12);
    assert_eq!(under(&a, "sac.actor."), under(&c, "sac.actor."));
    let (mut a, mut c) = (learner(false), learner(true));
    step(&mut a, lambda);
    step(&mut c, lambda);
    assert_ne!(under(&a, "sac.actor."), under(&c, "sac.actor."));

    let mut l = learner(false);
    let (head, alpha) = (under(&l, "sac.actor.log_std."), l.alpha().unwrap());
    let first = step(&mut l, 1e12).actor_loss;
    let mut last = first;
    for _ in 0..100 {
        last = step(&mut l, 1e12).actor_loss;
    }
    assert_eq!(head, under(&l, "sac.actor.log_std."));
    assert_eq!(alpha.to_bits(), l.alpha().unwrap().to_bits());
    assert!(last < first / 3.0, "{first} -> {last}");
}

/// TRN-090: a run with the advantage-weighted actor is deterministic and differs from SAC's;
/// a λ that is not finite and positive, one beside the TD3+BC term, or one without teacher
/// samples, is refused.
#[test]
fn trn_090_an_advantage_weighted_run_is_deterministic_and_bad_settings_are_refused() {
    let c = SacRunConfig {
        actor_bc_kappa: None,
        actor_awr: Some(1.0),
        ..cfg(true)
    };
    let a = run(c.clone());
    let b = run(c.clone());
    assert_eq!(bits(a.learner.nets.store()), bits(b.learner.nets.store()));
    let sac = run(SacRunConfig {
        actor_bc_kappa: None,
        ..cfg(true)
    });
    assert_ne!(bits(a.learner.nets.store()), bits(sac.learner.nets.store()));
    for l in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(trainer(SacRunConfig {
            actor_awr: Some(l),
            ..c.clone()
        })
        .is_err());
    }
    assert!(trainer(SacRunConfig {
        actor_bc_kappa: Some(1.0),
        ..c.clone()
    })
    .is_err());
    assert!(trainer(SacRunConfig {
        teacher_samples: 0,
        bc_updates: 0,
        ..c
    })
    .is_err());
}
