//! The harness's typed errors.

use thiserror::Error;

/// Everything that can go wrong building or stepping the plant.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimError {
    /// A configuration field is out of its valid range (the field is named).
    #[error("invalid configuration: {0}")]
    InvalidConfig(&'static str),
    /// An action component is NaN or infinite; the step was not taken.
    #[error("action component {index} is not finite ({value})")]
    NonFiniteAction {
        /// Index in `[f_x, f_y, f_z, τ_x, τ_y, τ_z]`.
        index: usize,
        /// The offending value.
        value: f32,
    },
    /// `step` was called before the first `reset`.
    #[error("step called before reset")]
    NotReset,
    /// `step` was called after the episode terminated or was truncated.
    #[error("episode is over; call reset")]
    EpisodeOver,
    /// A vector-env call got a batch of the wrong length.
    #[error("batch of {got} for {expected} environments")]
    BatchSize {
        /// Environments in the vector env.
        expected: usize,
        /// Items passed.
        got: usize,
    },
    /// The physics state became non-finite (rapier quarantined a body).
    #[error("physics state became non-finite")]
    PhysicsDiverged,
}
