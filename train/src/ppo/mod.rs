//! PPO (SPEC §3: clip 0.2, GAE λ 0.95, γ 0.99, entropy 0.01) generic over the network
//! ([`net::PolicyNet`]) and the environment ([`env::TrainEnv`]).

pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod diagnostics;
pub mod env;
pub mod gae;
pub mod job;
pub mod loss;
pub mod net;
pub mod probe;
pub mod ship;
pub mod trainer;

pub use config::{EncoderTraining, PpoConfig, PpoSizes};
pub use env::{EnvStep, ToyEnv, TrainEnv};
pub use net::{PolicyNet, ToyNet};
pub use trainer::{LogRow, Ppo, LOG_HEADER};
