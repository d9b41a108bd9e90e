//! PPO on the real plant (issue 8): the trainer's observation is the SIL pilot's, teacher data
//! replays exactly, and one PPO iteration runs on the plant with a small agent.

use aeronav_sim::sil::obs_bridge::fill_bulk;
use aeronav_sim::sil::Method;
use aeronav_sim::train::methods::agent_config;
use aeronav_sim::train::plant::{sil_nav_config, AgentNet, PlantEnv};
use aeronav_sim::train::ppo::{Ppo, PpoConfig, TrainEnv};
use aeronav_sim::train::teacher::{collect, replay, TeacherConfig};
use aeronav_sim::{Env, EnvConfig};
use gnc::attitude::quat_from_icd;
use gnc::nav::NavFilter;
use models::{Agent, Preset};

#[test]
fn trn_018_trainer_sees_what_the_sil_pilot_sees() {
    let cfg = EnvConfig::train();
    let mut pe = PlantEnv::new(cfg.clone(), sil_nav_config()).unwrap();
    let got = pe.reset(77, 0).unwrap();
    // The executive's way (sil::executive::fly): release attitude prior, then one filter step.
    let mut env = Env::new(cfg.clone()).unwrap();
    env.set_training_timesteps(0);
    let (obs, _) = env.reset(77);
    let q0 = quat_from_icd(&env.plant().unwrap().vehicle_state().att_q_ib).unwrap();
    let mut nav = NavFilter::new(sil_nav_config(), q0).unwrap();
    let est = nav.step(&obs.frame).estimate;
    assert_eq!(got.nav, est);
    assert_eq!(got.obs, obs);
    let net = AgentNet::new(
        Agent::new(&agent_config(Method::PpoCnn, Preset::Small).unwrap(), 1).unwrap(),
    )
    .unwrap();
    let input = net.input(&[&got]).unwrap();
    let mut lidar = vec![0.0f32; 32 * 32 * 8];
    let mut camera = vec![0.0f32; cfg.sensors.camera.width * cfg.sensors.camera.height * 4];
    assert!(fill_bulk(&obs, &mut lidar, &mut camera));
    let l: Vec<f32> = input.lidar.flatten_all().unwrap().to_vec1().unwrap();
    let c: Vec<f32> = input.camera.flatten_all().unwrap().to_vec1().unwrap();
    assert_eq!(l, lidar);
    assert_eq!(c, camera);
}

#[test]
fn trn_019_teacher_data_replays_bit_for_bit() {
    let env = EnvConfig::train();
    let cfg = TeacherConfig {
        episodes: 2,
        stride: 3,
        max_steps: 9,
        perturb_sigma: 0.2,
        seed: 5,
    };
    let a = collect(&env, &cfg, &|_| {}).unwrap();
    let b = collect(&env, &cfg, &|_| {}).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.samples(), 6);
    assert!(a.episodes.iter().all(|e| e.flown.len() == 9 * 6));
    let r1 = replay(&env, sil_nav_config(), &a).unwrap();
    let r2 = replay(&env, sil_nav_config(), &a).unwrap();
    assert_eq!(r1.len(), 6);
    for ((o1, l1), (o2, l2)) in r1.iter().zip(&r2) {
        assert_eq!(o1.obs, o2.obs);
        assert_eq!(o1.nav, o2.nav);
        assert_eq!(l1, l2);
    }
    // The labels are the teacher's commands, within the actuator range.
    assert!(r1.iter().all(|(_, l)| l.iter().all(|x| x.abs() <= 1.0)));
}

#[test]
fn trn_020_one_ppo_iteration_on_the_plant() {
    let ac = agent_config(Method::PpoCnn, Preset::Small).unwrap();
    let net = AgentNet::new(Agent::new(&ac, 3).unwrap()).unwrap();
    let cfg = PpoConfig {
        n_envs: 2,
        n_steps: 4,
        seq_len: 1,
        n_epochs: 1,
        minibatch_size: 4,
        ..PpoConfig::paper(8, 3)
    };
    let envs = (0..2)
        .map(|_| PlantEnv::new(EnvConfig::train(), sil_nav_config()).unwrap())
        .collect();
    let mut ppo = Ppo::new(cfg, net, envs).unwrap();
    let row = ppo.iterate().unwrap();
    assert_eq!(row.timesteps, 8);
    assert_eq!(ppo.last_stats().first_minibatch_max_ratio_dev, 0.0);
    assert!(row.policy_loss.is_finite() && row.value_loss.is_finite() && row.entropy.is_finite());
    assert!(ppo.finished());
}
