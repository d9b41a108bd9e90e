//! The trainers' typed errors.

use thiserror::Error;

/// Why training could not go on.
#[derive(Debug, Error)]
pub enum TrainError {
    /// A setting that cannot work (e.g. a rollout not divisible into sequences).
    #[error("invalid training config: {0}")]
    Config(String),
    /// The networks failed.
    #[error("model: {0}")]
    Model(#[from] models::ModelError),
    /// candle failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// The plant failed.
    #[error("plant: {0}")]
    Sim(#[from] sim_harness::error::SimError),
    /// A weights file or checkpoint problem.
    #[error("weights: {0}")]
    Weights(#[from] models::weights::WeightsError),
    /// A file could not be read or written.
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
    /// A checkpoint or data file that does not describe this run.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// The navigation filter or the teacher could not be set up.
    #[error("setup: {0}")]
    Setup(String),
}

/// The trainers' result type.
pub type Result<T> = std::result::Result<T, TrainError>;

pub(crate) fn io_err(path: &std::path::Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}
