//! `aeronav._aeronav`: the AeroNav-Sim plant (`aeronav_sim::Env`, `VecEnv`) and the flight
//! software's decision step (`sil::FlightStack`, `flight.rs`) for Python.
//!
//! The Gymnasium classes live in the pure-Python package (`aeronav/env.py`, `vector.py`); this
//! module only moves data: configurations in, observations (as little-endian `f32` bytes that
//! NumPy views without copying) and info dicts out. Every error of the plant becomes a Python
//! exception (`errors.rs`), nothing panics across the boundary. See `docs/python.md`.

use pyo3::prelude::*;

mod config;
mod convert;
mod errors;
mod flight;
mod raw_env;
mod raw_vec;
mod replay;
mod rollout;
mod telemetry;

/// The extension module.
#[pymodule]
fn _aeronav(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // At import, before this module starts a thread: candle otherwise re-reads /proc/cpuinfo on
    // every matmul (models::threads). Writing the environment here is what `os.environ[...] =`
    // does too; a user's RAYON_NUM_THREADS is kept.
    models::threads::pin_thread_count();
    let py = m.py();
    m.add_class::<raw_env::RawEnv>()?;
    m.add_class::<raw_vec::RawVecEnv>()?;
    m.add_class::<flight::FlightSoftware>()?;
    m.add_function(wrap_pyfunction!(flight::rust_fly, m)?)?;
    m.add_function(wrap_pyfunction!(replay::write_replay, m)?)?;
    m.add_function(wrap_pyfunction!(telemetry::write_telemetry, m)?)?;
    m.add("TELEMETRY_COLUMNS", telemetry::column_names())?;
    m.add_function(wrap_pyfunction!(rollout::rust_rollout, m)?)?;
    m.add_function(wrap_pyfunction!(rollout::rust_bench, m)?)?;
    m.add("AeroNavError", py.get_type::<errors::AeroNavError>())?;
    m.add(
        "NonFiniteActionError",
        py.get_type::<errors::NonFiniteActionError>(),
    )?;
    m.add(
        "InvalidConfigError",
        py.get_type::<errors::InvalidConfigError>(),
    )?;
    m.add(
        "EpisodeOverError",
        py.get_type::<errors::EpisodeOverError>(),
    )?;
    m.add("NotResetError", py.get_type::<errors::NotResetError>())?;
    m.add("FRAME_FIELDS", convert::FRAME_FIELDS.to_vec())?;
    m.add("ACTION_DIM", fsw::icd::ACTION_DIM)?;
    m.add("LIDAR_GRID_DIMS", fsw::icd::LIDAR_GRID_DIMS.to_vec())?;
    Ok(())
}
