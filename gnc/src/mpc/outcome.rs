//! Typed outcomes of an MPC cycle and their mapping onto the ICD's `MpcStatus`.

use super::controller::MpcSolution;
use fsw::icd::{ActuatorCommand, MpcStatus};
use thiserror::Error;

/// Why an MPC cycle produced no usable command.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MpcError {
    /// The state or an obstacle had a non-finite or out-of-domain value; nothing was solved.
    #[error("invalid MPC input: {0}")]
    InvalidInput(&'static str),
    /// The navigation estimate is flagged invalid; nothing was solved.
    #[error("navigation estimate not valid")]
    NavInvalid,
    /// Clarabel certified (primal or dual) infeasibility, possibly at reduced accuracy.
    #[error("MPC problem infeasible")]
    Infeasible,
    /// The solver hit its time limit.
    #[error("MPC solve ran out of time after {iterations} iterations")]
    OutOfTime {
        /// Iterations completed.
        iterations: u32,
    },
    /// Numerical trouble, insufficient progress or the iteration limit.
    #[error("MPC numerical error: {0}")]
    Numerical(String),
    /// The solver could not be set up or updated (a bug in the fixed pattern, never data).
    #[error("MPC solver setup: {0}")]
    Setup(String),
}

impl MpcError {
    /// The ICD status the mode manager consumes.
    pub fn status(&self) -> MpcStatus {
        match self {
            MpcError::InvalidInput(_) | MpcError::NavInvalid => MpcStatus::NotRun,
            MpcError::Infeasible => MpcStatus::Infeasible,
            MpcError::OutOfTime { .. } => MpcStatus::OutOfTime,
            MpcError::Numerical(_) | MpcError::Setup(_) => MpcStatus::NumericalError,
        }
    }
}

/// The ICD status of a whole MPC result.
pub trait MpcResultExt {
    /// `Solved` for `Ok`, the error's status otherwise.
    fn status(&self) -> MpcStatus;
}

impl<T> MpcResultExt for Result<T, MpcError> {
    fn status(&self) -> MpcStatus {
        match self {
            Ok(_) => MpcStatus::Solved,
            Err(e) => e.status(),
        }
    }
}

/// What `fsw::icd::ControllerOutputs` carries for the MPC: its command (zero thrust unless
/// solved) and the `MpcStatus` wire code.
pub fn to_icd(result: &Result<MpcSolution, MpcError>) -> (ActuatorCommand, u8) {
    match result {
        Ok(sol) => (sol.command, MpcStatus::Solved as u8),
        Err(e) => (ActuatorCommand::ZERO, e.status() as u8),
    }
}
