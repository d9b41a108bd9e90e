//! PPO core: GAE and the clipped objective against hand-computed values, ratio 1 on
//! the first minibatch, gradient-norm clipping, learning on the toy double integrator, resume,
//! LSTM sequence masking and determinism.

use candle_core::{Device, Tensor, Var};
use models::actor_critic::LstmState;
use train::optim::{clip_scale, global_grad_norm};
use train::ppo::gae::{gae, normalize};
use train::ppo::loss::clipped_surrogate;
use train::ppo::{
    checkpoint, EncoderTraining, EnvStep, PolicyNet, Ppo, PpoConfig, ToyEnv, ToyNet, TrainEnv,
};
use train::toy::{evaluate, TOY_ACTION_DIM, TOY_OBS_DIM};

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() < 1e-5
}

#[test]
fn trn_010_gae_matches_hand_computed() {
    // Two environments interleaved time-major; env 0 ends its episode at t = 1.
    let rewards = [1.0, 0.0, 0.0, 0.0, 2.0, 0.0];
    let values = [0.5, 0.0, 0.2, 0.0, 0.1, 0.0];
    let done = [false, false, true, false, false, false];
    let last = [0.3, 1.0];
    let (adv, ret) = gae(&rewards, &values, &done, &last, 0.9, 0.8);
    // env 0: δ2 = 2 + 0.9·0.3 − 0.1 = 2.17; δ1 = 0 − 0.2 (no bootstrap across the end);
    // A0 = (1 + 0.9·0.2 − 0.5) + 0.72·(−0.2) = 0.536.
    // env 1: δ2 = 0.9, A1 = 0.72·0.9 = 0.648, A0 = 0.72·0.648 = 0.46656.
    let want = [0.536, 0.46656, -0.2, 0.648, 2.17, 0.9];
    for (i, (&a, &w)) in adv.iter().zip(&want).enumerate() {
        assert!(close(a, w), "adv[{i}] = {a}, want {w}");
    }
    for ((r, w), v) in ret.iter().zip(&want).zip(&values) {
        assert!(close(*r, w + v));
    }
    let n = normalize(&[1.0, 2.0, 3.0]);
    assert!(close(n[0], -1.224_744_9) && close(n[1], 0.0) && close(n[2], 1.224_744_9));
}

#[test]
fn trn_011_clipped_objective_matches_hand_computed() {
    let dev = Device::Cpu;
    let new = Tensor::new(&[1.5f32.ln(), 0.5f32.ln(), 1.1f32.ln()], &dev).unwrap();
    let old = Tensor::zeros(3, candle_core::DType::F32, &dev).unwrap();
    let adv = Tensor::new(&[1.0f32, 1.0, -2.0], &dev).unwrap();
    let pl = clipped_surrogate(&new, &old, &adv, 0.2).unwrap();
    // min(r·A, clip(r)·A) = [1.2, 0.5, −2.2] → loss = −mean = 0.5/3.
    let loss = pl.loss.to_scalar::<f32>().unwrap();
    assert!(close(loss, 0.5 / 3.0), "loss {loss}");
    assert!(close(pl.clip_fraction, 2.0 / 3.0));
    let kl = ((0.5 - 1.5f32.ln()) + (-0.5 - 0.5f32.ln()) + (0.1 - 1.1f32.ln())) / 3.0;
    assert!(close(pl.approx_kl, kl), "kl {} want {kl}", pl.approx_kl);
}

fn toy_cfg(seed: u64) -> PpoConfig {
    PpoConfig {
        n_envs: 8,
        n_steps: 50,
        seq_len: 10,
        n_epochs: 4,
        minibatch_size: 100,
        learning_rate: 3e-3,
        total_timesteps: 60_000,
        ..PpoConfig::paper(60_000, seed)
    }
}

fn toy_run(cfg: PpoConfig, lstm: bool, net_seed: u64) -> Ppo<ToyNet, ToyEnv> {
    let net = ToyNet::new(TOY_OBS_DIM, TOY_ACTION_DIM, lstm, net_seed).unwrap();
    let envs = vec![ToyEnv::default(); cfg.n_envs];
    Ppo::new(cfg, net, envs).unwrap()
}

fn toy_return(net: &ToyNet) -> f32 {
    evaluate(
        |o| net.mean_action(&o).map(|a| a[0]).unwrap_or(f32::NAN),
        32,
        900,
    )
}

#[test]
fn trn_012_ratio_is_exactly_one_on_the_first_minibatch() {
    for (lstm, grad_shards) in [(false, 1), (true, 1), (true, 2)] {
        let cfg = PpoConfig {
            grad_shards,
            ..toy_cfg(3)
        };
        let mut ppo = toy_run(cfg, lstm, 3);
        for _ in 0..2 {
            ppo.iterate().unwrap();
            assert_eq!(ppo.last_stats().first_minibatch_max_ratio_dev, 0.0);
        }
    }
}

#[test]
fn trn_013_global_grad_norm_clipping() {
    let a = Var::new(&[3.0f32], &Device::Cpu).unwrap();
    let b = Var::new(&[4.0f32], &Device::Cpu).unwrap();
    // loss = ½(a² + b²): gradients (3, 4), global norm 5.
    let loss = ((a.as_tensor().sqr().unwrap() + b.as_tensor().sqr().unwrap()).unwrap() * 0.5)
        .unwrap()
        .sum_all()
        .unwrap();
    let grads = loss.backward().unwrap();
    let vars = vec![("a".to_string(), a), ("b".to_string(), b)];
    let norm = global_grad_norm(&vars, &grads).unwrap();
    assert!((norm - 5.0).abs() < 1e-9, "norm {norm}");
    let s = clip_scale(norm, 0.5);
    assert!((s * norm - 0.5).abs() < 1e-6);
    assert_eq!(clip_scale(0.3, 0.5), 1.0);
    assert_eq!(clip_scale(f64::NAN, 0.5), 0.0);
}

/// TRN-037: the policy output starts small (the mean head's 0.01 gain: every initial mean action
/// within 0.05 of zero over observations of the toy task's scale, where a gain-1 head would
/// reach ~1), log σ starts at the config's value and is one learned parameter per action
/// dimension that an update moves, and the learning rate anneals linearly to 0 over the run.
#[test]
fn trn_037_small_gain_output_learned_log_std_and_annealed_learning_rate() {
    let mut ppo = toy_run(toy_cfg(9), false, 9);
    for x in [-3.0f32, -1.0, 0.0, 1.0, 3.0] {
        for v in [-2.0f32, 0.0, 2.0] {
            let mu = ppo.net().mean_action(&[x, v]).unwrap();
            assert!(mu.iter().all(|m| m.abs() < 0.05), "μ({x}, {v}) = {mu:?}");
        }
    }
    let log_std = |p: &Ppo<ToyNet, ToyEnv>| -> Vec<f32> {
        p.net().actor().log_std().to_vec1::<f32>().unwrap()
    };
    assert_eq!(log_std(&ppo), vec![-0.5; TOY_ACTION_DIM]);
    let cfg = toy_cfg(9);
    let per_iter = (cfg.n_envs * cfg.n_steps) as f64;
    assert_eq!(ppo.learning_rate(), cfg.learning_rate);
    for k in 1..=3 {
        ppo.iterate().unwrap();
        let want = cfg.learning_rate * (1.0 - k as f64 * per_iter / cfg.total_timesteps as f64);
        assert!(
            (ppo.learning_rate() - want).abs() < 1e-12,
            "after {k} iterations: {} vs {want}",
            ppo.learning_rate()
        );
    }
    assert_ne!(
        log_std(&ppo),
        vec![-0.5; TOY_ACTION_DIM],
        "log σ is learned"
    );
    let flat = PpoConfig {
        anneal_lr: false,
        ..toy_cfg(9)
    };
    let mut p2 = toy_run(flat, false, 9);
    p2.iterate().unwrap();
    assert_eq!(
        p2.learning_rate(),
        cfg.learning_rate,
        "no annealing when off"
    );
}

#[test]
fn trn_014_ppo_improves_the_toy_return() {
    let mut ppo = toy_run(toy_cfg(5), false, 5);
    let before = toy_return(ppo.net());
    while !ppo.finished() {
        ppo.iterate().unwrap();
    }
    let after = toy_return(ppo.net());
    // Idle control scores about −16.6 on this task, a PD law −2.6 (trn_001).
    assert!(
        after > before + 6.0,
        "return before {before}, after {after}"
    );
    assert!(after > -8.0, "return after {after}");
    let rows = ppo.rows();
    assert!(rows
        .iter()
        .all(|r| r.approx_kl.is_finite() && r.clip_fraction >= 0.0));
}

/// Runs `cfg` three iterations straight, and one iteration, a checkpoint and two more from it
/// (on a network of another seed: everything must come from the checkpoint), `attach` applied
/// to each run as it is built or restored; asserts the two equal, every log number and every
/// parameter bit. 16 steps per rollout with 50-step episodes: the checkpoint falls mid-episode.
fn assert_resume_is_bit_for_bit(
    cfg: PpoConfig,
    net_seed: u64,
    tag: &str,
    attach: impl Fn(Ppo<ToyNet, ToyEnv>) -> Ppo<ToyNet, ToyEnv>,
) {
    let mut straight = attach(toy_run(cfg.clone(), true, net_seed));
    for _ in 0..3 {
        straight.iterate().unwrap();
    }
    let dir = std::env::temp_dir().join(format!("aeronav-{tag}-{}", std::process::id()));
    let mut first = attach(toy_run(cfg.clone(), true, net_seed));
    first.iterate().unwrap();
    checkpoint::save(&first, &dir).unwrap();
    drop(first);
    let net = ToyNet::new(TOY_OBS_DIM, TOY_ACTION_DIM, true, 12345).unwrap();
    let mut resumed =
        attach(checkpoint::load(&dir, net, vec![ToyEnv::default(); cfg.n_envs]).unwrap());
    for _ in 0..2 {
        resumed.iterate().unwrap();
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(straight.rows().len(), resumed.rows().len());
    for (a, b) in straight.rows().iter().zip(resumed.rows()) {
        assert!(a.same_numbers(b), "{a:?} vs {b:?}");
    }
    assert_eq!(
        straight.net().params().bits_under("").unwrap(),
        resumed.net().params().bits_under("").unwrap(),
        "parameters differ"
    );
}

/// Short rollouts for the resume tests.
fn resume_cfg(seed: u64) -> PpoConfig {
    PpoConfig {
        n_steps: 16,
        seq_len: 8,
        minibatch_size: 32,
        n_envs: 4,
        total_timesteps: 256,
        ..toy_cfg(seed)
    }
}

#[test]
fn trn_015_resume_equals_uninterrupted_run() {
    let cfg = PpoConfig {
        grad_shards: 2,
        ..resume_cfg(9)
    };
    assert_resume_is_bit_for_bit(cfg, 9, "trn015", |p| p);
}

/// TRN-074: a run with the reward scale and the value path cut from the encoder (or a frozen
/// encoder) resumes bit for bit too: the scale and each environment's running return are in
/// the checkpoint.
#[test]
fn trn_074_a_normalized_return_run_resumes_bit_for_bit() {
    for (training, tag) in [
        (EncoderTraining::PolicyOnly, "trn074p"),
        (EncoderTraining::Frozen, "trn074f"),
    ] {
        let cfg = PpoConfig {
            normalize_returns: true,
            encoder_training: training,
            grad_split_every: 1,
            ..resume_cfg(4)
        };
        assert_resume_is_bit_for_bit(cfg, 4, tag, |p| p);
    }
}

/// The toy task under a name, standing for an environment whose settings a run depends on.
#[derive(Clone)]
struct NamedToy {
    inner: ToyEnv,
    id: &'static str,
    legacy: &'static str,
}

impl TrainEnv for NamedToy {
    type Obs = Vec<f32>;
    fn reset(&mut self, seed: u64, timesteps: u64) -> train::error::Result<Vec<f32>> {
        self.inner.reset(seed, timesteps)
    }
    fn step(&mut self, a: &[f32]) -> train::error::Result<EnvStep<Vec<f32>>> {
        self.inner.step(a)
    }
    fn identity(&self) -> String {
        self.id.into()
    }
    fn legacy_identity(&self) -> String {
        self.legacy.into()
    }
}

#[test]
fn trn_040_resume_refuses_another_environment() {
    let cfg = PpoConfig {
        n_steps: 16,
        seq_len: 8,
        minibatch_size: 32,
        n_envs: 2,
        total_timesteps: 64,
        ..toy_cfg(3)
    };
    let named = |id, legacy| {
        vec![
            NamedToy {
                inner: ToyEnv::default(),
                id,
                legacy,
            };
            2
        ]
    };
    let net = || ToyNet::new(TOY_OBS_DIM, TOY_ACTION_DIM, true, 3).unwrap();
    let dir = std::env::temp_dir().join(format!("aeronav-trn040-{}", std::process::id()));
    let mut run = Ppo::new(cfg, net(), named("start=0.2", "start=0.2")).unwrap();
    run.iterate().unwrap();
    checkpoint::save(&run, &dir).unwrap();
    // Another environment: refused, and the error names both.
    let err = checkpoint::load(&dir, net(), named("start=1", "start=0.2"))
        .err()
        .expect("a resume over another environment must be refused")
        .to_string();
    assert!(
        err.contains("start=0.2") && err.contains("start=1"),
        "{err}"
    );
    // The same one resumes.
    let same = checkpoint::load(&dir, net(), named("start=0.2", "start=0.2")).unwrap();
    assert_eq!(same.rows().len(), run.rows().len());
    // A checkpoint from before the record reads as the environment's legacy identity.
    let sp = dir.join("state.json");
    let mut state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&sp).unwrap()).unwrap();
    let map = state.as_object_mut().unwrap();
    assert_eq!(map.remove("env_identity"), Some("start=0.2".into()));
    std::fs::write(&sp, serde_json::to_string(&state).unwrap()).unwrap();
    assert!(checkpoint::load(&dir, net(), named("start=0.2", "start=0.2")).is_ok());
    assert!(checkpoint::load(&dir, net(), named("start=1", "start=0.2")).is_err());
    assert!(checkpoint::load(&dir, net(), named("start=0.2", "start=1")).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn trn_016_lstm_sequence_resets_at_episode_starts() {
    let net = ToyNet::new(TOY_OBS_DIM, TOY_ACTION_DIM, true, 4).unwrap();
    let dev = Device::Cpu;
    let z: Vec<f32> = (0..12).map(|i| (i as f32 * 0.37).sin()).collect();
    let z = Tensor::from_vec(z, (6, TOY_OBS_DIM), &dev).unwrap();
    let starts = Tensor::new(&[[0.0f32], [0.0], [0.0], [1.0], [0.0], [0.0]], &dev).unwrap();
    let junk = LstmState {
        h: Tensor::full(0.7f32, (1, 16), &dev).unwrap(),
        c: Tensor::full(-0.4f32, (1, 16), &dev).unwrap(),
    };
    // The toy critic reads z alone: the observations only matter to an asymmetric critic.
    let (v, _) = net.value_sequence(&z, &[], 6, 1, &starts, &junk).unwrap();
    let v: Vec<f32> = v.to_vec1().unwrap();
    let tail = z.narrow(0, 3, 3).unwrap();
    let fresh_starts = Tensor::new(&[[1.0f32], [0.0], [0.0]], &dev).unwrap();
    let zeros = LstmState::zeros(1, 16, &dev).unwrap();
    let (w, _) = net
        .value_sequence(&tail, &[], 3, 1, &fresh_starts, &zeros)
        .unwrap();
    let w: Vec<f32> = w.to_vec1().unwrap();
    // After the start nothing of the earlier episode (inputs or initial state) leaks in.
    for (k, (a, b)) in v[3..].iter().zip(&w).enumerate() {
        assert_eq!(a.to_bits(), b.to_bits(), "step {k}");
    }
    // Before it the carried state matters.
    let (u, _) = net
        .value_sequence(
            &z,
            &[],
            6,
            1,
            &Tensor::zeros((6, 1), candle_core::DType::F32, &dev).unwrap(),
            &zeros,
        )
        .unwrap();
    let u: Vec<f32> = u.to_vec1().unwrap();
    assert_ne!(u[0].to_bits(), v[0].to_bits());
    assert_ne!(u[4].to_bits(), v[4].to_bits());
}

#[test]
fn trn_017_training_is_deterministic() {
    let cfg = PpoConfig {
        total_timesteps: 800,
        ..toy_cfg(21)
    };
    let run = |c: PpoConfig| {
        let mut p = toy_run(c, true, 21);
        for _ in 0..2 {
            p.iterate().unwrap();
        }
        p
    };
    let (a, b) = (run(cfg.clone()), run(cfg.clone()));
    for (x, y) in a.rows().iter().zip(b.rows()) {
        assert!(x.same_numbers(y));
    }
    // The same with each minibatch's gradient in two shards on rayon's threads.
    let sharded = PpoConfig {
        grad_shards: 2,
        ..cfg.clone()
    };
    let (c, d) = (run(sharded.clone()), run(sharded.clone()));
    for (x, y) in c.rows().iter().zip(d.rows()) {
        assert!(x.same_numbers(y));
    }
    // ... and on any thread count: the shards are the config's, not the machine's.
    let on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| run(sharded.clone()))
    };
    let (one, three) = (on(1), on(3));
    for (x, y) in one
        .rows()
        .iter()
        .zip(three.rows())
        .chain(one.rows().iter().zip(c.rows()))
    {
        assert!(x.same_numbers(y), "{x:?} vs {y:?}");
    }
    assert_eq!(
        one.net().params().bits_under("").unwrap(),
        three.net().params().bits_under("").unwrap(),
        "parameters differ between 1 and 3 threads"
    );
    let other = run(PpoConfig { seed: 22, ..cfg });
    assert!(!a.rows()[1].same_numbers(&other.rows()[1]));
}

/// TRN-031: the critic's warm-up rollouts train the critic alone — every actor parameter bit for
/// bit unchanged, every critic parameter moved — and count their steps; the first update after
/// them moves the actor.
#[test]
fn trn_031_critic_warmup_trains_the_critic_alone() {
    let cfg = PpoConfig {
        critic_warmup_iters: 2,
        total_timesteps: 1200,
        ..toy_cfg(31)
    };
    let mut ppo = toy_run(cfg.clone(), true, 31);
    let snapshot = |p: &Ppo<ToyNet, ToyEnv>, prefix: &str| -> Vec<u32> {
        p.net().params().bits_under(prefix).unwrap()
    };
    let (actor0, critic0) = (snapshot(&ppo, "actor."), snapshot(&ppo, "critic."));
    assert!(!actor0.is_empty() && !critic0.is_empty());
    for i in 1..=2u64 {
        ppo.iterate().unwrap();
        assert_eq!(
            snapshot(&ppo, "actor."),
            actor0,
            "warm-up {i} moved the actor"
        );
        assert_eq!(ppo.timesteps(), i * cfg.rollout_len() as u64);
    }
    let critic1 = snapshot(&ppo, "critic.");
    assert_eq!(critic1.len(), critic0.len());
    assert!(critic1.iter().zip(&critic0).filter(|(a, b)| a != b).count() > critic0.len() / 2);
    ppo.iterate().unwrap();
    assert_ne!(
        snapshot(&ppo, "actor."),
        actor0,
        "the update after the warm-up"
    );
}

/// Two 2-D policies over two states, [μ, ln σ, μ₀, ln σ₀]: on the first state the means differ
/// by 1 in component 0; σ is 2 in component 1 and 1 elsewhere.
fn kl_pair() -> [Tensor; 4] {
    let dev = Device::Cpu;
    [
        Tensor::new(&[[1.0f32, 0.0], [0.0, 0.0]], &dev).unwrap(),
        Tensor::new(&[0.0f32, 2.0f32.ln()], &dev).unwrap(),
        Tensor::new(&[[0.0f32, 0.0], [0.0, 0.0]], &dev).unwrap(),
        Tensor::new(&[0.0f32, 0.0], &dev).unwrap(),
    ]
}

/// TRN-066: the KL of two diagonal Gaussians with state-independent log-stds, against values
/// worked out by hand.
#[test]
fn trn_066_gaussian_kl_matches_hand_computed() {
    use train::ppo::loss::gaussian_kl;
    let [mean, log_std, mean0, log_std0] = kl_pair();
    let kl: Vec<f32> = gaussian_kl(&mean, &log_std, &mean0, &log_std0)
        .unwrap()
        .to_vec1()
        .unwrap();
    // Dimension 0: σ = σ₀ = 1, μ − μ₀ = 1: (1 + 1)/2 − ½ = ½. Dimension 1: σ = 2, σ₀ = 1, same
    // mean: −ln 2 + 4/2 − ½ = 1.5 − ln 2.
    let d1 = 1.5 - 2.0f32.ln();
    assert!(close(kl[0], 0.5 + d1) && close(kl[1], d1), "{kl:?}");
    // The same policy: exactly zero, whatever the means and σ.
    let zero: Vec<f32> = gaussian_kl(&mean, &log_std, &mean, &log_std)
        .unwrap()
        .to_vec1()
        .unwrap();
    assert_eq!(zero, vec![0.0, 0.0]);
}

/// The largest |μ − μ₀| of two toy networks over a grid of states.
fn mean_gap(a: &ToyNet, b: &ToyNet) -> f32 {
    let mut gap = 0.0f32;
    for i in -4..=4 {
        for j in -4..=4 {
            let o = [i as f32 * 0.5, j as f32 * 0.5];
            let (x, y) = (a.mean_action(&o).unwrap(), b.mean_action(&o).unwrap());
            gap = gap.max((x[0] - y[0]).abs());
        }
    }
    gap
}

/// TRN-066: `kl_to_start` penalizes KL(π_θ ‖ π₀) toward the frozen start: zero on the first
/// update's first minibatch, and a strong β keeps the policy far nearer its start than plain
/// PPO does; a run without its anchor, or with a negative β, is refused.
#[test]
fn trn_066_kl_to_start_keeps_ppo_near_its_start() {
    let iters = 6;
    let run = |beta: Option<f64>| {
        let cfg = PpoConfig {
            kl_to_start: beta,
            ..toy_cfg(66)
        };
        let mut ppo = toy_run(cfg, true, 66);
        if beta.is_some() {
            let anchor = ToyNet::new(TOY_OBS_DIM, TOY_ACTION_DIM, true, 66).unwrap();
            ppo = ppo.with_anchor(anchor).unwrap();
        }
        let mut kls = Vec::new();
        for _ in 0..iters {
            ppo.iterate().unwrap();
            kls.push(ppo.last_stats().kl_to_start);
        }
        (ppo, kls)
    };
    let start = ToyNet::new(TOY_OBS_DIM, TOY_ACTION_DIM, true, 66).unwrap();
    let (plain, plain_kl) = run(None);
    let (held, held_kl) = run(Some(10.0));
    assert!(plain_kl.iter().all(|&k| k == 0.0), "{plain_kl:?}");
    assert!(
        held_kl.iter().all(|&k| k.is_finite() && k > 0.0),
        "{held_kl:?}"
    );
    let (g_plain, g_held) = (mean_gap(plain.net(), &start), mean_gap(held.net(), &start));
    assert!(g_plain > 0.05, "plain PPO barely moved: {g_plain}");
    assert!(g_held < g_plain / 2.0, "held {g_held}, plain {g_plain}");

    // The first minibatch of the first update sees π_θ = π₀: its KL is 0 up to the rounding of
    // a batch of 400 against the rollout's batches of 8 (the same weights, another GEMM
    // blocking), so the first step is plain PPO's to within that rounding.
    let one = |beta: Option<f64>| {
        let cfg = PpoConfig {
            kl_to_start: beta,
            n_epochs: 1,
            minibatch_size: 400, // the whole rollout: one minibatch, one step
            ..toy_cfg(67)
        };
        let mut ppo = toy_run(cfg, true, 67);
        if beta.is_some() {
            let anchor = ToyNet::new(TOY_OBS_DIM, TOY_ACTION_DIM, true, 67).unwrap();
            ppo = ppo.with_anchor(anchor).unwrap();
        }
        ppo.iterate().unwrap();
        let kl = ppo.last_stats().kl_to_start;
        assert!((0.0..1e-12).contains(&kl), "first-minibatch KL {kl}");
        ppo.net().params().bits_under("").unwrap()
    };
    let (a, b) = (one(None), one(Some(10.0)));
    assert_eq!(a.len(), b.len());
    let worst = a
        .iter()
        .zip(&b)
        .map(|(&x, &y)| (f32::from_bits(x) - f32::from_bits(y)).abs())
        .fold(0.0f32, f32::max);
    assert!(
        worst < 1e-6,
        "first step differs from plain PPO's by {worst}"
    );

    // No anchor: the rollout is refused; β < 0 or NaN: the config is.
    let cfg = PpoConfig {
        kl_to_start: Some(1.0),
        ..toy_cfg(66)
    };
    assert!(toy_run(cfg, true, 66).iterate().is_err());
    for beta in [-1.0, f64::NAN] {
        let cfg = PpoConfig {
            kl_to_start: Some(beta),
            ..toy_cfg(66)
        };
        let net = ToyNet::new(TOY_OBS_DIM, TOY_ACTION_DIM, true, 66).unwrap();
        assert!(Ppo::new(cfg, net, vec![ToyEnv::default(); 8]).is_err());
    }
}

/// TRN-085: the per-component anchor weighs each component's KL term by its wⱼ (against the
/// hand-computed terms of TRN-066's pair); weights of 1 are the unweighted anchor and weights of
/// 0 are plain PPO, bit for bit on the toy task; weights without β, negative ones, or a list of
/// another length than the actions are refused.
#[test]
fn trn_085_kl_weights_weigh_each_component() {
    use train::ppo::loss::{gaussian_kl, weighted_gaussian_kl};
    let dev = Device::Cpu;
    let [mean, log_std, mean0, log_std0] = kl_pair();
    let kl = |w: [f32; 2]| -> Vec<f32> {
        let w = Tensor::new(&w, &dev).unwrap();
        weighted_gaussian_kl(&mean, &log_std, &mean0, &log_std0, &w)
            .unwrap()
            .to_vec1()
            .unwrap()
    };
    // Component 0's term is ½ on the first row, 0 on the second; component 1's is 1.5 − ln 2.
    let d1 = 1.5 - 2.0f32.ln();
    let second = kl([0.0, 1.0]);
    assert!(close(second[0], d1) && close(second[1], d1), "{second:?}");
    let scaled = kl([3.0, 0.0]);
    assert!(close(scaled[0], 1.5) && scaled[1] == 0.0, "{scaled:?}");
    let all: Vec<f32> = gaussian_kl(&mean, &log_std, &mean0, &log_std0)
        .unwrap()
        .to_vec1()
        .unwrap();
    assert_eq!(kl([1.0, 1.0]), all);

    let run = |beta: Option<f64>, w: Option<Vec<f64>>| {
        let cfg = PpoConfig {
            kl_to_start: beta,
            kl_weights: w,
            ..toy_cfg(85)
        };
        let mut ppo = toy_run(cfg, true, 85);
        if beta.is_some() {
            let anchor = ToyNet::new(TOY_OBS_DIM, TOY_ACTION_DIM, true, 85).unwrap();
            ppo = ppo.with_anchor(anchor).unwrap();
        }
        for _ in 0..3 {
            ppo.iterate().unwrap();
        }
        ppo.net().params().bits_under("").unwrap()
    };
    let ones = vec![1.0; TOY_ACTION_DIM];
    let zeros = vec![0.0; TOY_ACTION_DIM];
    assert_eq!(run(Some(10.0), Some(ones)), run(Some(10.0), None));
    let (free, plain) = (run(Some(10.0), Some(zeros)), run(None, None));
    assert_eq!(free, plain);
    assert_ne!(free, run(Some(10.0), None), "the anchor changes nothing");

    for (beta, w) in [
        (None, vec![1.0; TOY_ACTION_DIM]),
        (Some(1.0), vec![-1.0; TOY_ACTION_DIM]),
        (Some(1.0), vec![f64::NAN; TOY_ACTION_DIM]),
        (Some(1.0), vec![]),
    ] {
        let cfg = PpoConfig {
            kl_to_start: beta,
            kl_weights: Some(w.clone()),
            ..toy_cfg(85)
        };
        let net = ToyNet::new(TOY_OBS_DIM, TOY_ACTION_DIM, true, 85).unwrap();
        assert!(
            Ppo::new(cfg, net, vec![ToyEnv::default(); 8]).is_err(),
            "{beta:?} {w:?}"
        );
    }
    let cfg = PpoConfig {
        kl_to_start: Some(1.0),
        kl_weights: Some(vec![1.0; TOY_ACTION_DIM + 1]),
        ..toy_cfg(85)
    };
    let net = ToyNet::new(TOY_OBS_DIM, TOY_ACTION_DIM, true, 85).unwrap();
    assert!(
        Ppo::new(cfg, net, vec![ToyEnv::default(); 8]).is_err(),
        "a list of another length"
    );
}

/// TRN-066: a run with the KL penalty, checkpointed and restored with its anchor again, equals
/// the uninterrupted run bit for bit.
#[test]
fn trn_066_a_kl_run_resumes_bit_for_bit() {
    let cfg = PpoConfig {
        kl_to_start: Some(1.0),
        ..resume_cfg(68)
    };
    assert_resume_is_bit_for_bit(cfg, 68, "trn066", |p| {
        p.with_anchor(ToyNet::new(TOY_OBS_DIM, TOY_ACTION_DIM, true, 68).unwrap())
            .unwrap()
    });
}
