//! The TA-PPO networks in candle (SPEC §3, §4): the Transformer Perception Module (four
//! tokenizers + ViT → z_perct), the PPO actor with its LSTM critic, the VAE fault detector, the
//! CNN / SAC baselines, strict safetensors I/O and the flight-loop inference runtime.
//!
//! Uses only the flight core's interface types (`fsw::icd`). Every network trains through
//! differentiable primitives (SPEC §7: candle-nn's fused LayerNorm and `softmax_last_dim` drop
//! gradients), and every initial weight comes from a seeded generator, so the same seed builds
//! the same network bit for bit.

pub mod actor_critic;
pub mod agent;
pub mod channel_vae;
pub mod cnn;
pub mod config;
pub mod detector;
pub mod doc_table;
pub mod encoder;
pub mod error;
pub mod features;
pub mod fixed_memory;
pub mod heap;
pub mod kernels;
pub mod layers;
pub mod obs_norm;
pub mod params;
pub mod rng;
pub mod runtime;
pub mod sac;
pub mod sac_runtime;
pub mod shards;
pub mod threads;
pub mod tokenizers;
pub mod vae;
pub mod vit;
pub mod weights;

pub use agent::Agent;
pub use config::{AgentConfig, Preset};
pub use error::{ModelError, Result};
pub use fixed_memory::FixedRuntime;
pub use fsw::icd;
pub use runtime::{Decision, InferenceRuntime};
pub use sac_runtime::SacRuntime;
// The trainers build losses and optimizer steps on the same candle the networks use.
pub use candle_core;
