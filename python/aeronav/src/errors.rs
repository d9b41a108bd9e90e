//! Python exceptions for the plant's typed errors.

use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyValueError};
use pyo3::PyErr;
use sim_harness::SimError;

create_exception!(
    aeronav._aeronav,
    AeroNavError,
    PyException,
    "Base of every error the AeroNav plant raises."
);
create_exception!(
    aeronav._aeronav,
    NonFiniteActionError,
    PyValueError,
    "An action component is NaN or infinite; the step was not taken."
);
create_exception!(
    aeronav._aeronav,
    InvalidConfigError,
    PyValueError,
    "A configuration value is out of range (the message names it)."
);
create_exception!(
    aeronav._aeronav,
    EpisodeOverError,
    AeroNavError,
    "step() after the episode terminated or was truncated; call reset()."
);
create_exception!(
    aeronav._aeronav,
    NotResetError,
    AeroNavError,
    "step() before the first reset()."
);

/// The Python exception for a plant error.
pub fn to_py(e: SimError) -> PyErr {
    let msg = e.to_string();
    match e {
        SimError::NonFiniteAction { .. } => NonFiniteActionError::new_err(msg),
        SimError::InvalidConfig(_) | SimError::BatchSize { .. } => InvalidConfigError::new_err(msg),
        SimError::EpisodeOver => EpisodeOverError::new_err(msg),
        SimError::NotReset => NotResetError::new_err(msg),
        SimError::PhysicsDiverged => AeroNavError::new_err(msg),
    }
}

/// A configuration error raised on the Python side of the boundary.
pub fn invalid(msg: impl Into<String>) -> PyErr {
    InvalidConfigError::new_err(msg.into())
}
