//! The SAC trainer's typed errors.

use thiserror::Error;

/// Everything that can stop a SAC run.
#[derive(Debug, Error)]
pub enum SacError {
    /// A network failed to build, run or load.
    #[error("model: {0}")]
    Model(#[from] models::ModelError),
    /// A tensor operation failed.
    #[error("candle: {0}")]
    Candle(#[from] models::candle_core::Error),
    /// The plant refused a step or a reset.
    #[error("plant: {0}")]
    Sim(#[from] sim_harness::error::SimError),
    /// The navigation filter or MPC teacher could not be set up.
    #[error("teacher/navigation setup: {0}")]
    Setup(String),
    /// A run configuration that cannot train (the field is named).
    #[error("invalid SAC config: {0}")]
    Config(String),
    /// A checkpoint that does not belong to this run or is damaged.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// A file could not be read or written.
    #[error("{path}: {reason}")]
    Io {
        /// The path.
        path: String,
        /// The OS error.
        reason: String,
    },
}

/// The trainer's result type.
pub type Result<T> = std::result::Result<T, SacError>;

pub(crate) fn io_err(path: &std::path::Path, e: impl std::fmt::Display) -> SacError {
    SacError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}
