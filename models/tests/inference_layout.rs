//! KER-015 and MOD-017: inference networks read each linear weight from a transposed copy
//! (`kernels::linear_transposed`, `ParamStore::param_transposed`). The products and so the bits
//! are those of the `[out, in]` weight, and a load into a network that already ran reaches the
//! copies.

mod common;

use aeronav_models::config::{AgentConfig, Preset};
use aeronav_models::kernels;
use aeronav_models::params::{Init, ParamMode, ParamStore};
use aeronav_models::rng::SplitMix64;
use aeronav_models::Agent;
use candle_core::Tensor;

use common::{input, normal, vec_f32};

fn bits(t: &Tensor) -> Vec<u32> {
    vec_f32(t).into_iter().map(f32::to_bits).collect()
}

#[test]
fn ker_015_transposed_weight_linear_gives_the_same_bits() {
    let mut rng = SplitMix64::new(5);
    // Shapes from 1×1 to the paper preset's threaded MLP output (186 × 1024 → 256), odd sizes
    // that leave the GEMM's edge tiles partly filled.
    let shapes = [
        (1usize, 1usize, 1usize),
        (1, 7, 3),
        (1, 64, 192),
        (1, 64, 300),
        (300, 64, 1),
        (300, 2, 64),
        (2, 64, 128),
        (2, 64, 129),
        (3, 13, 29),
        (3, 2, 200),
        (3, 3, 200),
        (200, 64, 1),
        (200, 64, 2),
        (16, 20, 16),
        (16, 20, 17),
        (50, 64, 192),
        (50, 128, 64),
        (17, 300, 100),
        (186, 256, 768),
        (186, 1024, 256),
    ];
    let mut transposed = 0;
    for (n, k, o) in shapes {
        let x = normal(&mut rng, &[n, k]);
        let w = normal(&mut rng, &[o, k]);
        let b = normal(&mut rng, &[o]);
        let wt = w.t().unwrap().contiguous().unwrap();
        let y = kernels::linear(&x, &w, &b).unwrap();
        // What inference runs: the transposed copy where it keeps the bits, W elsewhere.
        let yi = kernels::linear_inference(&x, &w, &wt, &b).unwrap();
        assert!(bits(&y) == bits(&yi), "{n}x{k} -> {o}: bits differ");
        // And where the rule admits the copy, the copy alone gives the bits.
        if kernels::transposed_keeps_bits(n, k, o) {
            transposed += 1;
            let yt = kernels::linear_transposed(&x, &wt, &b).unwrap();
            assert!(
                bits(&y) == bits(&yt),
                "{n}x{k} -> {o}: transposed bits differ"
            );
        }
    }
    assert_eq!(
        transposed, 9,
        "the rule admits every shape above 16 x 16 outputs"
    );
    // Leading dimensions are kept, as `linear` does.
    let x = normal(&mut rng, &[2, 5, 8]);
    let w = normal(&mut rng, &[4, 8]);
    let b = normal(&mut rng, &[4]);
    let yt = kernels::linear_transposed(&x, &w.t().unwrap().contiguous().unwrap(), &b).unwrap();
    assert_eq!(yt.dims(), &[2, 5, 4]);
    // A weight that does not fit is an error, not a panic: W given untransposed.
    let x = normal(&mut rng, &[3, 8]);
    assert!(kernels::linear_transposed(&x, &w, &b).is_err());
}

/// The encoder's z, the channel latents and the actor's mean of `agent` on one input.
fn outputs(agent: &Agent) -> Vec<Vec<u32>> {
    let (grid, cam, _, _, _) = agent.encoder.input_shape();
    let inp = input(grid, cam, 2, 9);
    let z = agent.encoder.forward(&inp).unwrap();
    let mut out = vec![bits(&z), bits(&agent.actor.mean(&z).unwrap())];
    for c in agent.encoder.latents(&inp).unwrap().z_channel {
        out.push(bits(&c));
    }
    out
}

#[test]
fn mod_017_inference_networks_match_training_ones_and_loads_reach_them() {
    for cfg in [
        AgentConfig::ta_ppo(Preset::Small),
        AgentConfig::vanilla_ppo(Preset::Small),
    ] {
        // The same seed: the same parameters in both modes.
        let train = Agent::new(&cfg, 3).unwrap();
        let mut inference = Agent::new_inference(&cfg, 3).unwrap();
        assert_eq!(inference.store().mode(), ParamMode::Inference);
        assert!(
            outputs(&train) == outputs(&inference),
            "inference and training networks differ"
        );

        // Other weights loaded into the inference network after it ran: its outputs are those
        // of a network built from those weights, and no longer the old ones.
        let before = outputs(&inference);
        let other = Agent::new(&cfg, 4).unwrap().to_bytes().unwrap();
        inference.load_bytes_into(&other).unwrap();
        let fresh = Agent::from_bytes_with_mode(&other, ParamMode::Inference).unwrap();
        let after = outputs(&inference);
        assert!(after == outputs(&fresh), "a load did not reach every layer");
        assert!(after != before);
    }
}

#[test]
fn mod_017_transposed_copies_are_inference_only_and_follow_soft_updates() {
    let mut train = ParamStore::new(1);
    train.param("a.weight", &[3, 2], Init::Normal(1.0)).unwrap();
    assert!(train.param_transposed("a.weight").is_err());

    let mut store = ParamStore::with_mode(1, ParamMode::Inference);
    let init = Init::Normal(1.0);
    store.param("t.weight", &[3, 2], init).unwrap();
    store.param("s.weight", &[3, 2], init).unwrap();
    assert!(store.param_transposed("missing.weight").is_err());
    let copy = store.param_transposed("t.weight").unwrap();
    assert!(
        store.param_transposed("t.weight").is_err(),
        "one copy per parameter"
    );
    store.soft_update("t.", "s.", 0.5).unwrap();
    let want = store.vars()["t.weight"].as_tensor().t().unwrap();
    assert!(
        bits(&copy) == bits(&want),
        "the copy did not follow the soft update"
    );
}
