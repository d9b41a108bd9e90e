//! The crate's typed errors: every fallible path returns one of these, never a panic.

use thiserror::Error;

/// Errors from building, running, saving or loading the networks.
#[derive(Debug, Error)]
pub enum ModelError {
    /// A configuration that cannot describe a network (e.g. a grid not divisible by its patch).
    #[error("invalid config: {0}")]
    Config(String),
    /// An input tensor or host buffer of the wrong shape, or with non-finite values.
    #[error("invalid input `{name}`: {reason}")]
    Input {
        /// Which input.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// Two parameters registered under one name (a construction bug caught before it corrupts I/O).
    #[error("parameter `{0}` registered twice")]
    DuplicateParam(String),
    /// An error inside candle.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// A fixed-memory runtime's buffer too small for a step (`fixed_memory`).
    #[error(transparent)]
    Workspace(#[from] crate::fixed_memory::WorkspaceError),
    /// A weights file problem.
    #[error(transparent)]
    Weights(#[from] crate::weights::WeightsError),
    /// `act` with no frame perceived since the last `act` (the flight stack's GNC group runs the
    /// policy heads on what its perception group produced).
    #[error("no perceived frame to act on: `perceive` must come first, once per `act`")]
    NotPerceived,
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, ModelError>;

pub(crate) fn config_err<T>(msg: impl Into<String>) -> Result<T> {
    Err(ModelError::Config(msg.into()))
}
