//! Writes the parity fixture: a tiny TA-PPO agent's weights and a batch of inputs, which
//! `python/parity/models_parity.py` (an independent NumPy implementation) turns into reference
//! outputs that `tests/parity.rs` checks on every `cargo test`.
//!
//! cargo run -p aeronav-models --example parity_fixture
//! python3 python/parity/models_parity.py models/tests/data

use std::collections::HashMap;
use std::path::Path;

use aeronav_models::config::{
    ActorCriticConfig, AgentConfig, EncoderConfig, PerceptionConfig, Preset, VaeConfig,
};
use aeronav_models::features::{IMU_FEATURES, RADIATION_FEATURES};
use aeronav_models::rng::SplitMix64;
use aeronav_models::Agent;
use candle_core::{Device, Tensor};

/// The fixture's config: every part of TA-PPO at a size whose files stay small in git.
pub fn tiny() -> AgentConfig {
    AgentConfig {
        preset: Preset::Custom,
        encoder: EncoderConfig::Vit(PerceptionConfig {
            camera_res: [32, 32],
            lidar_patch: [8, 8, 8],
            d_model: 32,
            n_layers: 2,
            n_heads: 4,
            d_ff: 64,
            ..PerceptionConfig::small()
        }),
        actor_critic: ActorCriticConfig {
            z_dim: 32,
            actor_hidden: 16,
            critic_hidden: 16,
            lstm_hidden: 16,
            ..ActorCriticConfig::small()
        },
        vae: Some(VaeConfig {
            z_dim: 32,
            hidden: 16,
            latent: 4,
            beta_kl: 0.5,
        }),
        channel_vae: Some(VaeConfig {
            z_dim: 32,
            hidden: 16,
            latent: 4,
            beta_kl: 0.5,
        }),
        obs_norm: None,
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    std::fs::create_dir_all(&dir)?;
    let agent = Agent::new(&tiny(), 2026)?;
    agent.save(&dir.join("parity_weights.safetensors"))?;
    let mut rng = SplitMix64::new(7);
    let b = 2;
    let mut t = |shape: &[usize]| -> candle_core::Result<Tensor> {
        let n: usize = shape.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.next_f32()).collect();
        Tensor::from_vec(v, shape, &Device::Cpu)
    };
    let mut inputs = HashMap::new();
    inputs.insert("lidar".to_string(), t(&[b, 32, 32, 8])?);
    inputs.insert("camera".to_string(), t(&[b, 32, 32, 4])?);
    inputs.insert("imu".to_string(), t(&[b, IMU_FEATURES])?);
    inputs.insert("radiation".to_string(), t(&[b, RADIATION_FEATURES])?);
    inputs.insert("action".to_string(), t(&[b, 6])?);
    candle_core::safetensors::save(&inputs, dir.join("parity_inputs.safetensors"))?;
    println!("wrote {}", dir.display());
    Ok(())
}
