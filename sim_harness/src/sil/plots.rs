//! Figures. Placeholder until drawn.

use std::path::{Path, PathBuf};

use super::campaign::CampaignResult;
use super::error::SilError;

/// Writes the figures of the first episode of each method that flew.
pub fn write_figures(_result: &CampaignResult, _out: &Path) -> Result<Vec<PathBuf>, SilError> {
    Ok(Vec::new())
}
