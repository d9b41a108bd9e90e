//! Trainers: PPO with the LSTM critic for TA-PPO, its ablations and vanilla PPO-CNN,
//! SAC with the CNN encoder, and the toy task their tests learn. See `docs/training.md`.

pub mod calibrate;
pub mod dagger;
pub mod diag_plot;
pub mod error;
pub mod imitation_record;
pub mod methods;
pub mod monitor_cal;
pub mod optim;
pub mod perception;
pub mod plant;
pub mod ppo;
pub mod privileged;
pub mod progress;
pub mod report;
pub mod rng;
pub mod sac;
pub mod select;
pub mod step;
pub mod teacher;
pub mod tensorboard;
pub mod toy;
pub mod vae_fit;

pub use error::{Result, TrainError};
pub use step::EnvStep;
