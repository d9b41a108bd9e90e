//! MOD-005: every parameter of every trainable network receives a finite, non-zero gradient
//! from its loss (small presets). SPEC §7's candle traps would show up here as zero gradients.

mod common;

use aeronav_models::config::{AgentConfig, Preset, SacConfig};
use aeronav_models::params::ParamStore;
use aeronav_models::rng::SplitMix64;
use aeronav_models::sac::SacNetworks;
use aeronav_models::Agent;
use candle_core::backprop::GradStore;
use candle_core::{Device, Tensor, D};
use common::{input, normal};

/// Asserts every parameter whose name starts with one of `prefixes` has a finite, non-zero grad;
/// returns how many were checked.
fn assert_all_grads(store: &ParamStore, grads: &GradStore, prefixes: &[&str]) -> usize {
    let mut checked = 0;
    for (name, var) in store.vars() {
        if !prefixes.iter().any(|p| name.starts_with(p)) {
            continue;
        }
        let g = grads
            .get(var.as_tensor())
            .unwrap_or_else(|| panic!("no gradient reached `{name}`"));
        let v = g.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert!(
            v.iter().all(|x| x.is_finite()),
            "non-finite gradient in `{name}`"
        );
        assert!(v.iter().any(|&x| x != 0.0), "all-zero gradient in `{name}`");
        checked += 1;
    }
    checked
}

/// PPO-style loss over a 3-step rollout: −advantage-weighted log-prob − β·entropy + value MSE.
fn ppo_loss(agent: &Agent, seed: u64) -> Tensor {
    let (grid, cam, ..) = agent.encoder.input_shape();
    let (t_len, b) = (3, 2);
    let x = input(grid, cam, t_len * b, seed);
    let z = agent.encoder.forward(&x).unwrap();
    let mut rng = SplitMix64::new(seed + 1);
    let a = normal(&mut rng, &[t_len * b, 6]);
    let adv = normal(&mut rng, &[t_len * b]);
    let policy = (agent.actor.log_prob(&z, &a).unwrap() * &adv)
        .unwrap()
        .mean_all()
        .unwrap()
        .neg()
        .unwrap();
    let entropy = (agent.actor.entropy().unwrap() * 0.01).unwrap();
    let zs = z.reshape((t_len, b, z.dim(D::Minus1).unwrap())).unwrap();
    let starts = Tensor::new(&[[1f32, 1.], [0., 0.], [0., 0.]], &Device::Cpu).unwrap();
    let init = agent.critic.initial_state(b).unwrap();
    let (v, _) = agent.critic.forward_sequence(&zs, &starts, &init).unwrap();
    let ret = normal(&mut rng, &[t_len, b]);
    let value = (v - ret).unwrap().sqr().unwrap().mean_all().unwrap();
    ((policy - entropy).unwrap() + value).unwrap()
}

fn check_agent(cfg: &AgentConfig, encoder_prefix: &str) -> usize {
    let agent = Agent::new(cfg, 21).unwrap();
    let loss = ppo_loss(&agent, 22);
    let grads = loss.backward().unwrap();
    let mut n = assert_all_grads(
        agent.store(),
        &grads,
        &[encoder_prefix, "actor.", "critic."],
    );
    if let Some(vae) = &agent.vae {
        let (grid, cam, ..) = agent.encoder.input_shape();
        let z = agent
            .encoder
            .forward(&input(grid, cam, 4, 23))
            .unwrap()
            .detach();
        let eps = normal(
            &mut SplitMix64::new(24),
            &[4, cfg.vae.as_ref().unwrap().latent],
        );
        let grads = vae.loss(&z, &eps).unwrap().total.backward().unwrap();
        n += assert_all_grads(agent.store(), &grads, &["vae."]);
    }
    assert_eq!(n, agent.store().vars().len(), "every parameter was checked");
    n
}

#[test]
fn mod_005_ta_ppo_small_every_parameter_gets_a_gradient() {
    let n = check_agent(&AgentConfig::ta_ppo(Preset::Small), "vit.");
    assert!(n > 40);
}

#[test]
fn mod_005_without_vit_and_vanilla_ppo_every_parameter_gets_a_gradient() {
    check_agent(&AgentConfig::without_vit(Preset::Small), "cnn.");
    check_agent(&AgentConfig::vanilla_ppo(Preset::Small), "cnn.");
}

#[test]
fn mod_005_sac_every_trained_parameter_gets_a_gradient() {
    let sac = SacNetworks::new(&SacConfig::new(Preset::Small), 25).unwrap();
    let cnn = sac.config().encoder.clone();
    let x = input(cnn.lidar_grid, cnn.camera_res, 4, 26);
    let mut rng = SplitMix64::new(27);
    let z = sac.encoder.forward(&x).unwrap();
    // Critic loss trains the encoder and both critics against a detached target.
    let a = normal(&mut rng, &[4, 6]).tanh().unwrap();
    let eps = normal(&mut rng, &[4, 6]);
    let (a_next, lp_next) = sac.actor.sample(&z.detach(), &eps).unwrap();
    let q_t = sac
        .q1_target
        .forward(&z.detach(), &a_next)
        .unwrap()
        .minimum(&sac.q2_target.forward(&z.detach(), &a_next).unwrap())
        .unwrap();
    let y = (q_t - (lp_next * 0.2).unwrap())
        .unwrap()
        .affine(0.99, 1.0)
        .unwrap()
        .detach();
    let l1 = (sac.q1.forward(&z, &a).unwrap() - &y)
        .unwrap()
        .sqr()
        .unwrap()
        .mean_all()
        .unwrap();
    let l2 = (sac.q2.forward(&z, &a).unwrap() - &y)
        .unwrap()
        .sqr()
        .unwrap()
        .mean_all()
        .unwrap();
    let grads = (l1 + l2).unwrap().backward().unwrap();
    let n_critic = assert_all_grads(sac.store(), &grads, &["cnn.", "sac.q1.", "sac.q2."]);
    for (name, var) in sac.store().vars() {
        if name.contains("_target.") {
            assert!(
                grads.get(var.as_tensor()).is_none(),
                "target `{name}` must not train"
            );
        }
    }
    // Actor loss: α·log π − min Q over the encoder's detached z.
    let zd = z.detach();
    let (a_pi, lp) = sac.actor.sample(&zd, &eps).unwrap();
    let q = sac
        .q1
        .forward(&zd, &a_pi)
        .unwrap()
        .minimum(&sac.q2.forward(&zd, &a_pi).unwrap())
        .unwrap();
    let actor_loss = ((lp * 0.2).unwrap() - q).unwrap().mean_all().unwrap();
    let grads = actor_loss.backward().unwrap();
    let n_actor = assert_all_grads(sac.store(), &grads, &["sac.actor."]);
    let trained = sac
        .store()
        .vars()
        .keys()
        .filter(|k| {
            SacNetworks::TRAINED_PREFIXES
                .iter()
                .any(|p| k.starts_with(p))
        })
        .count();
    assert_eq!(n_critic + n_actor, trained);
}

#[test]
fn mod_005_candle_fused_layer_norm_drops_gradients_which_is_why_we_avoid_it() {
    // The trap of SPEC §7, kept as a canary: if candle starts recording the backward op, this
    // fails and the workaround can be revisited.
    let x = candle_core::Var::new(&[[1f32, 2., 4.], [0., 1., 3.]], &Device::Cpu).unwrap();
    let g = Tensor::ones(3, candle_core::DType::F32, &Device::Cpu).unwrap();
    let b = Tensor::zeros(3, candle_core::DType::F32, &Device::Cpu).unwrap();
    let w = Tensor::new(&[[1f32, -2., 0.5], [3., 0., -1.]], &Device::Cpu).unwrap();
    let fused = candle_nn::ops::layer_norm(x.as_tensor(), &g, &b, 1e-5).unwrap();
    let grads = (fused * &w).unwrap().sum_all().unwrap().backward().unwrap();
    assert!(grads.get(x.as_tensor()).is_none());
    let mut store = ParamStore::new(0);
    let ln = aeronav_models::layers::LayerNorm::new(&mut store, "ln", 3, 1e-5).unwrap();
    let ours = ln.forward(x.as_tensor()).unwrap();
    let grads = (ours * &w).unwrap().sum_all().unwrap().backward().unwrap();
    let gx = grads
        .get(x.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    assert!(gx.iter().any(|&v| v.abs() > 1e-3));
}

/// Central difference of `loss` in one element of parameter `name`, restoring the value after.
fn finite_difference(
    agent: &Agent,
    name: &str,
    index: usize,
    h: f32,
    loss: &dyn Fn() -> f32,
) -> f32 {
    let var = &agent.store().vars()[name];
    let shape = var.as_tensor().dims().to_vec();
    let orig = var
        .as_tensor()
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    let at = |delta: f32| {
        let mut v = orig.clone();
        v[index] += delta;
        var.set(&Tensor::from_vec(v, shape.as_slice(), &Device::Cpu).unwrap())
            .unwrap();
        loss()
    };
    let (plus, minus) = (at(h), at(-h));
    at(0.0);
    (plus - minus) / (2.0 * h)
}

#[test]
fn mod_005_gradients_match_finite_differences() {
    let agent = Agent::new(&AgentConfig::ta_ppo(Preset::Small), 28).unwrap();
    let loss = || ppo_loss(&agent, 29).to_scalar::<f32>().unwrap();
    let grads = ppo_loss(&agent, 29).backward().unwrap();
    // One parameter from each kind of block: positional embedding, tokenizer, LayerNorm,
    // attention, MLP, final norm, actor, critic LSTM recurrent weights, value head.
    for name in [
        "vit.pos_embed",
        "vit.tok_lidar.proj.weight",
        "vit.tok_imu.fc1.weight",
        "vit.layer0.ln1.weight",
        "vit.layer0.attn.qkv.weight",
        "vit.layer1.mlp.fc1.weight",
        "vit.ln_f.bias",
        "actor.log_std",
        "critic.lstm.hh.weight",
        "critic.head.bias",
    ] {
        let var = &agent.store().vars()[name];
        let g = grads
            .get(var.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        // The largest-magnitude element, so the f32 difference quotient is well above rounding.
        let (i, &an) = g
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
            .unwrap();
        let fd = finite_difference(&agent, name, i, 1e-2, &loss);
        let rel = (fd - an).abs() / an.abs().max(1e-3);
        assert!(
            rel < 0.05,
            "{name}[{i}]: analytic {an}, finite difference {fd}"
        );
    }
}

#[test]
fn mod_005_adamw_steps_reduce_every_loss() {
    use candle_nn::{AdamW, Optimizer, ParamsAdamW};
    let agent = Agent::new(&AgentConfig::ta_ppo(Preset::Small), 30).unwrap();
    let params = ParamsAdamW {
        lr: 1e-3,
        ..Default::default()
    };
    let mut opt = AdamW::new(agent.store().all_vars(), params).unwrap();
    let first = ppo_loss(&agent, 31).to_scalar::<f32>().unwrap();
    for _ in 0..15 {
        opt.backward_step(&ppo_loss(&agent, 31)).unwrap();
    }
    let last = ppo_loss(&agent, 31).to_scalar::<f32>().unwrap();
    assert!(last < 0.9 * first, "PPO-style loss {first} -> {last}");

    let vae = agent.vae.as_ref().unwrap();
    let mut rng = SplitMix64::new(32);
    let z = normal(&mut rng, &[16, 64]);
    let eps = normal(&mut rng, &[16, 8]);
    let mut opt = AdamW::new(
        agent.store().all_vars(),
        ParamsAdamW {
            lr: 3e-3,
            ..Default::default()
        },
    )
    .unwrap();
    let first = vae
        .loss(&z, &eps)
        .unwrap()
        .total
        .to_scalar::<f32>()
        .unwrap();
    for _ in 0..30 {
        opt.backward_step(&vae.loss(&z, &eps).unwrap().total)
            .unwrap();
    }
    let last = vae
        .loss(&z, &eps)
        .unwrap()
        .total
        .to_scalar::<f32>()
        .unwrap();
    assert!(last < 0.9 * first, "VAE loss {first} -> {last}");
}
