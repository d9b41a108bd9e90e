//! Episode replay for Foxglove: a SIL episode flown again from its seed, every cycle written to
//! an MCAP file ([`record`]). Ground software, off the flight path: it observes the flight
//! through [`sim_harness::sil::run_episode_observed`], which flies the same episode bit for bit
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

use sim_harness::sil::{EpisodeResult, Method, SilConfig, SilError};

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
/// whole or not at all: it is written beside `path` and renamed when complete.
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
    let partial = path.with_extension("mcap.partial");
    let file = File::create(&partial).map_err(io)?;
    let result = write(method, sil, seed, BufWriter::new(file));
    let (episode, messages) = match result {
        Ok(done) => done,
        Err(e) => {
            // Best effort: the error that stopped the replay is the one to report.
            let _ = std::fs::remove_file(&partial);
            return Err(e);
        }
    };
    std::fs::rename(&partial, path).map_err(io)?;
    let bytes = std::fs::metadata(path).map_err(io)?.len();
    Ok(Replay {
        episode,
        messages,
        bytes,
    })
}

fn write(
    method: Method,
    sil: &SilConfig,
    seed: u64,
    out: BufWriter<File>,
) -> Result<(EpisodeResult, u64), ReplayError> {
    let mut recorder: Option<Recorder<BufWriter<File>>> = None;
    let mut out = Some(out);
    let mut failed: Option<ReplayError> = None;
    let episode = sim_harness::sil::run_episode_observed(method, sil, seed, &mut |view| {
        if failed.is_some() {
            return;
        }
        if recorder.is_none() {
            if let Some(w) = out.take() {
                match Recorder::new(w, view.reset, sil.env.success_radius_m) {
                    Ok(r) => recorder = Some(r),
                    Err(e) => failed = Some(e),
                }
            }
        }
        if let Some(r) = recorder.as_mut() {
            if let Err(e) = r.cycle(view) {
                failed = Some(e);
            }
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
    let messages = match recorder {
        Some(r) => r.finish(header, &episode)?,
        // An episode flies at least one cycle, so the recorder exists; say so if not.
        None => {
            return Err(ReplayError::Sil(SilError::InvalidParameter {
                field: "episode",
                reason: "no cycle flew".into(),
            }))
        }
    };
    Ok((episode, messages))
}
