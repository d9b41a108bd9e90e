//! PPO on the real plant: the trainer's observation is the SIL pilot's, teacher data
//! replays exactly, and one PPO iteration runs on the plant with a small agent.

use gnc::attitude::quat_from_icd;
use gnc::nav::NavFilter;
use models::{Agent, Preset};
use sim_harness::sil::Method;
use sim_harness::{Env, EnvConfig};
use stack::bridge::fill_bulk;
use train::methods::agent_config;
use train::plant::{sil_nav_config, AgentNet, PlantEnv};
use train::ppo::{Ppo, PpoConfig, TrainEnv};
use train::teacher::{collect, replay, Approach, TeacherConfig, TeacherData};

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
        approach: Approach::ConstantDeceleration,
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

/// TRN-033: a teacher file records its MPC's final approach and reads it back; a file without
/// the field (written before it existed, as the shipped exponential one was) reads as the
/// exponential approach its teacher flew; the shipped constant-deceleration file says so;
/// outside the carrot distance the two teachers label alike.
#[test]
fn trn_033_teacher_file_records_its_approach() {
    let env = EnvConfig::train();
    let cfg = |approach| TeacherConfig {
        episodes: 1,
        stride: 1,
        max_steps: 3,
        perturb_sigma: 0.0,
        seed: 5,
        approach,
    };
    let cd = collect(&env, &cfg(Approach::ConstantDeceleration), &|_| {}).unwrap();
    let path = std::env::temp_dir().join(format!("aeronav-trn033-{}.json", std::process::id()));
    cd.save(&path).unwrap();
    let back = TeacherData::load(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    assert_eq!(back, cd);
    assert_eq!(back.cfg.approach, Approach::ConstantDeceleration);
    // A file written before the field existed reads as the exponential approach.
    let mut legacy = serde_json::to_value(&cd).unwrap();
    legacy["cfg"]
        .as_object_mut()
        .unwrap()
        .remove("approach")
        .unwrap();
    let legacy: TeacherData = serde_json::from_value(legacy).unwrap();
    assert_eq!(legacy.cfg.approach, Approach::Exponential);
    assert_eq!(legacy.episodes, cd.episodes);
    // The shipped exponential file (sac-cnn's teacher) is one of those; the PPO methods'
    // teacher records the constant deceleration it flew.
    let teachers =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/weights/teacher");
    for (file, approach) in [
        ("mpc-teacher.json", Approach::Exponential),
        (
            "mpc-teacher-constant-deceleration.json",
            Approach::ConstantDeceleration,
        ),
    ] {
        let t = TeacherData::load(&teachers.join(file)).unwrap();
        assert_eq!(t.cfg.approach, approach, "{file}");
        assert_eq!(t.episodes.len(), 16, "{file}");
    }
    // Outside the 15 m carrot both teachers command the same; the episode starts 90-110 m out.
    let expo = collect(&env, &cfg(Approach::Exponential), &|_| {}).unwrap();
    assert_eq!(expo.episodes[0].labels, cd.episodes[0].labels);
}

/// One-iteration-sized PPO on two plants: 2 environments × 4 steps, one epoch of one
/// minibatch, `total` timesteps.
fn tiny_plant_ppo(total: u64) -> PpoConfig {
    PpoConfig {
        n_envs: 2,
        n_steps: 4,
        seq_len: 1,
        n_epochs: 1,
        minibatch_size: 4,
        ..PpoConfig::paper(total, 3)
    }
}

fn two_plants() -> Vec<PlantEnv> {
    (0..2)
        .map(|_| PlantEnv::new(EnvConfig::train(), sil_nav_config()).unwrap())
        .collect()
}

#[test]
fn trn_020_one_ppo_iteration_on_the_plant() {
    let ac = agent_config(Method::PpoCnn, Preset::Small).unwrap();
    let net = AgentNet::new(Agent::new(&ac, 3).unwrap()).unwrap();
    let mut ppo = Ppo::new(tiny_plant_ppo(8), net, two_plants()).unwrap();
    let row = ppo.iterate().unwrap();
    assert_eq!(row.timesteps, 8);
    assert_eq!(ppo.last_stats().first_minibatch_max_ratio_dev, 0.0);
    assert!(row.policy_loss.is_finite() && row.value_loss.is_finite() && row.entropy.is_finite());
    assert!(ppo.finished());
}

/// TRN-081: with `critic_privileged` the critic reads z ‖ the simulator's privileged state:
/// its value moves with that state while the actor's output does not (the actor, which flies,
/// never reads it); a PPO iteration on the plant trains it; the weight file records the width
/// and reads back into the same network, and a file without it carries no such key.
#[test]
fn trn_081_asymmetric_critic_reads_the_truth_and_the_actor_does_not() {
    use candle_core::Tensor;
    use train::ppo::PolicyNet;
    use train::privileged::PRIVILEGED_FEATURES;
    let mut ac = agent_config(Method::TaPpoNoFdrm, Preset::Small).unwrap();
    assert!(!ac.to_json().contains("critic_privileged"));
    ac.actor_critic.critic_privileged = PRIVILEGED_FEATURES;
    let net = AgentNet::new(Agent::new(&ac, 3).unwrap()).unwrap();
    let mut pe = two_plants().remove(0);
    let o = pe.reset(4_611_686_018_427_387_904 + 9, 0).unwrap();
    let mut moved = o.clone();
    moved.privileged[0] += 0.5;
    let z = net.encode(&[&o, &moved]).unwrap();
    let x = net.critic_input(&z, &[&o, &moved]).unwrap();
    assert_eq!(x.dims(), &[2, z.dim(1).unwrap() + PRIVILEGED_FEATURES]);
    let start = Tensor::ones((1, 2), candle_core::DType::F32, z.device()).unwrap();
    let init = net.critic().initial_state(2).unwrap();
    let (v, _) = net
        .value_sequence(&z, &[&o, &moved], 1, 2, &start, &init)
        .unwrap();
    let v: Vec<f32> = v.to_vec1().unwrap();
    assert_ne!(v[0], v[1], "the critic ignores the privileged state");
    let mean: Vec<Vec<f32>> = net.actor().mean(&z).unwrap().to_vec2().unwrap();
    assert_eq!(mean[0], mean[1], "the actor read the privileged state");

    let dir = std::env::temp_dir().join(format!("aeronav-trn081-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("asym.safetensors");
    let mut ppo = Ppo::new(tiny_plant_ppo(8), net, two_plants()).unwrap();
    let row = ppo.iterate().unwrap();
    assert!(row.value_loss.is_finite() && row.policy_loss.is_finite());
    ppo.net().agent().save(&path).unwrap();
    let back = Agent::load(&path).unwrap();
    assert_eq!(
        back.config().actor_critic.critic_privileged,
        PRIVILEGED_FEATURES
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// TRN-081: the `ta-ppo-no-fdrm` file written beside an asymmetric `ta-ppo` keeps the critic's
/// width and every parameter of the encoder, actor and critic.
#[test]
fn trn_081_the_no_fdrm_copy_keeps_the_asymmetric_critic() {
    use train::privileged::PRIVILEGED_FEATURES;
    let mut ac = agent_config(Method::TaPpo, Preset::Small).unwrap();
    ac.actor_critic.critic_privileged = PRIVILEGED_FEATURES;
    let full = Agent::new(&ac, 4).unwrap();
    let dir = std::env::temp_dir().join(format!("aeronav-trn081-nofdrm-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let trained = dir.join("trained.safetensors");
    full.save(&trained).unwrap();
    train::ppo::ship::write_without_fdrm(
        &trained,
        &dir,
        serde_json::json!({}),
        &train::progress::Silent,
    )
    .unwrap();
    let copy = Agent::load(&Method::TaPpoNoFdrm.weights_path(&dir)).unwrap();
    assert_eq!(
        copy.config().actor_critic.critic_privileged,
        PRIVILEGED_FEATURES
    );
    for (name, var) in copy.store().vars() {
        let src = full.store().vars().get(name).unwrap();
        let (a, b): (Vec<f32>, Vec<f32>) = (
            var.as_tensor().flatten_all().unwrap().to_vec1().unwrap(),
            src.as_tensor().flatten_all().unwrap().to_vec1().unwrap(),
        );
        assert_eq!(a, b, "{name}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// TRN-029: the rollout's encoder in shards (one group of environments per rayon thread)
/// gives the batched call's z: bit for bit in one shard; in several, bit for bit for the ViT
/// (row by row throughout) on an AVX2 host, and within 1e-6 of the largest component for the
/// CNN, and for the ViT on an AVX-512 host, whose GEMM kernels sum in another order when the
/// batch has other rows. The shard count is a run setting, so a run's bits do not depend on
/// the thread count either way.
#[test]
fn trn_029_sharded_rollout_encoding_is_the_batched_encoding() {
    use train::ppo::trainer::encode_in_shards;
    use train::ppo::PolicyNet;
    #[cfg(target_arch = "x86_64")]
    let avx512 = std::arch::is_x86_feature_detected!("avx512f");
    #[cfg(not(target_arch = "x86_64"))]
    let avx512 = false;
    for method in [Method::TaPpo, Method::PpoCnn] {
        let net =
            AgentNet::new(Agent::new(&agent_config(method, Preset::Small).unwrap(), 5).unwrap())
                .unwrap();
        let obs: Vec<_> = (0..3)
            .map(|s| {
                let mut pe = PlantEnv::new(EnvConfig::train(), sil_nav_config()).unwrap();
                pe.reset(100 + s, 0).unwrap()
            })
            .collect();
        let flat =
            |t: candle_core::Tensor| -> Vec<f32> { t.flatten_all().unwrap().to_vec1().unwrap() };
        let batched = flat(net.encode(&obs.iter().collect::<Vec<_>>()).unwrap());
        let scale = batched.iter().fold(0f32, |m, x| m.max(x.abs()));
        assert!(scale > 0.0);
        for shards in [1, 2, 3] {
            let z = flat(encode_in_shards(&net, &obs, shards).unwrap());
            assert_eq!(z.len(), batched.len());
            if shards == 1 || (method == Method::TaPpo && !avx512) {
                let same = z
                    .iter()
                    .zip(&batched)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{method:?}, {shards} shards: not bit for bit");
            } else {
                let err = z
                    .iter()
                    .zip(&batched)
                    .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
                assert!(
                    err <= 1e-6 * scale,
                    "{method:?}, {shards} shards: off by {err}"
                );
            }
        }
    }
}

/// TRN-030: PPO on the plant with the ViT agent, minibatches in two gradient shards, gives the
/// same log and the same parameters bit for bit on one, two and three rayon threads (the GEMMs,
/// our kernels' threading and the shards all leave the bits alone).
#[test]
fn trn_030_plant_training_is_the_same_on_any_thread_count() {
    let cfg = PpoConfig {
        n_envs: 2,
        n_steps: 16,
        seq_len: 8,
        n_epochs: 1,
        minibatch_size: 16,
        grad_shards: 2,
        ..PpoConfig::paper(32, 4)
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let ac = agent_config(Method::TaPpo, Preset::Small).unwrap();
            let net = AgentNet::new(Agent::new(&ac, 4).unwrap()).unwrap();
            let envs = (0..2)
                .map(|_| PlantEnv::new(EnvConfig::train(), sil_nav_config()).unwrap())
                .collect();
            let mut ppo = Ppo::new(cfg.clone(), net, envs).unwrap();
            ppo.iterate().unwrap();
            ppo
        })
    };
    let params = |p: &Ppo<AgentNet, PlantEnv>| -> Vec<u32> {
        use train::ppo::PolicyNet;
        p.net().params().bits_under("").unwrap()
    };
    let one = run(1);
    for threads in [2, 3] {
        let other = run(threads);
        assert!(
            one.rows()[0].same_numbers(&other.rows()[0]),
            "{threads} threads: log"
        );
        assert!(
            params(&one) == params(&other),
            "{threads} threads: parameters"
        );
    }
}

/// TRN-034: every learned method has shipped weights in `models/weights/`, the
/// folder `aeronav sil` reads by default; each loads into the SIL's pilot for the training plant's
/// sensors, carries a detector exactly when the method has a fault module (with a calibration
/// that gives a latch), has a manifest naming the method whose config is the config inside the
/// weights file, and flies four seconds (boot, then Nominal, possibly by way of SafeHold and
/// MpcFallback) with its inference Ok on every cycle.
#[test]
fn trn_034_every_shipped_method_loads_and_flies_from_the_default_folder() {
    use sim_harness::config::FaultConfig;
    use sim_harness::sil::campaign::DEFAULT_WEIGHTS_DIR;
    use sim_harness::sil::{run_episode, SilConfig};
    use stack::calibration::DetectorCalibration;
    use stack::pilot::LearnedPilot;

    let evaluation = SilConfig::evaluation(EnvConfig::train());
    assert_eq!(
        evaluation.stack.weights_dir,
        std::path::Path::new(DEFAULT_WEIGHTS_DIR)
    );
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(DEFAULT_WEIGHTS_DIR);
    let learned: Vec<Method> = Method::ALL
        .into_iter()
        .filter(|m| m.needs_weights())
        .collect();
    assert_eq!(
        learned.len(),
        8,
        "ta-ppo, ppo-cnn, sac-cnn, four ablations and ta-ppo-fused (ta-ppo's weights)"
    );
    for m in learned {
        let path = m.weights_path(&dir);
        m.check_available(&dir).unwrap_or_else(|e| panic!("{e}"));
        let pilot = LearnedPilot::load(m, &path, stack::SensorPreset::Train.camera_size())
            .unwrap_or_else(|e| panic!("{}: {e}", m.name()));
        assert_eq!(pilot.has_detector(), m.has_fault_module(), "{}", m.name());
        if m.has_fault_module() {
            let cal = m.calibration_path(&dir);
            let c = DetectorCalibration::load(&cal).unwrap_or_else(|e| panic!("{e}"));
            c.latch_config(&cal).unwrap_or_else(|e| panic!("{e}"));
        }

        let manifest: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(
                dir.join(format!("{}.manifest.json", m.weights_method().name())),
            )
            .unwrap_or_else(|e| panic!("{}: no manifest: {e}", m.name())),
        )
        .expect("manifest is JSON");
        assert_eq!(manifest["method"], m.weights_method().name());
        let file = models::weights::parse(&std::fs::read(&path).expect("weights")).expect("parse");
        let inside: serde_json::Value =
            serde_json::from_str(file.meta(models::weights::META_CONFIG).expect("config"))
                .expect("config is JSON");
        let stated = if m == Method::SacCnn {
            &manifest["config"]["networks"]
        } else {
            &manifest["config"]
        };
        assert_eq!(
            stated,
            &inside,
            "{}: manifest config vs the file's",
            m.name()
        );
        for key in ["preset", "timesteps", "seeds", "commit", "run"] {
            assert!(
                !manifest[key].is_null(),
                "{}: manifest lacks {key}",
                m.name()
            );
        }

        // Four seconds: the longest fault-free way into Nominal is Boot (1 s), then SafeHold's
        // and MpcFallback's dwells (1 s each) when the detector scores above τ at rest
        // (BootDegraded; docs/detector.md "Where the false alarms start"), as the shipped ViT
        // detectors do on this seed.
        let mut cfg = evaluation.clone();
        cfg.stack.weights_dir = dir.clone();
        cfg.env.max_steps = 80;
        cfg.env.faults = FaultConfig::none();
        let ep = run_episode(m, &cfg, 500_123).unwrap_or_else(|e| panic!("{}: {e}", m.name()));
        assert_eq!(ep.rows.len(), 80);
        assert!(
            ep.rows.iter().all(|r| r.policy_status == 0),
            "{}: inference Ok every cycle",
            m.name()
        );
        assert!(
            ep.rows
                .iter()
                .any(|r| r.mode == fsw::Mode::Nominal && r.source == 1),
            "{}: π_θ flies",
            m.name()
        );
    }
}

/// TRN-067: with `--obs-norm` the input statistics follow the training data.
/// Behaviour cloning sets them to its samples' moments; a PPO iteration merges its rollout once
/// its update is done (so the first minibatch's ratio is still exactly 1, and the statistics
/// count every step); a run resumed from a checkpoint continues bit for bit, statistics
/// included.
#[test]
fn trn_067_input_statistics_follow_bc_data_and_ppo_rollouts() {
    use models::obs_norm::ObsNormConfig;
    use train::ppo::checkpoint;
    use train::teacher::{behaviour_clone, BcConfig};

    let mut ac = agent_config(Method::PpoCnn, Preset::Small).unwrap();
    ac.obs_norm = Some(ObsNormConfig::standard());
    let env = EnvConfig::train();
    let data = collect(
        &env,
        &TeacherConfig {
            episodes: 1,
            stride: 3,
            max_steps: 9,
            perturb_sigma: 0.2,
            seed: 5,
            approach: Approach::ConstantDeceleration,
        },
        &|_| {},
    )
    .unwrap();
    let samples = replay(&env, sil_nav_config(), &data).unwrap();
    let net = AgentNet::new(Agent::new(&ac, 3).unwrap()).unwrap();
    let stats = |net: &AgentNet| net.agent().encoder.obs_norm().unwrap().stats().unwrap();
    assert_eq!(stats(&net)[0][0], 0.0, "unfitted at the start");
    let bc = BcConfig {
        epochs: 1,
        batch: 2,
        learning_rate: 1e-3,
        post_bc_std: 0.3,
        seed: 1,
        standardize: false,
        near_goal: None,
        near_obstacle: None,
    };
    behaviour_clone(&net, &samples, &bc, &|_, _| {}).unwrap();
    let obs: Vec<_> = samples.iter().map(|s| &s.0).collect();
    let raw = net.input(&obs).unwrap();
    let lidar: Vec<f32> = raw.lidar.flatten_all().unwrap().to_vec1().unwrap();
    let n = lidar.len() as f64;
    let mean = lidar.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
    let depth: Vec<f32> = raw
        .camera
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap()
        .into_iter()
        .skip(3)
        .step_by(4)
        .collect();
    let depth_mean = depth.iter().map(|&x| f64::from(x)).sum::<f64>() / depth.len() as f64;
    let s = stats(&net);
    assert_eq!(s[0][0], samples.len() as f32);
    assert!((f64::from(s[0][1]) - mean).abs() <= 1e-6 * mean.abs().max(1.0));
    assert!(depth_mean > 1.0, "depth is metres: {depth_mean}");
    assert!((f64::from(s[4][1]) - depth_mean).abs() <= 1e-5 * depth_mean);

    let cfg = tiny_plant_ppo(16);
    let envs = two_plants;
    let bytes = net.agent().to_bytes().unwrap();
    let fresh = || AgentNet::new(Agent::from_bytes(&bytes).unwrap()).unwrap();
    let mut straight = Ppo::new(cfg.clone(), fresh(), envs()).unwrap();
    straight.iterate().unwrap();
    assert_eq!(straight.last_stats().first_minibatch_max_ratio_dev, 0.0);
    let after_one = stats(straight.net());
    assert_eq!(after_one[0][0], (samples.len() + 8) as f32);
    assert_ne!(after_one[0][1], s[0][1], "the rollout moved the mean");
    let dir = std::env::temp_dir().join(format!("aeronav-trn067-{}", std::process::id()));
    checkpoint::save(&straight, &dir).unwrap();
    straight.iterate().unwrap();
    assert_eq!(stats(straight.net())[0][0], (samples.len() + 16) as f32);
    let mut resumed = checkpoint::load(&dir, fresh(), envs()).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(stats(resumed.net()), after_one);
    resumed.iterate().unwrap();
    assert!(straight.rows()[1].same_numbers(&resumed.rows()[1]));
    assert_eq!(
        straight.net().agent().store().bits_under("").unwrap(),
        resumed.net().agent().store().bits_under("").unwrap()
    );
}
