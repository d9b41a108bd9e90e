//! The digests of the files a method flies, kept in the manifest beside its weights and checked
//! before they load.
//!
//! Every writer of a weights or calibration file (`aeronav train`, `train-sac`, `calibrate`)
//! records FNV-1a 64 digests of what it wrote in the manifest's `files` field. A flight stack
//! built from a folder whose manifest has that field refuses files whose digests differ (a file
//! swapped, truncated or edited after it was written) instead of flying them. Without a manifest,
//! or a manifest without the field, nothing is checked: a folder of hand-made weights still flies.

use std::path::Path;

use crate::method::{Method, MethodError};

/// The manifest's field that holds the digests.
pub const FILES_FIELD: &str = "files";
/// Its key for the weights file's digest.
pub const WEIGHTS_KEY: &str = "weights_fnv1a64";
/// Its key for the detector calibration's digest.
pub const CALIBRATION_KEY: &str = "calibration_fnv1a64";

/// The key under which `method`'s calibration digest is kept in its weights owner's manifest:
/// [`CALIBRATION_KEY`] for the owner itself, `<method>.calibration_fnv1a64` for a method that
/// flies another's weights (`ta-ppo-fused`: its calibration sits in `ta-ppo`'s manifest, which
/// is the only one its files have).
pub fn calibration_key(method: Method) -> String {
    if method.weights_method() == method {
        CALIBRATION_KEY.into()
    } else {
        format!("{}.{CALIBRATION_KEY}", method.name())
    }
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0100_0000_01b3;

/// One byte into an FNV-1a state.
fn fnv_step(h: u64, b: &u8) -> u64 {
    (h ^ u64::from(*b)).wrapping_mul(FNV_PRIME)
}

/// FNV-1a, 64 bit: stable across platforms and Rust versions (std's hasher promises neither).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(FNV_OFFSET, fnv_step)
}

/// [`fnv1a64`] of the values' little-endian bytes, without gathering them first.
pub fn fnv1a64_f32(values: &[f32]) -> u64 {
    values
        .iter()
        .fold(FNV_OFFSET, |h, v| v.to_le_bytes().iter().fold(h, fnv_step))
}

/// FNV-1a 64 of a file's bytes, as 16 hex digits.
pub fn file_digest(path: &Path) -> std::io::Result<String> {
    std::fs::read(path).map(|b| format!("{:016x}", fnv1a64(&b)))
}

/// The `files` field for a manifest: the digests of `weights` and, if given, `calibration`.
pub fn files_field(
    weights: &Path,
    calibration: Option<&Path>,
) -> std::io::Result<serde_json::Value> {
    let mut files = serde_json::Map::new();
    files.insert(WEIGHTS_KEY.into(), file_digest(weights)?.into());
    if let Some(c) = calibration {
        files.insert(CALIBRATION_KEY.into(), file_digest(c)?.into());
    }
    Ok(files.into())
}

/// Sets `field` of the manifest at `path` to `value`, every other field kept; `false` (and
/// nothing written) if there is no manifest. A manifest that is not a JSON object is an
/// `InvalidData` error, and nothing is written over it. Written beside and renamed over, so an
/// interrupted write never leaves half a manifest.
pub fn set_field(path: &Path, field: &str, value: serde_json::Value) -> std::io::Result<bool> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        Err(e) => return Err(e),
    };
    let invalid = |reason: String| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{}: {reason}", path.display()),
        )
    };
    let mut doc: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| invalid(format!("manifest is not JSON: {e}")))?;
    doc.as_object_mut()
        .ok_or_else(|| invalid("manifest is not a JSON object".into()))?
        .insert(field.into(), value);
    let out = serde_json::to_string_pretty(&doc).map_err(|e| invalid(e.to_string()))?;
    crate::calibration::write_atomic(path, (out + "\n").as_bytes())?;
    Ok(true)
}

/// Records the digests of `method`'s weights and (if there is one) calibration in
/// `weights_dir` in its manifest's `files` field ([`set_field`]); `false` (nothing written)
/// without a manifest. Each writer of those files calls it right after writing them, before
/// anything loads them again.
///
/// The owner of weights rewrites the whole field, so new weights drop the digests of every
/// calibration made for the old ones. A method flying another's weights (`ta-ppo-fused`) has no
/// manifest: its calibration's digest is added to the owner's under [`calibration_key`], every
/// other digest kept; the owner's weights digest must be there already (they were written
/// before anything could be calibrated on them).
pub fn record_files(method: Method, weights_dir: &Path) -> std::io::Result<bool> {
    let owner = method.weights_method();
    let path = manifest_path(weights_dir, owner);
    if !path.is_file() {
        return Ok(false);
    }
    let calibration = method.calibration_path(weights_dir);
    if owner == method {
        let files = files_field(
            &method.weights_path(weights_dir),
            calibration.is_file().then_some(calibration.as_path()),
        )?;
        return set_field(&path, FILES_FIELD, files);
    }
    let invalid = |reason: String| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{}: {reason}", path.display()),
        )
    };
    let mut files = recorded_files(owner, &path)
        .map_err(|e| invalid(e.to_string()))?
        .ok_or_else(|| {
            invalid(format!(
                "no `{FILES_FIELD}` with the weights' digest to add to"
            ))
        })?;
    files.insert(calibration_key(method), file_digest(&calibration)?.into());
    set_field(&path, FILES_FIELD, files.into())
}

/// `<weights_dir>/<method>.manifest.json`.
pub fn manifest_path(weights_dir: &Path, method: Method) -> std::path::PathBuf {
    weights_dir.join(format!("{}.manifest.json", method.name()))
}

/// A method's files as read once from its weights folder, their digests checked: what the
/// stack parses is the very bytes that were checked, so a file swapped between a check and a
/// parse cannot fly.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CheckedFiles {
    /// The weights' bytes (`None` for a method without weights).
    pub weights: Option<Vec<u8>>,
    /// The calibration: `None` without a file, the read's error if it could not be read (an
    /// error only for a stack that needs it), its bytes otherwise.
    pub calibration: Option<Result<Vec<u8>, String>>,
}

/// Reads `method`'s files in `weights_dir` once and checks them against the digests the
/// manifest of the weights' owner records, if it records any (`ta-ppo-fused` flies `ta-ppo`'s
/// weights, and its calibration's digest is kept there under [`calibration_key`]). A file whose
/// digest is recorded must be readable and match. A manifest that cannot be read as JSON, or
/// whose `files` is not an object naming the weights, is an error too: a damaged manifest must
/// not switch the check off; so is a borrowed calibration whose digest the owner's manifest
/// does not hold (the owner's weights were written again after it was calibrated on them).
pub fn read_checked(method: Method, weights_dir: &Path) -> Result<CheckedFiles, MethodError> {
    let weights_path = method.weights_path(weights_dir);
    let weights = method
        .needs_weights()
        .then(|| std::fs::read(&weights_path).map_err(|e| e.to_string()));
    let calibration_path = method.calibration_path(weights_dir);
    let calibration = match std::fs::read(&calibration_path) {
        Ok(b) => Some(Ok(b)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => Some(Err(e.to_string())),
    };
    let path = manifest_path(weights_dir, method.weights_method());
    let recorded = recorded_files(method, &path)?;
    if let Some(recorded) = &recorded {
        let borrowed = method.weights_method() != method;
        let key = calibration_key(method);
        if borrowed && calibration.is_some() && !recorded.contains_key(&key) {
            return Err(MethodError::CalibrationInvalid {
                method: method.name(),
                path: calibration_path.display().to_string(),
                reason: format!(
                    "{} records no `{FILES_FIELD}.{key}`: its weights were written after this \
                     calibration, which may not fit them",
                    path.display()
                ),
                command: method.calibrate_command(weights_dir),
            });
        }
        let checks = [
            (WEIGHTS_KEY.to_string(), &weights_path, weights.as_ref()),
            (key, &calibration_path, calibration.as_ref()),
        ];
        for (key, file, bytes) in checks {
            let Some(expected) = recorded.get(&key) else {
                continue;
            };
            let expected = expected.as_str().ok_or_else(|| {
                unreadable(
                    method,
                    &path,
                    format!("`{FILES_FIELD}.{key}` is not a string"),
                )
            })?;
            let found = match bytes {
                Some(Ok(b)) => format!("{:016x}", fnv1a64(b)),
                Some(Err(e)) => format!("unreadable: {e}"),
                None => "missing".into(),
            };
            if found != expected {
                return Err(MethodError::DigestMismatch {
                    method: method.name(),
                    path: file.display().to_string(),
                    expected: expected.into(),
                    found,
                });
            }
        }
    }
    let weights = weights
        .transpose()
        .map_err(|reason| MethodError::LoadFailed {
            method: method.name(),
            path: weights_path.display().to_string(),
            reason,
        })?;
    Ok(CheckedFiles {
        weights,
        calibration,
    })
}

/// The `files` object of the manifest at `path`; `None` without a manifest or without the
/// field. Anything else than an object holding the weights' digest is an error.
fn recorded_files(
    method: Method,
    path: &Path,
) -> Result<Option<serde_json::Map<String, serde_json::Value>>, MethodError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(unreadable(method, path, e.to_string())),
    };
    let doc: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| unreadable(method, path, e.to_string()))?;
    let doc = doc
        .as_object()
        .ok_or_else(|| unreadable(method, path, "not a JSON object".into()))?;
    match doc.get(FILES_FIELD) {
        None => Ok(None),
        Some(serde_json::Value::Object(files)) if files.contains_key(WEIGHTS_KEY) => {
            Ok(Some(files.clone()))
        }
        Some(_) => Err(unreadable(
            method,
            path,
            format!("`{FILES_FIELD}` is not an object holding `{WEIGHTS_KEY}`"),
        )),
    }
}

fn unreadable(method: Method, path: &Path, reason: String) -> MethodError {
    MethodError::ManifestUnreadable {
        method: method.name(),
        path: path.display().to_string(),
        reason,
    }
}
