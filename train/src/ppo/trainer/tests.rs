//! The trainer's own tests: sharded gradients against the one-pass gradient.

use super::*;
use crate::ppo::{ToyEnv, ToyNet};
use crate::toy::{TOY_ACTION_DIM, TOY_OBS_DIM};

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
    let (ro, last) = ppo.collect().unwrap();
    let (adv, ret) = gae(&ro.rewards, &ro.values, &ro.done, &last, 0.99, 0.95);
    let mb: Vec<(usize, usize)> = (0..5).map(|e| (e, 0)).collect();
    let (g1, f1) = ppo
        .minibatch_gradient(&ro, &adv, &ret, &mb, 1, false)
        .unwrap();
    let one = flat(&g1, ppo.adam.vars());
    assert_eq!(
        one.len(),
        ppo.adam.vars().len(),
        "every parameter has a gradient"
    );
    for shards in [2, 3, 5] {
        let (g, f) = ppo
            .minibatch_gradient(&ro, &adv, &ret, &mb, shards, false)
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
