//! Typed errors of building the flight stack.

use thiserror::Error;

use crate::method::MethodError;

/// Why a stack could not be built. Stepping a built stack cannot fail: a failed decision is an
/// `InferenceStatus` the flight core handles.
#[derive(Debug, Error)]
pub enum StackError {
    /// The method cannot fly (weights missing or unusable, calibration missing or invalid).
    #[error(transparent)]
    Method(#[from] MethodError),
    /// The MPC could not be built (a configuration bug, never data).
    #[error("MPC setup: {0}")]
    MpcSetup(String),
    /// The navigation filter refused its configuration or prior.
    #[error("navigation filter setup: {0}")]
    NavSetup(String),
    /// The attitude handed over at release is not a unit quaternion (norm within 10⁻³ of 1).
    #[error("initial attitude {0:?} is not a unit quaternion (w, x, y, z)")]
    BadInitialAttitude([f32; 4]),
    /// The weight scrubber could not digest the loaded network.
    #[error("weight scrubber setup: {0}")]
    Scrub(String),
}
