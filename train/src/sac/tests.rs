use models::candle_core::{Device, Tensor};
use models::params::ParamStore;
use models::sac::SquashedGaussianActor;

use super::core::{ActorTerm, BcLoss, SacHyper, SacLearner, UpdateParts};
use super::dagger::SacDagger;
use super::nets::{SacNets, ToyNets};
use super::replay::{Replay, Transition};
use super::toy_env::ToySacEnv;
use super::trainer::{EnvStep, SacEnv, SacRunConfig, SacTrainer};
use crate::rng::TrainRng;
use crate::toy::{evaluate, TOY_ACTION_DIM, TOY_OBS_DIM};

fn vals(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

fn toy_cfg(seed: u64) -> SacRunConfig {
    SacRunConfig {
        seed,
        teacher_samples: 0,
        bc_updates: 0,
        bc_batch: 64,
        bc_loss: BcLoss::default(),
        dagger: SacDagger::default(),
        actor_bc_kappa: None,
        actor_bc_labels: false,
        critic_warmup_updates: 0,
        timesteps: 3000,
        update_every: 1,
        updates_per_round: 1,
        batch_size: 64,
        replay_capacity: 100_000,
        learning_starts: 200,
        log_every: 500,
        hyper: SacHyper {
            lr_actor: 1e-3,
            lr_critic: 1e-3,
            lr_alpha: 1e-3,
            ..SacHyper::standard(TOY_ACTION_DIM)
        },
        cache_features: false,
        teacher_fraction: 0.0,
        actor_awr: None,
        start_from: None,
    }
}

fn toy_trainer(cfg: SacRunConfig) -> SacTrainer<ToySacEnv, ToyNets> {
    let nets = ToyNets::new(TOY_OBS_DIM, TOY_ACTION_DIM, 32, cfg.seed).unwrap();
    SacTrainer::new(cfg, ToySacEnv::default(), nets).unwrap()
}

fn toy_return(nets: &ToyNets) -> f32 {
    evaluate(
        |o| nets.mean_action(&o).map(|a| a[0]).unwrap_or(f32::NAN),
        32,
        9_000,
    )
}

pub(super) fn param_bits(store: &ParamStore) -> Vec<(String, Vec<u32>)> {
    store
        .vars()
        .iter()
        .map(|(k, v)| {
            (
                k.clone(),
                vals(v.as_tensor()).iter().map(|x| x.to_bits()).collect(),
            )
        })
        .collect()
}

#[test]
fn trn_050_squashed_log_prob_matches_hand_computed() {
    // All weights zero, so μ and the raw log-std are the biases: μ = 0.5, raw = 0 → log σ is
    // the middle of [−5, 2], −1.5. With ε = 1: u = 0.5 + e^−1.5, a = tanh u.
    let mut store = ParamStore::new(1);
    let actor = SquashedGaussianActor::with_dims(&mut store, "a", [2, 4, 1], [-5.0, 2.0]).unwrap();
    for (name, var) in store.vars() {
        let z = var.as_tensor().zeros_like().unwrap();
        let v = if name == "a.mean.bias" {
            (z + 0.5).unwrap()
        } else {
            z
        };
        var.set(&v).unwrap();
    }
    let z = Tensor::new(&[[0.3f32, -0.7]], &Device::Cpu).unwrap();
    let eps = Tensor::new(&[[1.0f32]], &Device::Cpu).unwrap();
    let (a, lp) = actor.sample(&z, &eps).unwrap();
    let log_std = -1.5f64;
    let u = 0.5 + log_std.exp();
    let a_hand = u.tanh();
    let lp_hand = -0.5 * 1.0
        - log_std
        - 0.5 * (2.0 * std::f64::consts::PI).ln()
        - (1.0 - a_hand * a_hand + 1e-6).ln();
    // By hand: u = 0.7231302, a = tanh u = 0.6188, log π = −½ + 1.5 − ½ ln 2π − ln(1 − a²) = 0.5639.
    assert!((f64::from(vals(&a)[0]) - a_hand).abs() < 1e-6, "{a_hand}");
    assert!(
        (f64::from(vals(&lp)[0]) - lp_hand).abs() < 1e-5,
        "{} vs {lp_hand}",
        vals(&lp)[0]
    );
    assert!((lp_hand - 0.5639).abs() < 1e-4, "{lp_hand}");
    // Scoring the sampled action gives the same density (the BC path inverts the squash).
    let lp2 = actor.log_prob(&z, &a).unwrap();
    assert!((vals(&lp2)[0] - vals(&lp)[0]).abs() < 1e-4);
}

#[test]
fn trn_051_target_soft_update_is_exact() {
    let nets = ToyNets::new(2, 1, 8, 3).unwrap();
    let s = nets.store();
    // Move the online critics away from their targets first.
    for (name, var) in s.vars() {
        if name.starts_with("sac.q1.") || name.starts_with("sac.q2.") {
            var.set(&(var.as_tensor() + 0.25).unwrap()).unwrap();
        }
    }
    let before: std::collections::BTreeMap<String, Vec<f32>> = s
        .vars()
        .iter()
        .map(|(k, v)| (k.clone(), vals(v.as_tensor())))
        .collect();
    let tau = 0.005f64;
    nets.update_targets(tau).unwrap();
    let mut checked = 0;
    for (name, var) in s.vars() {
        let now = vals(var.as_tensor());
        let Some(rest) = name
            .strip_prefix("sac.q1_target.")
            .map(|r| ("sac.q1.", r))
            .or_else(|| name.strip_prefix("sac.q2_target.").map(|r| ("sac.q2.", r)))
        else {
            assert_eq!(
                now, before[name],
                "{name} is not a target and must not move"
            );
            continue;
        };
        let src = &before[&format!("{}{}", rest.0, rest.1)];
        for ((n, t), o) in now.iter().zip(&before[name]).zip(src) {
            let want = t * (1.0 - tau) as f32 + o * tau as f32;
            assert_eq!(n.to_bits(), want.to_bits(), "{name}");
            checked += 1;
        }
    }
    assert!(checked > 0);
    // SAC-CNN: the target encoder follows the encoder the same way.
    let sac =
        models::sac::SacNetworks::new(&models::config::SacConfig::new(models::Preset::Small), 4)
            .unwrap();
    let st = SacNets::store(&sac);
    let w = &st.vars()["cnn.fc.weight"];
    w.set(&(w.as_tensor() + 1.0).unwrap()).unwrap();
    let (t0, s0) = (
        vals(st.vars()["cnn_target.fc.weight"].as_tensor()),
        vals(w.as_tensor()),
    );
    SacNets::update_targets(&sac, tau).unwrap();
    let t1 = vals(st.vars()["cnn_target.fc.weight"].as_tensor());
    for ((n, t), o) in t1.iter().zip(&t0).zip(&s0) {
        assert_eq!(
            n.to_bits(),
            (t * (1.0 - tau) as f32 + o * tau as f32).to_bits()
        );
    }
}

fn toy_replay(n: usize) -> Replay<Vec<f32>> {
    let mut rng = TrainRng::keyed(5);
    let mut r = Replay::new(n);
    for _ in 0..n {
        let o = vec![rng.normal(), rng.normal()];
        r.push(Transition {
            obs: o.clone(),
            action: vec![rng.next_f32() * 2.0 - 1.0],
            reward: -o[0] * o[0],
            terminated: false,
            next_obs: vec![o[0] * 0.9, o[1] * 0.9],
            teacher: false,
            features: None,
        });
    }
    r
}

#[test]
fn trn_052_entropy_temperature_moves_toward_the_target() {
    let replay = toy_replay(256);
    for (target, rises) in [(5.0, true), (-20.0, false)] {
        let nets = ToyNets::new(2, 1, 16, 7).unwrap();
        let hyper = SacHyper {
            target_entropy: target,
            lr_alpha: 1e-2,
            ..SacHyper::standard(1)
        };
        let mut l = SacLearner::new(nets, hyper).unwrap();
        let a0 = l.alpha().unwrap();
        let mut rng = TrainRng::keyed(1);
        let mut last = a0;
        for _ in 0..20 {
            let idx = Replay::<Vec<f32>>::draw(&mut rng, replay.len(), 32);
            let b = replay.batch(&l.nets, &idx, &Device::Cpu).unwrap();
            let s = l
                .update(&b, &mut rng, UpdateParts::All, ActorTerm::Sac)
                .unwrap();
            // Entropy above the target lowers α, below raises it, every single step.
            assert_eq!(
                s.alpha > last,
                rises,
                "target {target}: {last} -> {}",
                s.alpha
            );
            last = s.alpha;
        }
        assert!(
            (last > a0 * 1.1) == rises && (last < a0 / 1.1) != rises,
            "{a0} -> {last}"
        );
    }
}

#[test]
fn trn_053_sac_improves_the_toy_return_by_a_clear_margin() {
    let mut tr = toy_trainer(toy_cfg(11));
    let before = toy_return(&tr.learner.nets);
    tr.run(&mut |_| {}).unwrap();
    let after = toy_return(&tr.learner.nets);
    // trn_001: doing nothing scores −16.6, a PD law −2.6.
    assert!(after > before + 5.0, "before {before}, after {after}");
    assert!(after > -8.0, "after {after}");
    let rows = tr.rows();
    assert_eq!(rows.len(), 6);
    assert!(rows
        .iter()
        .all(|r| r.value_loss.is_some_and(f32::is_finite)));
}

fn warm_cfg() -> SacRunConfig {
    SacRunConfig {
        teacher_samples: 150,
        bc_updates: 30,
        critic_warmup_updates: 20,
        timesteps: 400,
        update_every: 2,
        updates_per_round: 2,
        batch_size: 32,
        replay_capacity: 500, // small enough that eviction happens and must replay exactly
        learning_starts: 0,
        log_every: 50,
        ..toy_cfg(21)
    }
}

#[test]
fn trn_054_resume_equals_an_uninterrupted_run_bit_for_bit() {
    let mut straight = toy_trainer(warm_cfg());
    straight.run(&mut |_| {}).unwrap();

    let dir = std::env::temp_dir().join(format!("aeronav-sac-resume-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("ckpt.safetensors");
    let mut first = toy_trainer(warm_cfg());
    first.run_until(173, &mut |_| {}).unwrap(); // mid-episode, mid-update-round
    first.save_checkpoint(&path).unwrap();
    drop(first);
    let nets = ToyNets::new(TOY_OBS_DIM, TOY_ACTION_DIM, 32, 999).unwrap(); // other init: all loaded
    let mut resumed = SacTrainer::resume(warm_cfg(), ToySacEnv::default(), nets, &path).unwrap();
    assert_eq!(resumed.timesteps(), 173);
    resumed.run(&mut |_| {}).unwrap();
    std::fs::remove_dir_all(&dir).ok();

    assert_eq!(
        param_bits(straight.learner.nets.store()),
        param_bits(resumed.learner.nets.store())
    );
    assert_eq!(
        straight.learner.alpha().unwrap().to_bits(),
        resumed.learner.alpha().unwrap().to_bits()
    );
    assert_eq!(straight.rows().len(), resumed.rows().len());
    for (a, b) in straight.rows().iter().zip(resumed.rows()) {
        assert!(a.same_as(b), "{a:?} vs {b:?}");
    }
    // A changed config is refused.
    let mut other = warm_cfg();
    other.batch_size = 16;
    let mut p2 = toy_trainer(warm_cfg());
    p2.run_until(10, &mut |_| {}).unwrap();
    let path2 = std::env::temp_dir().join(format!(
        "aeronav-sac-cfg-{}.safetensors",
        std::process::id()
    ));
    p2.save_checkpoint(&path2).unwrap();
    let nets = ToyNets::new(TOY_OBS_DIM, TOY_ACTION_DIM, 32, 1).unwrap();
    assert!(SacTrainer::resume(other, ToySacEnv::default(), nets, &path2).is_err());
    std::fs::remove_file(&path2).ok();
}

/// The toy task under a name, as the plant names its teacher's approach.
struct NamedToy {
    inner: ToySacEnv,
    id: &'static str,
    legacy: &'static str,
}

fn named(id: &'static str, legacy: &'static str) -> NamedToy {
    NamedToy {
        inner: ToySacEnv::default(),
        id,
        legacy,
    }
}

impl SacEnv for NamedToy {
    type Obs = Vec<f32>;
    fn reset(&mut self, seed: u64, timesteps: u64) -> crate::error::Result<Vec<f32>> {
        self.inner.reset(seed, timesteps)
    }
    fn step(&mut self, action: &[f32]) -> crate::error::Result<EnvStep<Vec<f32>>> {
        self.inner.step(action)
    }
    fn teacher_action(&mut self) -> crate::error::Result<Vec<f32>> {
        self.inner.teacher_action()
    }
    fn identity(&self) -> String {
        self.id.into()
    }
    fn legacy_identity(&self) -> String {
        self.legacy.into()
    }
}

#[test]
fn trn_057_resume_refuses_another_environment() {
    let nets = || ToyNets::new(TOY_OBS_DIM, TOY_ACTION_DIM, 32, 3).unwrap();
    let dir = std::env::temp_dir().join(format!("aeronav-sac-envid-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("ckpt.safetensors");
    let mut tr = SacTrainer::new(
        warm_cfg(),
        named("teacher_approach=exponential", ""),
        nets(),
    )
    .unwrap();
    tr.run_until(10, &mut |_| {}).unwrap();
    tr.save_checkpoint(&path).unwrap();

    let other = named("teacher_approach=constant-deceleration", "");
    let err = SacTrainer::resume(warm_cfg(), other, nets(), &path)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("teacher_approach=exponential"), "{err}");
    assert!(
        err.contains("teacher_approach=constant-deceleration"),
        "{err}"
    );
    let same = named("teacher_approach=exponential", "");
    let tr = SacTrainer::resume(warm_cfg(), same, nets(), &path).unwrap();
    assert_eq!(tr.timesteps(), 10);

    // A checkpoint written before the record reads as the environment's legacy identity.
    let mut map = models::candle_core::safetensors::load(&path, &Device::Cpu).unwrap();
    assert!(map.remove("env_identity").is_some());
    let legacy = dir.join("legacy.safetensors");
    models::candle_core::safetensors::save(&map, &legacy).unwrap();
    let env = named(
        "teacher_approach=exponential",
        "teacher_approach=exponential",
    );
    assert!(SacTrainer::resume(warm_cfg(), env, nets(), &legacy).is_ok());
    let env = named(
        "teacher_approach=constant-deceleration",
        "teacher_approach=exponential",
    );
    assert!(SacTrainer::resume(warm_cfg(), env, nets(), &legacy).is_err());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn trn_057_the_plant_names_its_teacher_approach() {
    use crate::teacher::Approach;
    use gnc::nav::NavConfig;
    use sim_harness::config::EnvConfig;
    let env = super::plant_env::PlantSacEnv::new(
        EnvConfig::train(),
        NavConfig::default(),
        Approach::ConstantDeceleration,
    )
    .unwrap();
    assert_eq!(env.identity(), "teacher_approach=constant-deceleration");
    assert_eq!(env.legacy_identity(), "teacher_approach=exponential");
}

#[test]
fn trn_055_same_seed_same_run_other_seed_other_run() {
    let run = |seed: u64| {
        let mut cfg = warm_cfg();
        cfg.seed = seed;
        cfg.timesteps = 120;
        let mut t = toy_trainer(cfg);
        t.run(&mut |_| {}).unwrap();
        (param_bits(t.learner.nets.store()), t.rows().to_vec())
    };
    let (a, ra) = run(3);
    let (b, rb) = run(3);
    let (c, _) = run(4);
    assert_eq!(a, b);
    assert!(ra.iter().zip(&rb).all(|(x, y)| x.same_as(y)));
    assert_ne!(a, c);
}

/// Behaviour cloning alone by `loss`: 500 teacher steps, 300 BC steps, nothing after.
fn clone_only_cfg(loss: BcLoss) -> SacRunConfig {
    SacRunConfig {
        bc_loss: loss,
        bc_updates: 300,
        timesteps: 0,
        critic_warmup_updates: 0,
        teacher_samples: 500,
        ..warm_cfg()
    }
}

#[test]
fn trn_056_behaviour_cloning_fits_the_teacher() {
    let mut t = toy_trainer(clone_only_cfg(BcLoss::Likelihood));
    let before = toy_return(&t.learner.nets);
    t.run(&mut |_| {}).unwrap();
    let after = toy_return(&t.learner.nets);
    assert!(t.last_bc_loss().is_some());
    // The PD teacher scores −2.6; the clone has to get most of the way from the random start.
    assert!(
        after > -5.0 && after > before + 3.0,
        "before {before}, after {after}"
    );
}

fn dagger_cfg() -> SacDagger {
    SacDagger {
        rounds: 2,
        episodes: 3,
        stride: 3,
        max_steps: 1_000,
        explore_sigma: 0.1,
        bc_epochs: 2,
    }
}

#[test]
fn trn_058_dagger_labels_the_states_the_actor_flies() {
    use super::dagger::{dagger_seed, fly_round};
    let cfg = dagger_cfg();
    let nets = ToyNets::new(TOY_OBS_DIM, TOY_ACTION_DIM, 32, 5).unwrap();
    let learner = SacLearner::new(nets, toy_cfg(5).hyper).unwrap();
    let mut env = ToySacEnv::default();
    let mut rng = TrainRng::keyed(9);
    let mut labelled = Vec::new();
    let stats = fly_round(&mut env, &learner, &cfg, 5, 0, &mut rng, &mut labelled).unwrap();

    // Toy episodes end by truncation at 50 steps: every episode flies them all, and every
    // third decision (0, 3, …, 48) is labelled.
    let steps = u64::from(crate::toy::TOY_EPISODE_STEPS);
    assert_eq!(stats.decisions, cfg.episodes * steps);
    assert_eq!(stats.labels, cfg.episodes * steps.div_ceil(cfg.stride));
    assert_eq!(labelled.len() as u64, stats.labels);
    // Each label is the PD teacher's action at the state it labels.
    for (obs, label) in &labelled {
        let pd = (-2.0 * obs[0] - 2.5 * obs[1]).clamp(-1.0, 1.0);
        assert_eq!(label.as_slice(), &[pd]);
    }
    // The states are the actor's: the teacher flown from the first episode's start goes
    // elsewhere (the untrained actor does not fly the PD law).
    let mut teacher_env = ToySacEnv::default();
    let mut obs = teacher_env.reset(dagger_seed(5, 0, 0), 0).unwrap();
    assert_eq!(obs, labelled[0].0, "both start from the episode's seed");
    for _ in 0..cfg.stride {
        let a = teacher_env.teacher_action().unwrap();
        obs = teacher_env.step(&a).unwrap().obs;
    }
    assert_ne!(obs, labelled[1].0);
    // Episode seeds carry DAgger's bit and differ between episodes and rounds.
    let seeds = [
        dagger_seed(5, 0, 0),
        dagger_seed(5, 0, 1),
        dagger_seed(5, 1, 0),
    ];
    assert!(seeds.iter().all(|s| s & (1 << 60) != 0));
    assert!(seeds[0] != seeds[1] && seeds[0] != seeds[2] && seeds[1] != seeds[2]);
}

#[test]
fn trn_058_dagger_clones_on_the_teacher_transitions_and_the_labels() {
    use super::dagger::aggregate_batch;
    let nets = ToyNets::new(TOY_OBS_DIM, TOY_ACTION_DIM, 8, 1).unwrap();
    let mut replay = Replay::new(10);
    for k in 0..3 {
        let o = vec![k as f32, 0.0];
        replay.push(Transition {
            obs: o.clone(),
            action: vec![0.1 * k as f32],
            reward: 0.0,
            terminated: false,
            next_obs: o,
            teacher: true,
            features: None,
        });
    }
    let labelled = vec![(vec![10.0, 1.0], vec![-0.5]), (vec![11.0, 1.0], vec![0.5])];
    let (obs, action) = aggregate_batch(&nets, &[4, 0, 2, 3], &replay, 3, &labelled).unwrap();
    assert_eq!(vals(&obs), vec![11.0, 1.0, 0.0, 0.0, 2.0, 0.0, 10.0, 1.0]);
    assert_eq!(vals(&action), vec![0.5, 0.0, 0.2, -0.5]);
    assert!(aggregate_batch(&nets, &[5], &replay, 3, &labelled).is_err());
}

#[test]
fn trn_059_a_dagger_run_is_deterministic_resumes_bit_for_bit_and_extends() {
    let cfg = |timesteps: u64| SacRunConfig {
        dagger: dagger_cfg(),
        timesteps,
        ..warm_cfg()
    };
    let mut straight = toy_trainer(cfg(300));
    straight.run(&mut |_| {}).unwrap();
    assert_eq!(straight.dagger_log().len(), 2);
    assert!(straight
        .dagger_log()
        .iter()
        .all(|r| r.bc_updates > 0 && r.labels == 51));
    assert_eq!(straight.bc_samples(), 150 + 2 * 51);

    let dir = std::env::temp_dir().join(format!("aeronav-sac-dagger-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let same = |a: &SacTrainer<ToySacEnv, ToyNets>, b: &SacTrainer<ToySacEnv, ToyNets>| {
        assert_eq!(
            param_bits(a.learner.nets.store()),
            param_bits(b.learner.nets.store())
        );
        assert_eq!(a.dagger_log(), b.dagger_log());
        assert_eq!(a.rows().len(), b.rows().len());
        assert!(a.rows().iter().zip(b.rows()).all(|(x, y)| x.same_as(y)));
    };
    // Stopped mid-flight after DAgger, resumed into networks of another seed.
    let path = dir.join("mid.safetensors");
    let mut first = toy_trainer(cfg(300));
    first.run_until(117, &mut |_| {}).unwrap();
    first.save_checkpoint(&path).unwrap();
    let nets = ToyNets::new(TOY_OBS_DIM, TOY_ACTION_DIM, 32, 77).unwrap();
    let mut resumed = SacTrainer::resume(cfg(300), ToySacEnv::default(), nets, &path).unwrap();
    resumed.run(&mut |_| {}).unwrap();
    same(&straight, &resumed);
    // A finished run (the DAgger clone alone, no online step) extended by `timesteps`.
    let path = dir.join("done.safetensors");
    let mut clone_only = toy_trainer(cfg(0));
    clone_only.run(&mut |_| {}).unwrap();
    clone_only.save_checkpoint(&path).unwrap();
    let nets = ToyNets::new(TOY_OBS_DIM, TOY_ACTION_DIM, 32, 78).unwrap();
    let mut extended = SacTrainer::resume(cfg(300), ToySacEnv::default(), nets, &path).unwrap();
    extended.run(&mut |_| {}).unwrap();
    assert_eq!(extended.timesteps(), 300);
    same(&straight, &extended);
    std::fs::remove_dir_all(&dir).ok();

    // Another seed flies other rounds.
    let mut other = toy_trainer(SacRunConfig { seed: 22, ..cfg(0) });
    other.run(&mut |_| {}).unwrap();
    assert_ne!(other.dagger_log(), clone_only.dagger_log());
}

#[test]
fn trn_059_dagger_schedules_that_cannot_run_are_refused() {
    let nets = || ToyNets::new(TOY_OBS_DIM, TOY_ACTION_DIM, 8, 1).unwrap();
    let refused = |cfg: SacRunConfig| SacTrainer::new(cfg, ToySacEnv::default(), nets()).is_err();
    let with = |d: SacDagger| SacRunConfig {
        dagger: d,
        ..warm_cfg()
    };
    assert!(!refused(with(dagger_cfg())));
    assert!(refused(SacRunConfig {
        bc_updates: 0,
        ..with(dagger_cfg())
    }));
    assert!(refused(with(SacDagger {
        episodes: 0,
        ..dagger_cfg()
    })));
    assert!(refused(with(SacDagger {
        stride: 0,
        ..dagger_cfg()
    })));
    assert!(refused(with(SacDagger {
        explore_sigma: f32::NAN,
        ..dagger_cfg()
    })));
    // No rounds: nothing else is looked at (plain cloning, the old runs' reading).
    assert!(!refused(with(SacDagger::default())));
    assert_eq!(SacDagger::default().rounds, 0);
}

#[test]
fn trn_063_standardized_bc_weighs_each_component_by_its_inverse_label_variance_and_fits() {
    use crate::teacher::inverse_label_variance;
    // Component 0: 0, 2 → variance 1; component 1: 0.1, 0.1 → constant, floored at 1e-3.
    let labels: [&[f32]; 2] = [&[0.0, 0.1], &[2.0, 0.1]];
    let w = inverse_label_variance(labels.iter().copied(), 2);
    assert_eq!(w[0], 1.0);
    assert!((w[1] - 1e3).abs() < 1e-3, "{w:?}");
    assert_eq!(inverse_label_variance(std::iter::empty(), 3), vec![1.0; 3]);

    // The toy's PD teacher cloned by the standardized squared error gets most of the way
    // from the random start (as TRN-056 asks of the likelihood), and moves no σ parameter
    // that only the log-std head owns.
    let mut t = toy_trainer(clone_only_cfg(BcLoss::StandardizedMse));
    let before = toy_return(&t.learner.nets);
    let log_std_head = |t: &SacTrainer<ToySacEnv, ToyNets>| {
        param_bits(t.learner.nets.store())
            .into_iter()
            .filter(|(k, _)| k.contains("log_std"))
            .collect::<Vec<_>>()
    };
    let head_before = log_std_head(&t);
    t.run(&mut |_| {}).unwrap();
    let after = toy_return(&t.learner.nets);
    assert!(
        after > -5.0 && after > before + 3.0,
        "before {before}, after {after}"
    );
    assert!(!head_before.is_empty());
    assert_eq!(head_before, log_std_head(&t));
}

/// `learner`'s actor parameters, bit for bit.
fn actor_bits(l: &SacLearner<ToyNets>) -> Vec<(String, Vec<u32>)> {
    param_bits(l.nets.store())
        .into_iter()
        .filter(|(k, _)| k.starts_with("sac.actor."))
        .collect()
}

#[test]
fn trn_065_the_td3_bc_term_weighs_sac_by_kappa_and_fits_the_teacher() {
    use super::core::ActorBc;
    let replay = toy_replay(256);
    // The "teacher" batch: the toy's PD law at 64 of the replay's states.
    let mut rng = TrainRng::keyed(3);
    let idx = Replay::<Vec<f32>>::draw(&mut rng, replay.len(), 64);
    let pd = |o: &[f32]| (-2.0 * o[0] - 2.5 * o[1]).clamp(-1.0, 1.0);
    let t_obs: Vec<f32> = idx
        .iter()
        .flat_map(|&i| replay.get(i).unwrap().obs.clone())
        .collect();
    let t_act: Vec<f32> = t_obs.chunks_exact(2).map(pd).collect();
    let t_obs = Tensor::from_vec(t_obs, (64, 2), &Device::Cpu).unwrap();
    let t_act = Tensor::from_vec(t_act, (64, 1), &Device::Cpu).unwrap();
    let w = Tensor::new(&[[1.0f32]], &Device::Cpu).unwrap();

    // Two learners with one actor and two different critics, `steps` updates each.
    let run = |kappa: Option<f64>, steps: usize| {
        let learners: Vec<(SacLearner<ToyNets>, Vec<f32>)> = [false, true]
            .into_iter()
            .map(|other_critic| {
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
                let mut l = SacLearner::new(nets, hyper).unwrap();
                let mut rng = TrainRng::keyed(1);
                let mut bc_losses = Vec::new();
                for _ in 0..steps {
                    let idx = Replay::<Vec<f32>>::draw(&mut rng, replay.len(), 32);
                    let b = replay.batch(&l.nets, &idx, &Device::Cpu).unwrap();
                    let bc = kappa.map(|kappa| ActorBc {
                        obs: t_obs.clone(),
                        action: t_act.clone(),
                        weights: w.clone(),
                        kappa,
                    });
                    let s = l
                        .update(
                            &b,
                            &mut rng,
                            UpdateParts::All,
                            bc.map_or(ActorTerm::Sac, ActorTerm::Td3Bc),
                        )
                        .unwrap();
                    assert_eq!(s.actor_bc_loss.is_some(), kappa.is_some());
                    bc_losses.extend(s.actor_bc_loss);
                }
                (l, bc_losses)
            })
            .collect();
        learners
    };
    // κ = 0 is cloning alone: the actor's step cannot depend on the critic.
    let zero = run(Some(0.0), 1);
    assert_eq!(actor_bits(&zero[0].0), actor_bits(&zero[1].0));
    // κ > 0 (and plain SAC) reads the critic: the same step with another critic differs.
    for kappa in [Some(2.5), None] {
        let r = run(kappa, 1);
        assert_ne!(actor_bits(&r[0].0), actor_bits(&r[1].0), "κ {kappa:?}");
    }
    // The cloning term is fitted: 200 steps at κ = 0.1 cut it to under a third.
    let long = run(Some(0.1), 200);
    let l = &long[0].1;
    let (first, last) = (l[0], l[l.len() - 1]);
    assert!(last < first / 3.0, "{first} -> {last}");
}

#[test]
fn trn_065_a_td3_bc_run_resumes_bit_for_bit_and_bad_kappas_are_refused() {
    let cfg = SacRunConfig {
        actor_bc_kappa: Some(2.5),
        ..warm_cfg() // 150 teacher steps, 400 online, capacity 500: the teacher's prefix shrinks
    };
    let mut straight = toy_trainer(cfg.clone());
    straight.run(&mut |_| {}).unwrap();
    let mut plain = toy_trainer(warm_cfg());
    plain.run(&mut |_| {}).unwrap();
    assert_ne!(
        param_bits(straight.learner.nets.store()),
        param_bits(plain.learner.nets.store())
    );

    let path = std::env::temp_dir().join(format!(
        "aeronav-sac-td3bc-{}.safetensors",
        std::process::id()
    ));
    let mut first = toy_trainer(cfg.clone());
    first.run_until(211, &mut |_| {}).unwrap();
    first.save_checkpoint(&path).unwrap();
    drop(first);
    let nets = ToyNets::new(TOY_OBS_DIM, TOY_ACTION_DIM, 32, 5).unwrap();
    let mut resumed = SacTrainer::resume(cfg.clone(), ToySacEnv::default(), nets, &path).unwrap();
    resumed.run(&mut |_| {}).unwrap();
    // The κ is part of the run: resuming without it is refused.
    let nets = ToyNets::new(TOY_OBS_DIM, TOY_ACTION_DIM, 32, 5).unwrap();
    assert!(SacTrainer::resume(warm_cfg(), ToySacEnv::default(), nets, &path).is_err());
    std::fs::remove_file(&path).ok();
    assert_eq!(
        param_bits(straight.learner.nets.store()),
        param_bits(resumed.learner.nets.store())
    );

    let refused = |c: SacRunConfig| {
        let nets = ToyNets::new(TOY_OBS_DIM, TOY_ACTION_DIM, 32, 1).unwrap();
        SacTrainer::new(c, ToySacEnv::default(), nets).is_err()
    };
    for k in [-0.1, f64::NAN, f64::INFINITY] {
        assert!(refused(SacRunConfig {
            actor_bc_kappa: Some(k),
            ..warm_cfg()
        }));
    }
    assert!(refused(SacRunConfig {
        actor_bc_kappa: Some(1.0),
        ..toy_cfg(1) // no teacher samples
    }));
    assert!(!refused(SacRunConfig {
        actor_bc_kappa: Some(0.0),
        ..warm_cfg()
    }));
}

#[test]
fn trn_065_the_td3_bc_term_can_read_daggers_labels_and_such_a_run_does_not_resume() {
    let cfg = |labels: bool| SacRunConfig {
        dagger: dagger_cfg(),
        actor_bc_kappa: Some(2.5),
        actor_bc_labels: labels,
        timesteps: 200,
        ..warm_cfg()
    };
    // The same imitation, then another online phase: the term's data differ.
    let mut teacher_only = toy_trainer(cfg(false));
    teacher_only.run(&mut |_| {}).unwrap();
    let mut with_labels = toy_trainer(cfg(true));
    with_labels.run(&mut |_| {}).unwrap();
    assert_eq!(teacher_only.dagger_log(), with_labels.dagger_log());
    assert_ne!(
        param_bits(teacher_only.learner.nets.store()),
        param_bits(with_labels.learner.nets.store())
    );

    // Its checkpoint after the imitation is written, but resuming it is refused.
    let path = std::env::temp_dir().join(format!(
        "aeronav-sac-td3bc-labels-{}.safetensors",
        std::process::id()
    ));
    let mut first = toy_trainer(cfg(true));
    first.run_until(50, &mut |_| {}).unwrap();
    first.save_checkpoint(&path).unwrap();
    let nets = ToyNets::new(TOY_OBS_DIM, TOY_ACTION_DIM, 32, 5).unwrap();
    let err = SacTrainer::resume(cfg(true), ToySacEnv::default(), nets, &path)
        .err()
        .map(|e| e.to_string());
    std::fs::remove_file(&path).ok();
    assert!(
        err.as_deref().is_some_and(|e| e.contains("cannot resume")),
        "{err:?}"
    );

    // The labels need the term and DAgger.
    let refused = |c: SacRunConfig| {
        let nets = ToyNets::new(TOY_OBS_DIM, TOY_ACTION_DIM, 32, 1).unwrap();
        SacTrainer::new(c, ToySacEnv::default(), nets).is_err()
    };
    assert!(refused(SacRunConfig {
        actor_bc_kappa: None,
        ..cfg(true)
    }));
    assert!(refused(SacRunConfig {
        dagger: SacDagger::default(),
        ..cfg(true)
    }));
}

/// TRN-068: `train-sac --frozen-encoder` keeps the encoder the imitation trained: a SAC update
/// moves the critics (and, with the actor, the actor) but leaves every `cnn.` parameter bit for
/// bit, where without it the critic's TD loss moves the encoder.
#[test]
fn trn_068_a_frozen_encoder_takes_no_sac_step() {
    use super::cnn_nets::{CompactCamera, PlantObs, VEC_FEATURES};
    use super::core::TransitionBatch;
    use models::config::{Preset, SacConfig};
    use models::sac::SacNetworks;
    use std::sync::Arc;

    let cfg = SacConfig::new(Preset::Small);
    let [gx, gy, gz] = cfg.encoder.lidar_grid;
    let [w, h] = cfg.encoder.camera_res;
    let mut rng = TrainRng::keyed(4);
    let obs: Vec<PlantObs> = (0..6)
        .map(|_| {
            let u = rng.normals(gx * gy * gz + w * h);
            let lidar = u[..gx * gy * gz]
                .iter()
                .map(|x| if *x > 1.5 { 3 } else { 0 })
                .collect();
            let pixels: Vec<[f32; 4]> = u[gx * gy * gz..]
                .iter()
                .map(|x| {
                    let c = 0.5 + 0.2 * x;
                    [c, c, c, 20.0 + 5.0 * x]
                })
                .collect();
            PlantObs {
                lidar: Arc::new(lidar),
                camera: Arc::new(CompactCamera::from_pixels(&pixels)),
                vector: [0.1; VEC_FEATURES],
            }
        })
        .collect();
    let bits_under = |nets: &SacNetworks, prefix: &str| -> Vec<(String, Vec<u32>)> {
        param_bits(nets.store())
            .into_iter()
            .filter(|(k, _)| k.starts_with(prefix))
            .collect()
    };
    for frozen in [true, false] {
        let nets = SacNetworks::new(&cfg, 9).unwrap();
        let (enc0, q0, actor0) = (
            bits_under(&nets, "cnn."),
            bits_under(&nets, "sac.q1."),
            bits_under(&nets, "sac.actor."),
        );
        assert!(!enc0.is_empty());
        let hyper = SacHyper {
            frozen_encoder: frozen,
            ..SacHyper::standard(cfg.action_dim)
        };
        let mut l = SacLearner::new(nets, hyper).unwrap();
        let refs: Vec<&PlantObs> = obs.iter().collect();
        let dev = Device::Cpu;
        let batch = TransitionBatch {
            obs: l.nets.batch(&refs[..3]).unwrap(),
            action: Tensor::from_vec(vec![0.2f32; 3 * cfg.action_dim], (3, cfg.action_dim), &dev)
                .unwrap(),
            reward: Tensor::new(&[1.0f32, -2.0, 0.5], &dev).unwrap(),
            not_done: Tensor::new(&[1.0f32, 1.0, 0.0], &dev).unwrap(),
            next_obs: l.nets.batch(&refs[3..]).unwrap(),
        };
        let mut urng = TrainRng::keyed(2);
        l.update(&batch, &mut urng, UpdateParts::All, ActorTerm::Sac)
            .unwrap();
        assert_ne!(bits_under(&l.nets, "sac.q1."), q0, "frozen {frozen}");
        assert_ne!(bits_under(&l.nets, "sac.actor."), actor0, "frozen {frozen}");
        assert_eq!(
            bits_under(&l.nets, "cnn.") == enc0,
            frozen,
            "frozen {frozen}: the encoder moved iff it is not frozen"
        );
    }
}
