//! `aeronav._aeronav.write_telemetry`: one episode flown by the Rust SIL executive, its
//! per-cycle telemetry written as the campaigns write it (Parquet, the CSV's columns typed;
//! `report::telemetry_parquet`).

use std::path::PathBuf;

use pyo3::prelude::*;
use report::telemetry_parquet::ParquetTelemetry;

use crate::errors::AeroNavError;
use crate::flight::{episode_config, sil_err};

/// `write_telemetry(method, seed, path, weights_dir, preset=..., faults=..., ...)`: flies the
/// episode and writes its telemetry to `path` as Parquet; returns the number of cycles.
#[pyfunction]
#[pyo3(signature = (method, seed, path, weights_dir, preset="train", faults=None,
                    randomize=true, max_steps=None))]
#[allow(clippy::too_many_arguments)]
pub fn write_telemetry(
    py: Python<'_>,
    method: &str,
    seed: u64,
    path: PathBuf,
    weights_dir: &str,
    preset: &str,
    faults: Option<&Bound<'_, PyAny>>,
    randomize: bool,
    max_steps: Option<u32>,
) -> PyResult<usize> {
    let (method, cfg) = episode_config(method, weights_dir, preset, faults, randomize, max_steps)?;
    let episode = py
        .detach(|| sim_harness::sil::run_episode(method, &cfg, seed))
        .map_err(sil_err)?;
    py.detach(|| {
        sim_harness::sil::record::write_whole(&path, |partial| {
            let mut w = ParquetTelemetry::create(partial)?;
            w.episode(method.name(), seed, &episode.rows)?;
            w.finish()
        })
    })
    .map_err(|e| AeroNavError::new_err(e.to_string()))?;
    Ok(episode.rows.len())
}

/// The telemetry's column names, in order (the CSV header's).
pub fn column_names() -> Vec<String> {
    report::telemetry_parquet::columns()
        .into_iter()
        .map(|(n, _)| n)
        .collect()
}
