//! SAC with the CNN encoder (the SAC-CNN baseline of Table I), and the same core on the
//! toy task. See `docs/training_sac.md`.
//!
//! [`core`] is the update rule, generic over [`nets::SacNets`]; [`trainer`] the run (teacher
//! warm start, behaviour cloning, DAgger ([`dagger`]), critic warm-up, online SAC), its CSV rows and checkpoints;
//! [`plant_env`] the real plant with the SIL's navigation filter and MPC teacher; [`toy_env`]
//! the double integrator.

pub mod cnn_nets;
pub mod core;
pub mod dagger;
pub mod job;
pub mod nets;
pub mod plant_env;
pub mod replay;
pub mod toy_env;
pub mod trainer;

#[cfg(test)]
mod online_tests;
#[cfg(test)]
mod tests;

pub use self::core::{
    ActorBc, ActorTerm, Awr, BcLoss, SacHyper, SacLearner, UpdateParts, UpdateStats,
};
pub use dagger::{SacDagger, SacDaggerRound};
pub use trainer::{LogRow, Phase, Progress, SacEnv, SacRunConfig, SacTrainer, CSV_HEADER};
