//! DAgger and the re-anchored MPC teacher: a round is deterministic and replayable,
//! its labels sit on the stride, the teacher's torque label is rate damping only, and the
//! standardized BC loss weighs each action component by its inverse label variance, and the
//! near-goal weighting weighs the final approach's samples.

use fsw::icd::ActuatorCommand;
use models::{Agent, Preset};
use sim_harness::sil::Method;
use sim_harness::{Env, EnvConfig};
use train::dagger::{fly_round, DaggerConfig};
use train::methods::agent_config;
use train::plant::{sil_nav_config, AgentNet, PlantEnv};
use train::ppo::{PolicyNet, TrainEnv};
use train::teacher::{
    behaviour_clone, label_weights, replay, sample_weights, Approach, BcConfig, Labeller,
    ProximityWeight, Sample, TeacherConfig, TeacherData,
};

fn small_vit_net(seed: u64) -> AgentNet {
    AgentNet::new(
        Agent::new(
            &agent_config(Method::TaPpoNoFdrm, Preset::Small).unwrap(),
            seed,
        )
        .unwrap(),
    )
    .unwrap()
}

fn tiny_round() -> DaggerConfig {
    DaggerConfig {
        rounds: 1,
        episodes: 2,
        stride: 3,
        max_steps: 10,
        explore_sigma: 0.1,
        bc_epochs: 1,
        seed: 9,
        teacher_approach: Approach::ConstantDeceleration,
    }
}

#[test]
fn trn_021_dagger_round_is_deterministic_and_replays_bit_for_bit() {
    let env = EnvConfig::train();
    let net = small_vit_net(4);
    let cfg = tiny_round();
    let (eps_a, samples_a, stats_a) = fly_round(&env, sil_nav_config(), &net, &cfg, 0).unwrap();
    let (eps_b, samples_b, stats_b) = fly_round(&env, sil_nav_config(), &net, &cfg, 0).unwrap();
    assert_eq!(eps_a, eps_b);
    assert_eq!(stats_a, stats_b);
    assert_eq!(samples_a.len(), samples_b.len());
    // Labels on decisions 0, 3, 6, 9 of each 10-decision episode.
    assert_eq!(stats_a.labels, 8);
    assert_eq!(stats_a.decisions, 20);
    for e in &eps_a {
        assert_eq!(e.flown.len(), 10 * 6);
        let at: Vec<u32> = e.labels.iter().map(|l| l.0).collect();
        assert_eq!(at, vec![0, 3, 6, 9]);
        assert!(
            e.seed & (1 << 60) != 0,
            "DAgger seeds are disjoint from evaluation seeds"
        );
    }
    // Another round flies other episodes.
    let (eps_c, _, _) = fly_round(&env, sil_nav_config(), &net, &cfg, 1).unwrap();
    assert_ne!(eps_a[0].seed, eps_c[0].seed);
    // The recorded flights replay through the teacher's replay to the same observations.
    let data = TeacherData {
        cfg: TeacherConfig {
            episodes: 2,
            stride: 3,
            max_steps: 10,
            perturb_sigma: 0.0,
            seed: 0,
            approach: Approach::ConstantDeceleration,
        },
        episodes: eps_a,
    };
    let replayed = replay(&env, sil_nav_config(), &data).unwrap();
    assert_eq!(replayed.len(), samples_a.len());
    for ((o1, l1), (o2, l2)) in replayed.iter().zip(&samples_a) {
        assert_eq!(o1.obs, o2.obs);
        assert_eq!(o1.nav, o2.nav);
        assert_eq!(l1, l2);
    }
    // A round of nothing is refused, not flown.
    let none = DaggerConfig {
        episodes: 0,
        ..tiny_round()
    };
    assert!(fly_round(&env, sil_nav_config(), &net, &none, 0).is_err());
}

#[test]
fn trn_022_teacher_torque_label_is_rate_damping_at_the_current_attitude() {
    let mut env = Env::new(EnvConfig::train()).unwrap();
    env.set_training_timesteps(0);
    let (mut obs, _) = env.reset(31);
    let q_start = env.plant().unwrap().vehicle_state().att_q_ib;
    let mut teacher = Labeller::new(Approach::Exponential).unwrap();
    teacher.observe(&obs);
    teacher.label(&env).unwrap();
    // Yaw the vehicle by a torque pulse and stop it again: the attitude has turned, the rate
    // is back near zero.
    for k in 0..40 {
        let tz = if k < 20 { 1.0 } else { -1.0 };
        let s = env
            .step(
                &ActuatorCommand::from_array([0.0, 0.0, 0.0, 0.0, 0.0, tz]),
                false,
            )
            .unwrap();
        obs = s.obs;
    }
    let st = env.plant().unwrap().vehicle_state();
    let dot: f32 = st.att_q_ib.iter().zip(&q_start).map(|(a, b)| a * b).sum();
    let turned_deg = 2.0 * dot.abs().min(1.0).acos().to_degrees();
    assert!(
        turned_deg > 5.0,
        "the pulse turned the vehicle by {turned_deg} deg"
    );
    let rate = st
        .omega_body_radps
        .iter()
        .map(|w| w * w)
        .sum::<f32>()
        .sqrt();
    teacher.observe(&obs);
    let label = teacher.label(&env).unwrap();
    let torque = label[3..].iter().map(|t| t * t).sum::<f32>().sqrt();
    // Steering back to the first attitude would command a large torque; damping the residual
    // rate needs little.
    assert!(
        torque < 0.1,
        "torque label {torque} after a {turned_deg} deg turn at {rate} rad/s"
    );
}

#[test]
fn trn_023_standardized_bc_weighs_by_inverse_label_variance() {
    let mut pe = PlantEnv::new(EnvConfig::train(), sil_nav_config()).unwrap();
    let o = pe.reset(3, 0).unwrap();
    let samples = vec![
        (o.clone(), [1.0, 0.1, 0.0, 0.0, 0.5, 2.0]),
        (o.clone(), [-1.0, -0.1, 0.0, 0.0, 0.5, -2.0]),
    ];
    let w = label_weights(&samples, true);
    // Variances 1, 0.01, 0 (floored at 1e-3), 0, 0, 4.
    let want = [1.0, 100.0, 1000.0, 1000.0, 1000.0, 0.25];
    for (g, e) in w.iter().zip(&want) {
        assert!((g - e).abs() <= 1e-3 * e, "{w:?}");
    }
    assert_eq!(label_weights(&samples, false), [1.0; 6]);
    assert_eq!(label_weights(&[], true), [1.0; 6]);
}

/// TRN-024: within an encoder family the encoder and actor start bit-identical (the LSTM and
/// the VAE are registered after them), and BC + DAgger train nothing else, so the methods of a
/// family share one imitation phase (`aeronav train --imitation-from`).
#[test]
fn trn_024_an_encoder_family_starts_from_the_same_encoder_and_actor() {
    let families = [
        [Method::TaPpo, Method::TaPpoNoLstm, Method::TaPpoNoFdrm],
        [Method::PpoCnn, Method::TaPpoNoVit, Method::TaPpoNoVitNoLstm],
    ];
    for family in families {
        let agents: Vec<Agent> = family
            .iter()
            .map(|m| Agent::new(&agent_config(*m, Preset::Small).unwrap(), 7).unwrap())
            .collect();
        let shared = |a: &Agent| -> Vec<(String, Vec<f32>)> {
            a.store()
                .vars()
                .iter()
                .filter(|(n, _)| ["vit.", "cnn.", "actor."].iter().any(|p| n.starts_with(p)))
                .map(|(n, v)| {
                    (
                        n.clone(),
                        v.as_tensor().flatten_all().unwrap().to_vec1().unwrap(),
                    )
                })
                .collect()
        };
        let first = shared(&agents[0]);
        assert!(
            first.len() > 10,
            "{:?}: {} shared tensors",
            family[0],
            first.len()
        );
        for (m, a) in family.iter().zip(&agents).skip(1) {
            assert_eq!(
                shared(a),
                first,
                "{m:?} starts from another encoder or actor"
            );
        }
        // The critics differ (LSTM or not): the family shares the imitation phase only.
        let critic = |a: &Agent| a.store().num_params_under("critic.");
        assert_ne!(critic(&agents[0]), critic(&agents[1]));
    }
}

/// Samples at goal distances 0.4, 2.9 (under the 3 m radius) and 3.1, 50 m from one observation.
fn samples_at_distances() -> Vec<Sample> {
    let mut pe = PlantEnv::new(EnvConfig::train(), sil_nav_config()).unwrap();
    let o = pe.reset(3, 0).unwrap();
    [0.4f32, 2.9, 3.1, 50.0]
        .iter()
        .enumerate()
        .map(|(k, &d)| {
            let mut x = o.clone();
            x.nav.goal_pos_body_m = [0.6 * d, 0.0, 0.8 * d];
            (x, [0.1 * k as f32, -0.05, 0.02, 0.0, 0.01, -0.01])
        })
        .collect()
}

/// The actor's mean commands on `samples`, as bits.
fn mean_bits(net: &AgentNet, samples: &[Sample]) -> Vec<u32> {
    let obs: Vec<_> = samples.iter().map(|s| &s.0).collect();
    let z = net.encode(&obs).unwrap();
    let mu = net.actor().mean(&z).unwrap();
    mu.flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap()
        .iter()
        .map(|v| v.to_bits())
        .collect()
}

/// TRN-025: with `--bc-near-goal-m 3 --bc-near-goal-weight W` a sample under 3 m weighs W times
/// one beyond, the weights average 1; weight 1 leaves BC bit-identical to no weighting, another
/// weight changes it, and a weight that is not a positive finite number is refused.
#[test]
fn trn_025_near_goal_bc_weighting_weighs_the_final_approach() {
    let samples = samples_at_distances();
    let near = ProximityWeight {
        radius_m: 3.0,
        weight: 10.0,
    };
    let w = sample_weights(&samples, Some(near), None);
    // Raw weights 10, 10, 1, 1: mean 5.5.
    let want = [10.0 / 5.5, 10.0 / 5.5, 1.0 / 5.5, 1.0 / 5.5];
    for (g, e) in w.iter().zip(&want) {
        assert!((g - e).abs() <= 1e-6, "{w:?}");
    }
    assert_eq!(sample_weights(&samples, None, None), vec![1.0; 4]);

    let bc = |near_goal| BcConfig {
        epochs: 2,
        batch: 2,
        learning_rate: 1e-3,
        post_bc_std: 0.3,
        seed: 5,
        standardize: true,
        near_goal,
        near_obstacle: None,
    };
    let fit = |near_goal| {
        let net = small_vit_net(9);
        behaviour_clone(&net, &samples, &bc(near_goal), &|_, _| {})
            .map(|_| mean_bits(&net, &samples))
    };
    let plain = fit(None).unwrap();
    let unit = fit(Some(ProximityWeight {
        radius_m: 3.0,
        weight: 1.0,
    }))
    .unwrap();
    assert_eq!(
        plain, unit,
        "weight 1 must be the unweighted loss bit for bit"
    );
    assert_ne!(plain, fit(Some(near)).unwrap());
    for bad in [0.0, -1.0, f32::NAN, f32::INFINITY] {
        let r = fit(Some(ProximityWeight {
            radius_m: 3.0,
            weight: bad,
        }));
        assert!(r.is_err(), "weight {bad} accepted");
    }
}

/// TRN-032: with `--bc-near-obstacle-m R --bc-near-obstacle-weight W` a sample whose valid LiDAR
/// sweep has a return under R weighs W times one without (a blacked-out sweep never counts), the
/// near-goal weight multiplies it, the weights average 1; W = 1 is bit-identical to no
/// weighting, another weight changes BC; a weight that is not finite and positive is refused.
#[test]
fn trn_032_near_obstacle_bc_weighting_weighs_the_avoidance() {
    let mut samples = samples_at_distances();
    // Nearest returns 2.0, 3.9 (a blacked-out sweep), 4.1 and 20 m; goal distances as above.
    for (s, (range, valid)) in
        samples
            .iter_mut()
            .zip([(2.0f32, true), (3.9, false), (4.1, true), (20.0, true)])
    {
        // The grid the encoder reads stays the reset's; only what the weighting reads changes.
        let mut scan = (*s.0.obs.lidar).clone();
        scan.valid = valid;
        scan.points = vec![[0.0, 30.0, 0.0], [0.6 * range, 0.0, -0.8 * range]];
        s.0.obs.lidar = std::sync::Arc::new(scan);
    }
    let near = ProximityWeight {
        radius_m: 4.0,
        weight: 5.0,
    };
    let close = |w: &[f32], want: &[f32]| {
        w.iter()
            .zip(want)
            .all(|(g, e)| (g - e).abs() <= 1e-6 * e.max(1.0))
    };
    // Raw weights 5, 1, 1, 1: mean 2.
    let w = sample_weights(&samples, None, Some(near));
    assert!(close(&w, &[2.5, 0.5, 0.5, 0.5]), "{w:?}");
    // With near-goal ×10 under 3 m (samples 0 and 1): raw 50, 10, 1, 1, mean 15.5.
    let goal = ProximityWeight {
        radius_m: 3.0,
        weight: 10.0,
    };
    let w = sample_weights(&samples, Some(goal), Some(near));
    let want = [50.0 / 15.5, 10.0 / 15.5, 1.0 / 15.5, 1.0 / 15.5];
    assert!(close(&w, &want), "{w:?}");

    let fit = |near_obstacle| {
        let net = small_vit_net(9);
        let bc = BcConfig {
            epochs: 2,
            batch: 2,
            learning_rate: 1e-3,
            post_bc_std: 0.3,
            seed: 5,
            standardize: true,
            near_goal: None,
            near_obstacle,
        };
        behaviour_clone(&net, &samples, &bc, &|_, _| {}).map(|_| mean_bits(&net, &samples))
    };
    let plain = fit(None).unwrap();
    let unit = fit(Some(ProximityWeight {
        radius_m: 4.0,
        weight: 1.0,
    }))
    .unwrap();
    assert_eq!(
        plain, unit,
        "weight 1 must be the unweighted loss bit for bit"
    );
    assert_ne!(plain, fit(Some(near)).unwrap());
    for (radius_m, weight) in [
        (4.0, 0.0),
        (4.0, f32::NAN),
        (-1.0, 5.0),
        (f32::INFINITY, 5.0),
    ] {
        let r = fit(Some(ProximityWeight { radius_m, weight }));
        assert!(r.is_err(), "radius {radius_m} weight {weight} accepted");
    }
}
