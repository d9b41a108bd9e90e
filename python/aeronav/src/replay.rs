//! `aeronav._aeronav.write_replay`: one episode flown by the Rust SIL executive and written as
//! an MCAP file for Foxglove (the `replay` crate; docs/replay.md).

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::AeroNavError;
use crate::flight::{episode_config, sil_err};

/// `write_replay(method, seed, path, weights_dir, preset=..., faults=..., ...)`: flies the
/// episode and writes its replay to `path`; returns `cycles`, `outcome`, `messages` and `bytes`.
#[pyfunction]
#[pyo3(signature = (method, seed, path, weights_dir, preset="train", faults=None,
                    randomize=true, max_steps=None))]
#[allow(clippy::too_many_arguments)]
pub fn write_replay<'py>(
    py: Python<'py>,
    method: &str,
    seed: u64,
    path: PathBuf,
    weights_dir: &str,
    preset: &str,
    faults: Option<&Bound<'_, PyAny>>,
    randomize: bool,
    max_steps: Option<u32>,
) -> PyResult<Bound<'py, PyDict>> {
    let (method, cfg) = episode_config(method, weights_dir, preset, faults, randomize, max_steps)?;
    let written = py
        .detach(|| replay::record(method, &cfg, seed, &path))
        .map_err(|e| match e {
            replay::ReplayError::Sil(s) => sil_err(s),
            other => AeroNavError::new_err(other.to_string()),
        })?;
    let d = PyDict::new(py);
    d.set_item("cycles", written.episode.rows.len())?;
    d.set_item("outcome", written.episode.outcome.name())?;
    d.set_item("messages", written.messages)?;
    d.set_item("bytes", written.bytes)?;
    Ok(d)
}
