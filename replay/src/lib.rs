//! Episode replay for Foxglove: a SIL episode flown again from its seed, every cycle written to
//! an MCAP file ([`record`]). Ground software, off the flight path: it observes the flight
//! through [`sim_harness::sil::executive::fly_observed`], which flies the same episode bit for bit
//! as a campaign does, and none of the flight crates depends on it.
//!
//! What the file holds, topic by topic ([`TOPICS`]; docs/replay.md shows the panels):
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/tf` | `foxglove.FrameTransforms` | the vehicle's and every fragment's pose in `world`, each cycle |
//! | `/scene` | `foxglove.SceneUpdate` | the debris shapes (once, locked to their frames), goal and beacon, the path flown (every 0.5 s) |
//! | `/vehicle` | `foxglove.SceneUpdate` | the vehicle and the commanded force as an arrow |
//! | `/lidar` | `foxglove.PointCloud` | each sweep's returns in the vehicle frame |
//! | `/camera/rgb`, `/camera/depth` | `foxglove.CompressedImage`, `foxglove.RawImage` | each camera frame: colour as PNG, depth as `16UC1` millimetres |
//! | `/gnc` | `aeronav.Gnc` | the guarded command, distance, clearance, navigation error, statuses |
//! | `/mode` | `aeronav.Mode` | the mode and the command's source |
//! | `/fdir` | `aeronav.Fdir` | the overall score against τ and each channel's against its own τ |
//! | `/events` | `foxglove.Log` | fault onsets and clears, mode changes, latch events, the outcome |
//!
//! Messages are JSON (schemas in [`schema`]); the file is not compressed, so the crate needs no
//! C codec.

pub mod recorder;
pub mod scene;
pub mod schema;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use sim_harness::error::SimError;
use sim_harness::sil::executive::fly_observed;
use sim_harness::sil::record::write_whole;
use sim_harness::sil::{EpisodeResult, Method, SilConfig, SilError};
use sim_harness::Env;

pub use recorder::{Recorder, METADATA, TOPICS};

/// Why a replay could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The episode could not be flown.
    #[error(transparent)]
    Sil(#[from] SilError),
    /// The MCAP writer failed.
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    /// A camera frame could not be encoded as PNG.
    #[error("PNG: {0}")]
    Png(png::EncodingError),
    /// A camera frame too large for an image header.
    #[error("a camera frame {0} pixels wide or high")]
    Image(usize),
    /// A message could not be encoded.
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// The file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// A written replay.
#[derive(Debug)]
pub struct Replay {
    /// The episode as it flew.
    pub episode: EpisodeResult,
    /// Messages written.
    pub messages: u64,
    /// The file's size, bytes.
    pub bytes: u64,
}

/// Flies `method` on `seed` under `sil` and writes the replay to `path`. The file appears
/// whole or not at all (`sim_harness::sil::record::write_whole`).
pub fn record(
    method: Method,
    sil: &SilConfig,
    seed: u64,
    path: &Path,
) -> Result<Replay, ReplayError> {
    let io = |source| ReplayError::Io {
        path: path.to_path_buf(),
        source,
    };
    let (episode, messages) = write_whole(path, |partial| {
        let file = File::create(partial).map_err(io)?;
        write(method, sil, seed, BufWriter::new(file))
    })?;
    let bytes = std::fs::metadata(path).map_err(io)?.len();
    Ok(Replay {
        episode,
        messages,
        bytes,
    })
}

/// Flies the episode as `run_episode` does (the same plant, clean twin and reset), the recorder
/// seeing the reset and then every cycle.
fn write(
    method: Method,
    sil: &SilConfig,
    seed: u64,
    out: BufWriter<File>,
) -> Result<(EpisodeResult, u64), ReplayError> {
    let mut env = Env::new(sil.env.clone()).map_err(SilError::from)?;
    env.set_clean_twin(true);
    let (mut obs, reset) = env.reset(seed);
    let plant = env.plant().ok_or(SilError::Sim(SimError::NotReset))?;
    let mut recorder = Recorder::new(out, &reset, plant, sil.env.success_radius_m)?;
    // The observer cannot stop the flight: the first error is kept and the rest skipped.
    let mut failed: Option<ReplayError> = None;
    let episode = fly_observed(method, sil, &mut env, &mut obs, reset, seed, &mut |view| {
        if failed.is_none() {
            failed = recorder.cycle(view).err();
        }
    })?;
    if let Some(e) = failed {
        return Err(e);
    }
    let header = BTreeMap::from([
        ("method".to_string(), method.name().to_string()),
        ("seed".to_string(), seed.to_string()),
        ("goal_m".to_string(), format!("{:?}", episode.reset.goal_m)),
        (
            "start_m".to_string(),
            format!("{:?}", episode.reset.start_m),
        ),
    ]);
    let messages = recorder.finish(header, &episode)?;
    Ok((episode, messages))
}
