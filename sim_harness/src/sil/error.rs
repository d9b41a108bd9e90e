//! Typed errors of the SIL runner.

use thiserror::Error;

use crate::error::SimError;
use stack::{MethodError, StackError};

/// Everything that can stop a SIL run.
#[derive(Debug, Error)]
pub enum SilError {
    /// The plant refused a configuration or a step.
    #[error("plant: {0}")]
    Sim(#[from] SimError),
    /// The method cannot fly (weights missing, runtime not available).
    #[error(transparent)]
    Method(#[from] MethodError),
    /// The flight stack could not be built (its MPC or navigation filter refused the
    /// configuration); a method that cannot fly is [`SilError::Method`].
    #[error(transparent)]
    Stack(StackError),
    /// The fault latch configuration is invalid.
    #[error("fault latch configuration: {0:?}")]
    Latch(fsw::latch::LatchConfigError),
    /// A campaign parameter is out of range (the field is named).
    #[error("invalid campaign parameter `{field}`: {reason}")]
    InvalidParameter {
        /// The parameter.
        field: &'static str,
        /// Why it was refused.
        reason: String,
    },
    /// Writing the report failed.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A stored episode record or shard manifest is unreadable or inconsistent.
    #[error("record {path}: {reason}")]
    Record {
        /// The file.
        path: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Shards that cannot be merged into one campaign.
    #[error("cannot merge shards: {0}")]
    Merge(String),
    /// Drawing a figure failed.
    #[error("plot {path}: {reason}")]
    Plot {
        /// The file.
        path: String,
        /// The cause.
        reason: String,
    },
}

impl From<StackError> for SilError {
    fn from(e: StackError) -> Self {
        match e {
            StackError::Method(m) => SilError::Method(m),
            other => SilError::Stack(other),
        }
    }
}
