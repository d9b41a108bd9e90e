//! MOD-022: the per-channel VAEs: a grouped layer per VAE layer whose groups are four separate
//! VAEs, added to an agent without touching its other parameters.

mod common;

use aeronav_models::channel_vae::ChannelVaes;
use aeronav_models::config::{AgentConfig, Preset, VaeConfig};
use aeronav_models::params::ParamStore;
use aeronav_models::vae::Vae;
use aeronav_models::{Agent, ModelError};
use candle_core::Tensor;
use common::{normal, vec_f32};

fn cfg() -> VaeConfig {
    VaeConfig {
        z_dim: 6,
        hidden: 5,
        latent: 3,
        beta_kl: 0.5,
    }
}

/// The paper-VAE that group `g` of `vaes` is: each `[G, in, out]` slice as a `[out, in]` weight.
fn plain_vae(store: &ParamStore, g: usize) -> (ParamStore, Vae) {
    let mut own = ParamStore::new(0);
    let vae = Vae::new(&mut own, &cfg()).unwrap();
    for (name, var) in own.vars() {
        let grouped = name.replacen("vae.", "channel_vae.", 1);
        let t = store.vars()[&grouped].as_tensor().get(g).unwrap();
        let t = match name.ends_with(".weight") {
            true => t.t().unwrap().contiguous().unwrap(),
            false => t.flatten_all().unwrap(),
        };
        var.set(&t).unwrap();
    }
    (own, vae)
}

/// MOD-022: each group of the channel VAEs scores and loses exactly as a separate paper VAE with
/// that group's weights (within 1e-5), the grouped loss is the sum of the four, and one
/// channel's latent moves only that channel's score.
#[test]
fn mod_022_each_group_is_a_separate_vae() {
    let mut store = ParamStore::new(3);
    let vaes = ChannelVaes::new(&mut store, &cfg()).unwrap();
    let mut rng = aeronav_models::rng::SplitMix64::new(4);
    let per: [Tensor; 4] = std::array::from_fn(|_| normal(&mut rng, &[2, 6]));
    let eps = normal(&mut rng, &[4, 2, 3]);
    let stacked = ChannelVaes::stack(&per).unwrap();
    let scores = vaes.score(&stacked).unwrap().to_vec2::<f32>().unwrap();
    let mut loss_sum = 0.0f32;
    for (g, z) in per.iter().enumerate() {
        let (_own, vae) = plain_vae(&store, g);
        let want = vec_f32(&vae.score(z).unwrap());
        for (a, b) in scores[g].iter().zip(&want) {
            assert!(
                (a - b).abs() <= 1e-5 * b.abs().max(1.0),
                "group {g}: {a} vs {b}"
            );
        }
        let e = eps.get(g).unwrap();
        loss_sum += vae.loss(z, &e).unwrap().total.to_scalar::<f32>().unwrap();
    }
    let loss = vaes
        .loss(&stacked, &eps)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(
        (loss - loss_sum).abs() <= 1e-5 * loss_sum.abs(),
        "{loss} vs {loss_sum}"
    );

    let mut moved = per.clone();
    moved[2] = (&moved[2] * 3.0).unwrap();
    let after = vaes
        .score(&ChannelVaes::stack(&moved).unwrap())
        .unwrap()
        .to_vec2::<f32>()
        .unwrap();
    for g in 0..4 {
        assert_eq!(after[g] != scores[g], g == 2, "group {g}");
    }
    assert!(matches!(vaes.score(&per[0]), Err(ModelError::Input { .. })));
}

/// MOD-022: `Agent::with_channel_vaes` keeps every parameter of the agent bit for bit and adds
/// only the grouped layers; a config without channel VAEs serializes without the key (files from
/// before them load), the new agent round-trips through its file, and an agent without a VAE is
/// refused.
#[test]
fn mod_022_channel_vaes_join_an_agent_without_moving_it() {
    let base = Agent::new(&AgentConfig::ta_ppo(Preset::Small), 8).unwrap();
    assert!(!base.config().to_json().contains("channel_vae"));
    let with = base.with_channel_vaes(9).unwrap();
    for (name, var) in base.store().vars() {
        assert_eq!(
            vec_f32(var.as_tensor()),
            vec_f32(with.store().vars()[name].as_tensor()),
            "{name}"
        );
    }
    let added: Vec<&String> = with
        .store()
        .vars()
        .keys()
        .filter(|k| !base.store().vars().contains_key(*k))
        .collect();
    assert_eq!(added.len(), 10);
    assert!(added.iter().all(|k| k.starts_with("channel_vae.")));
    let again = Agent::from_bytes(&with.to_bytes().unwrap()).unwrap();
    assert!(again.channel_vaes.is_some());
    assert_eq!(again.config(), with.config());

    let no_vae = Agent::new(&AgentConfig::vanilla_ppo(Preset::Small), 8).unwrap();
    assert!(matches!(
        no_vae.with_channel_vaes(9),
        Err(ModelError::Config(_))
    ));
    let mut bad = AgentConfig::vanilla_ppo(Preset::Small);
    bad.channel_vae = Some(VaeConfig::small());
    assert!(bad.validate().is_err(), "channel VAEs without the VAE");
}
