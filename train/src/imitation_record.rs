//! What one seed's imitation phase (behaviour cloning, then DAgger) did, kept in the run folder
//! beside the PPO checkpoint. A resumed `aeronav train` skips the imitation phase, so without this
//! record its manifest would lose the DAgger log, count only the teacher's samples and time only
//! the PPO part.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::error::{io_err, Result, TrainError};

/// The file name under the run folder.
pub const FILE: &str = "imitation.json";

/// One seed's imitation phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImitationRecord {
    /// The seed.
    pub seed: u64,
    /// Samples of the last cloning (teacher samples plus every DAgger label).
    pub bc_samples: usize,
    /// The manifest's `dagger_rounds_log` entries of this seed, in round order.
    pub dagger_rounds_log: Vec<serde_json::Value>,
    /// Wall time of the phase, s.
    pub wall_s: f64,
}

impl ImitationRecord {
    /// Where the record of the run in `run_dir` lives.
    pub fn path(run_dir: &Path) -> PathBuf {
        run_dir.join(FILE)
    }

    /// Writes the record into `run_dir` (beside, then renamed over: never half a file).
    pub fn save(&self, run_dir: &Path) -> Result<()> {
        let path = Self::path(run_dir);
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| TrainError::Checkpoint(e.to_string()))?;
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, text + "\n").map_err(|e| io_err(&tmp, e))?;
        std::fs::rename(&tmp, &path).map_err(|e| io_err(&path, e))
    }

    /// The record of the run in `run_dir` for `seed`: `None` if there is none (the run took
    /// its imitation from a file, or predates the record); an unreadable record, or one of
    /// another seed, is an error rather than a manifest that silently lacks it.
    pub fn load(run_dir: &Path, seed: u64) -> Result<Option<Self>> {
        let path = Self::path(run_dir);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io_err(&path, e)),
        };
        let rec: Self = serde_json::from_str(&text)
            .map_err(|e| TrainError::Checkpoint(format!("{}: {e}", path.display())))?;
        if rec.seed != seed {
            return Err(TrainError::Checkpoint(format!(
                "{} is of seed {}, not {seed}",
                path.display(),
                rec.seed
            )));
        }
        Ok(Some(rec))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("aeronav-imrec-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// TRN-035: the record reads back as written; none is `None`; a corrupt one or another
    /// seed's is an error naming the file.
    #[test]
    fn trn_035_imitation_record_round_trips_and_refuses_what_is_not_its() {
        let d = dir("rt");
        assert_eq!(ImitationRecord::load(&d, 3).unwrap(), None);
        let rec = ImitationRecord {
            seed: 3,
            bc_samples: 31_700,
            dagger_rounds_log: vec![serde_json::json!({"seed": 3, "round": 0, "labels": 4233})],
            wall_s: 412.5,
        };
        rec.save(&d).unwrap();
        assert_eq!(ImitationRecord::load(&d, 3).unwrap(), Some(rec.clone()));
        let err = ImitationRecord::load(&d, 4).unwrap_err().to_string();
        assert!(err.contains("seed 3, not 4"), "{err}");
        std::fs::write(ImitationRecord::path(&d), "{\"seed\": 3").unwrap();
        let err = ImitationRecord::load(&d, 3).unwrap_err().to_string();
        assert!(err.contains(FILE), "{err}");
        std::fs::remove_dir_all(&d).ok();
    }
}
