//! The TA-PPO networks in candle: ViT perception, actor with LSTM critic, VAE detector, baselines, safetensors I/O (issue 4).
//!
//! Only the crate boundary exists so far; the issue named above fills it. It may use the
//! flight core's interface types (`fsw::icd`) and nothing of the flight core's internals.

pub use fsw::icd;
