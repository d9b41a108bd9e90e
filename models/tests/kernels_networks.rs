//! KER-005/006: the networks on the fused kernels give the same outputs as on the plain candle
//! compositions (within 1e-5) and the same parameter gradients (relative error ≤ 1e-4), and
//! the fused path is deterministic bit for bit.

mod common;

use aeronav_models::config::{AgentConfig, Preset};
use aeronav_models::kernels;
use aeronav_models::Agent;
use common::{input, max_abs_diff, rel_err, vec_f32};

/// z_perct, the actor's mean, the VAE score and the per-channel latents of a small TA-PPO agent.
fn outputs(agent: &Agent, seed: u64) -> Vec<candle_core::Tensor> {
    let (grid, cam, ..) = agent.encoder.input_shape();
    let x = input(grid, cam, 3, seed);
    let z = agent.encoder.forward(&x).unwrap();
    let mean = agent.actor.mean(&z).unwrap();
    let score = agent.vae.as_ref().unwrap().score(&z).unwrap();
    let mut out = vec![z, mean, score];
    out.extend(agent.encoder.latents(&x).unwrap().z_channel);
    out
}

#[test]
fn ker_005_networks_match_the_unfused_path_within_1e_5() {
    let agent = Agent::new(&AgentConfig::ta_ppo(Preset::Small), 31).unwrap();
    let fused = outputs(&agent, 32);
    let plain = kernels::unfused(|| outputs(&agent, 32));
    assert!(kernels::fused_enabled(), "unfused() restores the default");
    for (i, (f, p)) in fused.iter().zip(&plain).enumerate() {
        let d = max_abs_diff(f, p);
        assert!(d <= 1e-5, "output {i}: fused vs unfused differ by {d}");
    }
}

#[test]
fn ker_005_every_parameter_gradient_matches_the_unfused_path() {
    let agent = Agent::new(&AgentConfig::ta_ppo(Preset::Small), 33).unwrap();
    let loss = |agent: &Agent| {
        let o = outputs(agent, 34);
        let mut l = o[0].sqr().unwrap().mean_all().unwrap();
        for t in &o[1..] {
            l = (l + t.sqr().unwrap().mean_all().unwrap()).unwrap();
        }
        l.backward().unwrap()
    };
    let gf = loss(&agent);
    let gp = kernels::unfused(|| loss(&agent));
    let mut checked = 0;
    for (name, var) in agent.store().vars() {
        let Some(p) = gp.get(var.as_tensor()) else {
            assert!(
                gf.get(var.as_tensor()).is_none(),
                "{name}: only fused has a grad"
            );
            continue;
        };
        let f = gf
            .get(var.as_tensor())
            .unwrap_or_else(|| panic!("{name}: gradient lost on the fused path"));
        let (f, p) = (vec_f32(f), vec_f32(p));
        let e = rel_err(&f, &p);
        assert!(e <= 1e-4, "{name}: relative gradient error {}", e);
        checked += 1;
    }
    assert!(checked > 50, "only {checked} parameters compared");
}

#[test]
fn ker_006_fused_networks_are_deterministic() {
    let a = Agent::new(&AgentConfig::ta_ppo(Preset::Small), 35).unwrap();
    let b = Agent::new(&AgentConfig::ta_ppo(Preset::Small), 35).unwrap();
    for (x, y) in outputs(&a, 36).iter().zip(outputs(&b, 36)) {
        assert_eq!(vec_f32(x), vec_f32(&y), "same seed, same bits");
    }
}

/// KER-008: the CNN encoder's im2col + GEMM convolutions equal candle's `conv2d` forward (within
/// 1e-5) and in every parameter gradient (relative error ≤ 1e-4), at the baselines' shapes.
#[test]
fn ker_008_im2col_convolution_matches_candle_conv2d() {
    let agent = Agent::new(&AgentConfig::vanilla_ppo(Preset::Small), 41).unwrap();
    let run = |agent: &Agent| {
        let (grid, cam, ..) = agent.encoder.input_shape();
        let x = input(grid, cam, 3, 42);
        let z = agent.encoder.forward(&x).unwrap();
        let chans = agent.encoder.latents(&x).unwrap().z_channel;
        let mut l = z.sqr().unwrap().mean_all().unwrap();
        for c in &chans {
            l = (l + c.sqr().unwrap().mean_all().unwrap()).unwrap();
        }
        (z, l.backward().unwrap())
    };
    let (zf, gf) = run(&agent);
    let (zp, gp) = kernels::unfused(|| run(&agent));
    let d = max_abs_diff(&zf, &zp);
    assert!(d <= 1e-5, "z: im2col vs conv2d differ by {d}");
    let mut convs = 0;
    for (name, var) in agent.store().vars() {
        let (Some(f), Some(p)) = (gf.get(var.as_tensor()), gp.get(var.as_tensor())) else {
            continue;
        };
        let (f, p) = (vec_f32(f), vec_f32(p));
        let e = rel_err(&f, &p);
        assert!(e <= 1e-4, "{name}: relative gradient error {}", e);
        convs += usize::from(name.contains(".conv"));
    }
    // Three convolutions (weight and bias) in each of the two branches.
    assert_eq!(convs, 12, "conv parameters compared");
}
