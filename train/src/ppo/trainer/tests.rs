//! The trainer's own tests: sharded gradients against the one-pass gradient, which losses
//! reach the encoder, the reward scale.

use super::*;
use crate::ppo::{ToyEnv, ToyNet};
use crate::toy::{TOY_ACTION_DIM, TOY_OBS_DIM};
use models::actor_critic::{Actor, Critic};
use models::config::ActorCriticConfig;
use models::layers::Dense;
use models::params::ParamStore;

/// Every parameter's gradient as a flat vector, in the optimizer's order.
fn flat(grads: &GradStore, vars: &[(String, Var)]) -> Vec<(String, Vec<f32>)> {
    vars.iter()
        .filter_map(|(k, v)| {
            let g = grads.get(v.as_tensor())?;
            Some((k.clone(), g.flatten_all().ok()?.to_vec1().ok()?))
        })
        .collect()
}

/// TRN-027: a minibatch's gradient computed in shards (two even, two uneven, one per
/// sequence) is its one-pass gradient: every parameter within 1e-5 of the largest
/// component (f32 sums in another order), the entropy bonus counted once, and the loss
/// figures and ratios the same.
#[test]
fn trn_027_sharded_minibatch_gradient_is_the_one_pass_gradient() {
    let cfg = PpoConfig {
        n_envs: 5,
        n_steps: 10,
        seq_len: 10,
        n_epochs: 1,
        minibatch_size: 50,
        ..PpoConfig::paper(1000, 27)
    };
    let net = ToyNet::new(TOY_OBS_DIM, TOY_ACTION_DIM, true, 27).unwrap();
    let mut ppo = Ppo::new(cfg, net, vec![ToyEnv::default(); 5]).unwrap();
    let (ro, last, _) = ppo.collect().unwrap();
    let (adv, ret) = gae(&ro.rewards, &ro.values, &ro.done, &last, 0.99, 0.95);
    let mb: Vec<(usize, usize)> = (0..5).map(|e| (e, 0)).collect();
    let (g1, f1) = ppo
        .minibatch_gradient(&ro, &adv, &ret, &mb, 1, Terms::Full)
        .unwrap();
    let one = flat(&g1, ppo.adam.vars());
    assert_eq!(
        one.len(),
        ppo.adam.vars().len(),
        "every parameter has a gradient"
    );
    for shards in [2, 3, 5] {
        let (g, f) = ppo
            .minibatch_gradient(&ro, &adv, &ret, &mb, shards, Terms::Full)
            .unwrap();
        for ((k, a), (_, b)) in one.iter().zip(flat(&g, ppo.adam.vars())) {
            let scale = a.iter().fold(0.0f32, |m, x| m.max(x.abs())).max(1e-6);
            let err = a
                .iter()
                .zip(&b)
                .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
            assert!(
                err <= 1e-5 * scale,
                "{shards} shards: {k} off by {err} of {scale}"
            );
        }
        assert!(
            (f.policy_loss - f1.policy_loss).abs() < 1e-6,
            "{shards} shards"
        );
        assert!((f.value_loss - f1.value_loss).abs() < 1e-5 * f1.value_loss.max(1.0));
        let mut r1 = f1.ratio.clone();
        let mut r = f.ratio.clone();
        r1.sort_by(f32::total_cmp);
        r.sort_by(f32::total_cmp);
        assert_eq!(r1, r, "{shards} shards: the same samples");
    }
}

/// The toy network with a trainable encoder in front: z = tanh(W·obs), so the tests can see
/// which losses reach an encoder's parameters.
struct EncToyNet {
    store: ParamStore,
    enc: Dense,
    actor: Actor,
    critic: Critic,
}

impl EncToyNet {
    fn new(seed: u64) -> Self {
        let cfg = ActorCriticConfig {
            z_dim: 6,
            actor_hidden: 16,
            action_dim: TOY_ACTION_DIM,
            critic_hidden: 16,
            lstm_hidden: 8,
            use_lstm: true,
            log_std_init: -0.5,
            critic_privileged: 0,
        };
        let mut store = ParamStore::new(seed);
        let enc = Dense::new(&mut store, "enc.fc", TOY_OBS_DIM, 6).unwrap();
        let actor = Actor::new(&mut store, &cfg).unwrap();
        let critic = Critic::new(&mut store, &cfg).unwrap();
        EncToyNet {
            store,
            enc,
            actor,
            critic,
        }
    }
}

impl PolicyNet for EncToyNet {
    type Obs = Vec<f32>;
    fn params(&self) -> &ParamStore {
        &self.store
    }
    fn encode(&self, obs: &[&Vec<f32>]) -> Result<Tensor> {
        let flat: Vec<f32> = obs.iter().flat_map(|o| o.iter().copied()).collect();
        let x = Tensor::from_vec(flat, (obs.len(), TOY_OBS_DIM), self.store.device())?;
        Ok(self.enc.forward(&x)?.tanh()?)
    }
    fn actor(&self) -> &Actor {
        &self.actor
    }
    fn critic(&self) -> &Critic {
        &self.critic
    }
}

/// The gradients of one minibatch of a fresh toy run with `training` and value coefficient
/// `vf_coef`, under `terms`, as flat vectors by name.
fn toy_gradient(training: EncoderTraining, vf_coef: f64, terms: Terms) -> Vec<(String, Vec<f32>)> {
    let cfg = PpoConfig {
        n_envs: 4,
        n_steps: 10,
        seq_len: 10,
        n_epochs: 1,
        minibatch_size: 40,
        vf_coef,
        encoder_training: training,
        ..PpoConfig::paper(1000, 31)
    };
    let mut ppo = Ppo::new(cfg, EncToyNet::new(31), vec![ToyEnv::default(); 4]).unwrap();
    let (ro, last, _) = ppo.collect().unwrap();
    let (adv, ret) = gae(&ro.rewards, &ro.values, &ro.done, &last, 0.99, 0.95);
    let mb: Vec<(usize, usize)> = (0..4).map(|e| (e, 0)).collect();
    let (g, _) = ppo
        .minibatch_gradient(&ro, &adv, &ret, &mb, 1, terms)
        .unwrap();
    flat(&g, ppo.adam.vars())
}

fn under<'a>(g: &'a [(String, Vec<f32>)], prefix: &str) -> Vec<&'a Vec<f32>> {
    g.iter()
        .filter(|(k, _)| k.starts_with(prefix))
        .map(|(_, v)| v)
        .collect()
}

fn max_diff(a: &[&Vec<f32>], b: &[&Vec<f32>]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| x.iter().zip(y.iter()).map(|(p, q)| (p - q).abs()))
        .fold(0.0, f32::max)
}

/// TRN-073: with `policy-only` the encoder's gradient is the policy loss's alone (the same
/// as with no value loss at all), while with `both` the value loss reaches it; `frozen`
/// leaves the encoder without a gradient and gives the actor the gradient it gets from the
/// same z; and the log's split holds: the value part plus the rest is the whole gradient.
#[test]
fn trn_073_value_stop_gradient_leaves_the_encoder_the_policy_gradient() {
    let only = toy_gradient(EncoderTraining::PolicyOnly, 0.5, Terms::Full);
    let no_value = toy_gradient(EncoderTraining::PolicyOnly, 0.0, Terms::Full);
    let both = toy_gradient(EncoderTraining::Both, 0.5, Terms::Full);
    let both_no_value = toy_gradient(EncoderTraining::Both, 0.0, Terms::Full);
    let enc = |g| under(g, "enc.");
    assert!(!enc(&only).is_empty());
    assert_eq!(max_diff(&enc(&only), &enc(&no_value)), 0.0);
    assert_eq!(max_diff(&enc(&both_no_value), &enc(&no_value)), 0.0);
    assert!(
        max_diff(&enc(&both), &enc(&no_value)) > 1e-4,
        "the value loss reaches a shared encoder"
    );
    // The critic learns the same under both (its own parameters see the same loss).
    assert!(max_diff(&under(&only, "critic."), &under(&both, "critic.")) < 1e-6);
    let frozen = toy_gradient(EncoderTraining::Frozen, 0.5, Terms::Full);
    assert!(enc(&frozen).is_empty(), "a frozen encoder has no gradient");
    assert!(max_diff(&under(&frozen, "actor."), &under(&only, "actor.")) < 1e-6);
    // The split of the log: ValueAlone's encoder gradient + the policy part = the whole.
    let value = toy_gradient(EncoderTraining::Both, 0.5, Terms::ValueAlone);
    let sum: Vec<Vec<f32>> = enc(&value)
        .iter()
        .zip(enc(&no_value))
        .map(|(a, b)| a.iter().zip(b).map(|(x, y)| x + y).collect())
        .collect();
    assert!(max_diff(&sum.iter().collect::<Vec<_>>(), &enc(&both)) < 1e-5);
}

/// TRN-074: under `normalize_returns` the rollout's rewards are the raw rewards divided by
/// the running scale, and a checkpointed run keeps the scale (a restored run continues it).
#[test]
fn trn_074_normalized_returns_scale_the_rollout_rewards() {
    let cfg = PpoConfig {
        n_envs: 2,
        n_steps: 20,
        seq_len: 10,
        n_epochs: 1,
        minibatch_size: 20,
        normalize_returns: true,
        ..PpoConfig::paper(1000, 5)
    };
    let raw_cfg = PpoConfig {
        normalize_returns: false,
        ..cfg.clone()
    };
    let net = || ToyNet::new(TOY_OBS_DIM, TOY_ACTION_DIM, false, 5).unwrap();
    let mut scaled = Ppo::new(cfg, net(), vec![ToyEnv::default(); 2]).unwrap();
    let mut raw = Ppo::new(raw_cfg, net(), vec![ToyEnv::default(); 2]).unwrap();
    let (ro_s, _, _) = scaled.collect().unwrap();
    let (ro_r, _, _) = raw.collect().unwrap();
    // Replay the scale over the raw rewards: the same figures.
    let mut scale = ReturnScale::new(2);
    for t in 0..20 {
        let r = &ro_r.rewards[t * 2..t * 2 + 2];
        let d = &ro_r.done[t * 2..t * 2 + 2];
        let want = scale.scale(r, d, 0.99);
        assert_eq!(&ro_s.rewards[t * 2..t * 2 + 2], want.as_slice(), "step {t}");
    }
    let kept = scaled.state().unwrap().return_scale.unwrap();
    assert_eq!(kept, scale);
    assert!(kept.divisor() != 1.0);
}

/// TRN-091: with the encoder trained, the KL anchor's means are taken in batches after the
/// rollout, yet each row is π₀'s mean at that step's observation, in the rollout's order (more
/// rows than one batch, so the batches join too); with the encoder frozen the rollout's own z
/// gives them. The rollout's plant time is measured, and only a trained encoder spends any on
/// the anchor's pass.
#[test]
fn trn_091_the_anchor_means_are_the_anchors_at_each_step() {
    for training in [EncoderTraining::Both, EncoderTraining::Frozen] {
        let cfg = PpoConfig {
            n_envs: 3,
            n_steps: 100,
            seq_len: 10,
            n_epochs: 1,
            minibatch_size: 30,
            kl_to_start: Some(1.0),
            encoder_training: training,
            ..PpoConfig::paper(10_000, 91)
        };
        // A frozen encoder must be the anchor's; a trained one here is not, so a row read
        // from the policy's z instead of the anchor's would show.
        let anchor_seed = if training == EncoderTraining::Frozen {
            91
        } else {
            92
        };
        let mut ppo = Ppo::new(cfg, EncToyNet::new(91), vec![ToyEnv::default(); 3])
            .unwrap()
            .with_anchor(EncToyNet::new(anchor_seed))
            .unwrap();
        let (ro, _, times) = ppo.collect().unwrap();
        assert!(ro.obs.len() > rollout::ANCHOR_BATCH);
        let anchor = ppo.anchor.as_ref().unwrap();
        let a_dim = TOY_ACTION_DIM;
        assert_eq!(ro.anchor_mean.len(), ro.obs.len() * a_dim);
        for (i, o) in ro.obs.iter().enumerate() {
            let z0 = anchor.encode(&[o]).unwrap();
            let want = rows_of(&anchor.actor().mean(&z0).unwrap()).unwrap();
            let got = &ro.anchor_mean[i * a_dim..(i + 1) * a_dim];
            for (g, w) in got.iter().zip(&want) {
                assert!(
                    (g - w).abs() <= 1e-6 * w.abs().max(1.0),
                    "{training:?} row {i}"
                );
            }
        }
        assert!(times.plant_s > 0.0);
        assert_eq!(times.anchor_s > 0.0, training == EncoderTraining::Both);
    }
}
