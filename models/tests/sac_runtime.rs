//! The SAC-CNN flight runtime: file format, wrong-kind rejection, deterministic mean action.

use std::path::Path;

use aeronav_models::config::{AgentConfig, Preset, SacConfig};
use aeronav_models::features::Observation;
use aeronav_models::params::ParamMode;
use aeronav_models::sac::SacNetworks;
use aeronav_models::weights::WeightsError;
use aeronav_models::{Agent, ModelError, SacRuntime};
use fsw::icd::{ImuSample, NavEstimate, RadiationSample};

fn obs<'a>(lidar: &'a [f32], camera: &'a [f32]) -> Observation<'a> {
    Observation {
        lidar,
        camera,
        imu: ImuSample {
            gyro_radps: [0.01, 0.0, -0.02],
            accel_mps2: [0.01, 0.05, 0.0],
            mag_ref_body: [1.0, 0.0, 0.0],
            valid: true,
        },
        nav: NavEstimate {
            goal_pos_body_m: [90.0, 5.0, -3.0],
            vel_body_mps: [0.4, 0.0, 0.1],
            att_q_ib: [1.0, 0.0, 0.0, 0.0],
            valid: true,
            ..NavEstimate::default()
        },
        radiation: RadiationSample {
            dose_rate_ugy_s: 2.0,
            valid: true,
        },
    }
}

#[test]
fn trn_060_sac_runtime_loads_the_sac_format_and_flies_tanh_mu() {
    let nets = SacNetworks::new(&SacConfig::new(Preset::Small), 31).unwrap();
    let bytes = nets.to_bytes().unwrap();
    let mut rt = SacRuntime::from_bytes(&bytes).unwrap();
    assert_eq!(rt.networks().store().mode(), ParamMode::Inference);
    let lidar: Vec<f32> = (0..rt.lidar_len()).map(|i| (i % 3) as f32).collect();
    let camera: Vec<f32> = (0..rt.camera_len()).map(|i| (i % 7) as f32 / 7.0).collect();
    let o = obs(&lidar, &camera);
    rt.reset_episode().unwrap();
    let a = rt.decide(&o).unwrap().to_array();
    assert_eq!(a, rt.decide(&o).unwrap().to_array(), "deterministic");
    // MOD-034: the split decision is the same action; `act` needs a perceived frame, once.
    assert!(matches!(rt.act(), Err(ModelError::NotPerceived)));
    rt.perceive(&o).unwrap();
    assert_eq!(rt.act().unwrap().to_array(), a);
    assert!(matches!(rt.act(), Err(ModelError::NotPerceived)));
    assert!(a.iter().all(|v| v.abs() < 1.0));
    // The same action as tanh(μ) of the training networks on that input.
    let x = aeronav_models::tokenizers::PerceptionInput {
        lidar: candle_core::Tensor::from_slice(&lidar, (1, 32, 32, 8), &candle_core::Device::Cpu)
            .unwrap(),
        camera: candle_core::Tensor::from_slice(&camera, (1, 80, 96, 4), &candle_core::Device::Cpu)
            .unwrap(),
        imu: candle_core::Tensor::from_slice(
            &aeronav_models::features::imu_features(&o.imu, &o.nav),
            (1, aeronav_models::features::IMU_FEATURES),
            &candle_core::Device::Cpu,
        )
        .unwrap(),
        radiation: candle_core::Tensor::from_slice(
            &aeronav_models::features::radiation_features(&o.radiation),
            (1, 2),
            &candle_core::Device::Cpu,
        )
        .unwrap(),
    };
    let mu = nets
        .actor
        .mean_action(&nets.encoder.forward(&x).unwrap())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    for (p, q) in a.iter().zip(&mu) {
        assert!((p - q).abs() < 1e-6, "{p} vs {q}");
    }
    // Bad input is a typed error, not a panic.
    assert!(matches!(
        rt.decide(&obs(&lidar[1..], &camera)),
        Err(ModelError::Input { name: "lidar", .. })
    ));
}

#[test]
fn trn_061_sac_runtime_rejects_another_kind_of_file_with_a_typed_error() {
    let agent = Agent::new(&AgentConfig::vanilla_ppo(Preset::Small), 2).unwrap();
    let err = SacRuntime::from_bytes(&agent.to_bytes().unwrap()).unwrap_err();
    assert!(
        matches!(
            &err,
            ModelError::Weights(WeightsError::WrongKind { expected, found })
                if expected == "sac" && found == "agent"
        ),
        "{err:?}"
    );
    assert!(matches!(
        SacRuntime::from_bytes(b"not a weights file"),
        Err(ModelError::Weights(_))
    ));
    assert!(matches!(
        SacRuntime::load(Path::new("/nonexistent/sac-cnn.safetensors")),
        Err(ModelError::Weights(WeightsError::Io { .. }))
    ));
}

#[test]
fn trn_062_shipped_sac_cnn_weights_load_in_the_runtime() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/sac-cnn.safetensors");
    let mut rt = SacRuntime::load(&path).unwrap();
    let lidar = vec![0.0f32; rt.lidar_len()];
    let camera = vec![0.0f32; rt.camera_len()];
    let a = rt.decide(&obs(&lidar, &camera)).unwrap().to_array();
    assert!(a.iter().all(|v| v.is_finite() && v.abs() <= 1.0));
}
