//! The fault detector's calibration file, `<method>.calibration.json` beside the weights: what
//! `aeronav calibrate` writes and the SIL reads to configure the flight core's latch.
//!
//! τ_fault = μ + k·σ of the overall VAE score on held-out nominal data (SPEC §3); each channel's
//! τ is the same statistic of that channel's single-modality score, so attribution compares
//! like with like.

use std::path::{Path, PathBuf};

use fsw::icd::{Channel, NUM_CHANNELS};
use fsw::latch::{DecideOn, LatchConfig, TauCalibration};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Format version written into every file; a reader refuses any other.
pub const CALIBRATION_VERSION: u32 = 1;

/// Why a calibration file cannot be used.
#[derive(Debug, Error)]
pub enum CalibrationError {
    /// The file could not be read or written.
    #[error("calibration {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not a calibration of this version.
    #[error("calibration {path}: not a version-{CALIBRATION_VERSION} calibration ({reason})")]
    Format {
        /// The file.
        path: String,
        /// The parse error.
        reason: String,
    },
    /// The thresholds do not make a valid latch (non-finite, negative σ, τ ≤ 0 on a channel).
    #[error("calibration {path}: thresholds rejected by the flight core's latch: {reason}")]
    Invalid {
        /// The file.
        path: String,
        /// What the latch said.
        reason: String,
    },
}

/// One calibration: the overall threshold, the per-channel ones, the debounce, and how they were
/// obtained.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorCalibration {
    /// τ_fault = μ + k·σ of the overall score on held-out nominal data (the latch's type).
    pub overall: TauCalibration,
    /// τ per channel, in `Channel` order.
    pub channel_tau: [f32; NUM_CHANNELS],
    /// Latch debounce: N of M cycles above τ.
    pub n: u8,
    /// Latch window M.
    pub m: u8,
    /// Clean cycles to clear.
    pub k_clear: u32,
    /// What a sample is judged on: the overall score (the paper's), the channels, or either.
    pub decide_on: DecideOn,
    /// Channels that may decide and be named, in `Channel` order.
    pub deciding_channels: [bool; NUM_CHANNELS],
    /// Held-out nominal samples behind μ and σ.
    pub held_out_samples: usize,
    /// Free-form provenance: the command, seeds, commit.
    pub provenance: String,
}

/// The file's layout (flat μ, σ, k beside the rest), kept apart from [`DetectorCalibration`] so
/// the flight core's `TauCalibration` needs no serde. An unknown key is an error: a misspelt
/// threshold must not be silently ignored.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrationFile {
    version: u32,
    mu: f32,
    sigma: f32,
    k: f32,
    channel_tau: [f32; NUM_CHANNELS],
    n: u8,
    m: u8,
    k_clear: u32,
    /// Absent in files written before the rule existed: those decide on the overall score.
    #[serde(default = "overall_rule")]
    decide_on: String,
    /// Names of the deciding channels; absent: all of them.
    #[serde(default = "all_channels")]
    deciding_channels: Vec<String>,
    held_out_samples: usize,
    provenance: String,
}

fn overall_rule() -> String {
    DecideOn::Overall.name().into()
}

fn all_channels() -> Vec<String> {
    Channel::ALL.iter().map(|c| c.name().to_string()).collect()
}

impl From<&DetectorCalibration> for CalibrationFile {
    fn from(c: &DetectorCalibration) -> Self {
        CalibrationFile {
            version: CALIBRATION_VERSION,
            mu: c.overall.mu,
            sigma: c.overall.sigma,
            k: c.overall.k,
            channel_tau: c.channel_tau,
            n: c.n,
            m: c.m,
            k_clear: c.k_clear,
            decide_on: c.decide_on.name().into(),
            deciding_channels: Channel::ALL
                .iter()
                .filter(|ch| c.deciding_channels[ch.index()])
                .map(|ch| ch.name().to_string())
                .collect(),
            held_out_samples: c.held_out_samples,
            provenance: c.provenance.clone(),
        }
    }
}

impl DetectorCalibration {
    /// τ_fault = μ + k·σ.
    pub fn tau_fault(&self) -> f32 {
        self.overall.tau_fault()
    }

    /// The flight core's latch configuration, validated by the latch itself.
    pub fn latch_config(&self, path: &Path) -> Result<LatchConfig, CalibrationError> {
        LatchConfig::new(self.overall, self.channel_tau, self.n, self.m, self.k_clear)
            .map(|c| {
                c.deciding_on(self.decide_on)
                    .with_deciding_channels(self.deciding_channels)
            })
            .map_err(|e| CalibrationError::Invalid {
                path: path.display().to_string(),
                reason: format!("{e:?}"),
            })
    }

    /// Reads and validates `path`.
    pub fn load(path: &Path) -> Result<Self, CalibrationError> {
        let text = std::fs::read_to_string(path).map_err(|source| CalibrationError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Validates a calibration file's text; `path` only names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, CalibrationError> {
        let file: CalibrationFile =
            serde_json::from_str(text).map_err(|e| CalibrationError::Format {
                path: path.display().to_string(),
                reason: e.to_string(),
            })?;
        if file.version != CALIBRATION_VERSION {
            return Err(CalibrationError::Format {
                path: path.display().to_string(),
                reason: format!("version {}", file.version),
            });
        }
        let format = |reason: String| CalibrationError::Format {
            path: path.display().to_string(),
            reason,
        };
        let decide_on = DecideOn::ALL
            .into_iter()
            .find(|r| r.name() == file.decide_on)
            .ok_or_else(|| {
                format(format!(
                    "decide_on `{}` is not one of overall, channels, either",
                    file.decide_on
                ))
            })?;
        let mut deciding_channels = [false; NUM_CHANNELS];
        for name in &file.deciding_channels {
            let c = Channel::ALL
                .into_iter()
                .find(|c| c.name() == name)
                .ok_or_else(|| {
                    format(format!(
                        "deciding channel `{name}` is not one of lidar, rgbd, imu, radiation"
                    ))
                })?;
            deciding_channels[c.index()] = true;
        }
        if decide_on != DecideOn::Overall && !deciding_channels.contains(&true) {
            return Err(format(format!(
                "decide_on `{}` with no deciding channel: the latch could never set",
                file.decide_on
            )));
        }
        let cal = DetectorCalibration {
            overall: TauCalibration {
                mu: file.mu,
                sigma: file.sigma,
                k: file.k,
            },
            channel_tau: file.channel_tau,
            n: file.n,
            m: file.m,
            k_clear: file.k_clear,
            decide_on,
            deciding_channels,
            held_out_samples: file.held_out_samples,
            provenance: file.provenance,
        };
        cal.latch_config(path)?;
        Ok(cal)
    }

    /// Writes `path` (pretty JSON, so reviews can diff it).
    pub fn save(&self, path: &Path) -> Result<(), CalibrationError> {
        self.latch_config(path)?;
        // Invariant: every field is a plain number, array or string, which serde_json always
        // serializes.
        let text = serde_json::to_string_pretty(&CalibrationFile::from(self))
            .expect("calibration serializes");
        write_atomic(path, (text + "\n").as_bytes()).map_err(|source| CalibrationError::Io {
            path: path.display().to_string(),
            source,
        })
    }
}

/// Writes `bytes` to `path` through a temporary file beside it and a rename, so a reader (or a
/// crash) never sees half a file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// The calibration file of the weights at `weights`: `x.safetensors` → `x.calibration.json`.
pub fn calibration_path(weights: &Path) -> PathBuf {
    weights.with_extension("calibration.json")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> DetectorCalibration {
        DetectorCalibration {
            overall: TauCalibration {
                mu: 1.5,
                sigma: 0.25,
                k: 3.2,
            },
            channel_tau: [2.0, 2.1, 2.2, 2.3],
            n: 3,
            m: 5,
            k_clear: 20,
            decide_on: DecideOn::Channels,
            deciding_channels: [true, true, true, false],
            held_out_samples: 100,
            provenance: "test".into(),
        }
    }

    #[test]
    fn sil_018_calibration_round_trips_and_rejects_bad_thresholds_and_unknown_keys() {
        let dir = std::env::temp_dir().join(format!("aeronav-cal-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("ta-ppo.calibration.json");
        let cal = sample();
        cal.save(&path).unwrap();
        assert_eq!(DetectorCalibration::load(&path).unwrap(), cal);
        assert!((cal.tau_fault() - 2.3).abs() < 1e-6);

        let mut bad = sample();
        bad.channel_tau[2] = f32::NAN;
        assert!(matches!(
            bad.save(&path),
            Err(CalibrationError::Invalid { .. })
        ));
        let unknown = std::fs::read_to_string(&path)
            .unwrap()
            .replacen('{', "{\n  \"tau\": -5,", 1);
        std::fs::write(&path, unknown).unwrap();
        assert!(matches!(
            DetectorCalibration::load(&path),
            Err(CalibrationError::Format { .. })
        ));
        cal.save(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("\"decide_on\": \"channels\""));
        std::fs::write(&path, text.replace("\"channels\"", "\"chanels\"")).unwrap();
        assert!(matches!(
            DetectorCalibration::load(&path),
            Err(CalibrationError::Format { .. })
        ));
        // A file written before the rule existed decides on the overall score, every channel.
        cal.save(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let old: String = text
            .lines()
            .filter(|l| !l.contains("decide_on"))
            .collect::<Vec<_>>()
            .join("\n");
        let old = old.replace(
            "\"deciding_channels\": [\n    \"lidar\",\n    \"rgbd\",\n    \"imu\"\n  ],\n",
            "",
        );
        std::fs::write(&path, &old).unwrap();
        let loaded = DetectorCalibration::load(&path).unwrap();
        assert_eq!(loaded.decide_on, DecideOn::Overall, "{old}");
        assert_eq!(loaded.deciding_channels, [true; NUM_CHANNELS]);
        // Deciding on the channels with none deciding could never latch.
        let mut none = sample();
        none.deciding_channels = [false; NUM_CHANNELS];
        none.save(&path).unwrap();
        assert!(matches!(
            DetectorCalibration::load(&path),
            Err(CalibrationError::Format { .. })
        ));
        std::fs::write(&path, "{\"version\": 2}").unwrap();
        assert!(matches!(
            DetectorCalibration::load(&path),
            Err(CalibrationError::Format { .. })
        ));
        assert_eq!(
            calibration_path(Path::new("w/ta-ppo.safetensors")),
            PathBuf::from("w/ta-ppo.calibration.json")
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
