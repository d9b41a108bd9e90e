//! Safetensors weight files with strict checks, written and parsed here (the format is an
//! 8-byte little-endian header length, a JSON header, then the raw tensor bytes).
//!
//! The header's `__metadata__` carries the network kind and its full config as JSON, so a file
//! can neither load into the wrong preset nor be silently reinterpreted. A load validates the
//! whole file before it touches any parameter: it either succeeds completely or changes nothing.

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::Tensor;
use serde::Deserialize;
use thiserror::Error;

use crate::params::ParamStore;

/// Metadata key of the network kind (`agent` or `sac`).
pub const META_KIND: &str = "aeronav.kind";
/// Metadata key of the config JSON.
pub const META_CONFIG: &str = "aeronav.config";
/// Metadata key of the format version.
pub const META_FORMAT: &str = "aeronav.format";
/// The format version this crate writes and reads.
pub const FORMAT_VERSION: &str = "1";
/// Largest header accepted: far above any real model's, small enough that a garbage length
/// cannot make the loader allocate gigabytes.
pub const MAX_HEADER_BYTES: u64 = 16 << 20;

/// Everything that can be wrong with a weights file. Offsets are byte offsets into the file.
#[derive(Debug, Error, PartialEq)]
pub enum WeightsError {
    /// The file could not be read or written.
    #[error("weights file {path}: {reason}")]
    Io {
        /// The path.
        path: String,
        /// The OS error.
        reason: String,
    },
    /// The file ends before the 8-byte header length.
    #[error("truncated: {len} bytes, the header length needs 8 (offset 0)")]
    TooShortForHeaderLength {
        /// File length.
        len: usize,
    },
    /// The header length is implausible or runs past the end of the file.
    #[error("header length {header_len} at offset 0 runs past the end of the {len}-byte file (or exceeds {MAX_HEADER_BYTES})")]
    BadHeaderLength {
        /// Declared header length.
        header_len: u64,
        /// File length.
        len: usize,
    },
    /// The header is not UTF-8 JSON of the expected form.
    #[error("header at offset 8: {reason}")]
    BadHeader {
        /// The parser's complaint.
        reason: String,
    },
    /// The metadata lacks a required key, or has the wrong format version.
    #[error("metadata `{key}`: {reason}")]
    BadMetadata {
        /// The key.
        key: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The file holds a different kind of network.
    #[error("file holds a `{found}` network, expected `{expected}`")]
    WrongKind {
        /// Expected kind.
        expected: String,
        /// Kind in the file.
        found: String,
    },
    /// The file was saved from a different config (another preset or ablation).
    #[error("config mismatch: file {found}, model {expected}")]
    ConfigMismatch {
        /// The model's config JSON.
        expected: String,
        /// The file's config JSON.
        found: String,
    },
    /// A parameter of the model is not in the file.
    #[error("missing tensor `{name}`")]
    MissingTensor {
        /// Parameter name.
        name: String,
    },
    /// The file holds a tensor the model does not have.
    #[error("unexpected tensor `{name}` in file")]
    UnexpectedTensor {
        /// Tensor name.
        name: String,
    },
    /// A tensor is not f32.
    #[error("tensor `{name}`: dtype {found}, expected F32")]
    WrongDtype {
        /// Tensor name.
        name: String,
        /// Dtype in the file.
        found: String,
    },
    /// A tensor's shape differs from the parameter's.
    #[error("tensor `{name}`: shape {found:?}, expected {expected:?}")]
    WrongShape {
        /// Tensor name.
        name: String,
        /// The model's shape.
        expected: Vec<usize>,
        /// The file's shape.
        found: Vec<usize>,
    },
    /// A tensor's bytes lie outside the file, overlap another's, or do not match its shape.
    #[error("tensor `{name}`: bytes {start}..{end} of the file: {reason}")]
    BadDataRange {
        /// Tensor name.
        name: String,
        /// Absolute start offset.
        start: usize,
        /// Absolute end offset.
        end: usize,
        /// What is wrong.
        reason: String,
    },
    /// Bytes after the last tensor (the format allows none).
    #[error("{count} trailing bytes at offset {offset}")]
    TrailingBytes {
        /// Absolute offset of the first stray byte.
        offset: usize,
        /// How many.
        count: usize,
    },
    /// A NaN or infinity among the weights.
    #[error("tensor `{name}`: non-finite value at element {index}")]
    NonFinite {
        /// Tensor name.
        name: String,
        /// Element index.
        index: usize,
    },
    /// candle refused an operation while reading or writing parameters.
    #[error("tensor `{name}`: {reason}")]
    Tensor {
        /// Tensor name.
        name: String,
        /// candle's error.
        reason: String,
    },
}

#[derive(Deserialize)]
struct Entry {
    dtype: String,
    shape: Vec<usize>,
    data_offsets: [usize; 2],
}

/// A parsed, fully validated file: metadata and each tensor's f32 values.
#[derive(Debug)]
pub struct WeightsFile {
    /// `__metadata__`.
    pub metadata: BTreeMap<String, String>,
    /// Name → (shape, values).
    pub tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
}

impl WeightsFile {
    /// Values in all of the file's tensors together.
    pub fn value_count(&self) -> usize {
        self.tensors.values().map(|(_, v)| v.len()).sum()
    }

    /// The value of a required metadata key.
    pub fn meta(&self, key: &'static str) -> Result<&str, WeightsError> {
        self.metadata
            .get(key)
            .map(String::as_str)
            .ok_or(WeightsError::BadMetadata {
                key,
                reason: "missing".into(),
            })
    }
}

/// Serializes every parameter of `store` with `kind` and `config_json` as metadata.
pub fn to_bytes(
    store: &ParamStore,
    kind: &str,
    config_json: &str,
) -> Result<Vec<u8>, WeightsError> {
    let mut header = serde_json::Map::new();
    let mut meta = serde_json::Map::new();
    meta.insert(META_KIND.into(), kind.into());
    meta.insert(META_CONFIG.into(), config_json.into());
    meta.insert(META_FORMAT.into(), FORMAT_VERSION.into());
    header.insert("__metadata__".into(), meta.into());
    let mut data: Vec<u8> = Vec::new();
    for (name, var) in store.vars() {
        let values = var
            .as_tensor()
            .flatten_all()
            .and_then(|t| t.to_vec1::<f32>())
            .map_err(|e| WeightsError::Tensor {
                name: name.clone(),
                reason: e.to_string(),
            })?;
        let start = data.len();
        for v in &values {
            data.extend_from_slice(&v.to_le_bytes());
        }
        header.insert(
            name.clone(),
            serde_json::json!({
                "dtype": "F32",
                "shape": var.as_tensor().dims(),
                "data_offsets": [start, data.len()],
            }),
        );
    }
    let mut head = serde_json::Value::Object(header).to_string().into_bytes();
    // Readers may map the data section as f32: pad the header to 8-byte alignment with spaces.
    while !head.len().is_multiple_of(8) {
        head.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + head.len() + data.len());
    out.extend_from_slice(&(head.len() as u64).to_le_bytes());
    out.extend_from_slice(&head);
    out.extend_from_slice(&data);
    Ok(out)
}

/// Parses and validates the structure of a file (bounds, dtypes, sizes, finiteness). Checking
/// it against a model is [`check_against`].
pub fn parse(bytes: &[u8]) -> Result<WeightsFile, WeightsError> {
    let len = bytes.len();
    let Some(len_bytes) = bytes.get(..8) else {
        return Err(WeightsError::TooShortForHeaderLength { len });
    };
    let mut n8 = [0u8; 8];
    n8.copy_from_slice(len_bytes);
    let header_len = u64::from_le_bytes(n8);
    let bad_len = WeightsError::BadHeaderLength { header_len, len };
    if header_len > MAX_HEADER_BYTES {
        return Err(bad_len);
    }
    let data_start = 8 + header_len as usize;
    let Some(head) = bytes.get(8..data_start) else {
        return Err(bad_len);
    };
    let head = std::str::from_utf8(head).map_err(|e| WeightsError::BadHeader {
        reason: format!("not UTF-8 ({e})"),
    })?;
    let raw: serde_json::Map<String, serde_json::Value> =
        serde_json::from_str(head).map_err(|e| WeightsError::BadHeader {
            reason: format!("not a JSON object ({e})"),
        })?;
    let data = &bytes[data_start..];
    let mut metadata = BTreeMap::new();
    let mut entries: Vec<(String, Entry)> = Vec::new();
    for (name, v) in raw {
        if name == "__metadata__" {
            metadata = serde_json::from_value(v).map_err(|e| WeightsError::BadHeader {
                reason: format!("__metadata__ is not a string map ({e})"),
            })?;
            continue;
        }
        let e: Entry = serde_json::from_value(v).map_err(|e| WeightsError::BadHeader {
            reason: format!("entry `{name}`: {e}"),
        })?;
        entries.push((name, e));
    }
    if metadata.get(META_FORMAT).map(String::as_str) != Some(FORMAT_VERSION) {
        return Err(WeightsError::BadMetadata {
            key: META_FORMAT,
            reason: format!(
                "{:?}, expected {FORMAT_VERSION:?}",
                metadata.get(META_FORMAT)
            ),
        });
    }
    entries.sort_by_key(|(_, e)| e.data_offsets);
    let mut cursor = 0usize;
    let mut tensors = BTreeMap::new();
    for (name, e) in entries {
        let [s, t] = e.data_offsets;
        let range_err = |reason: String| WeightsError::BadDataRange {
            name: name.clone(),
            start: data_start.saturating_add(s),
            end: data_start.saturating_add(t),
            reason,
        };
        if e.dtype != "F32" {
            return Err(WeightsError::WrongDtype {
                name,
                found: e.dtype,
            });
        }
        if t < s || t > data.len() {
            return Err(range_err(format!("outside the {len}-byte file")));
        }
        if s != cursor {
            return Err(range_err(format!(
                "must start at {} (tensors are packed without gaps or overlap)",
                data_start + cursor
            )));
        }
        let elems = e.shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
        if elems.and_then(|n| n.checked_mul(4)) != Some(t - s) {
            return Err(range_err(format!(
                "{} bytes do not hold shape {:?} of f32",
                t - s,
                e.shape
            )));
        }
        let values: Vec<f32> = data[s..t]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        if let Some(index) = values.iter().position(|v| !v.is_finite()) {
            return Err(WeightsError::NonFinite { name, index });
        }
        cursor = t;
        tensors.insert(name, (e.shape, values));
    }
    if cursor != data.len() {
        return Err(WeightsError::TrailingBytes {
            offset: data_start + cursor,
            count: data.len() - cursor,
        });
    }
    Ok(WeightsFile { metadata, tensors })
}

/// Checks kind, config and the exact tensor set and shapes of `file` against `store`.
pub fn check_against(
    file: &WeightsFile,
    store: &ParamStore,
    kind: &str,
    config_json: &str,
) -> Result<(), WeightsError> {
    let found_kind = file.meta(META_KIND)?;
    if found_kind != kind {
        return Err(WeightsError::WrongKind {
            expected: kind.into(),
            found: found_kind.into(),
        });
    }
    let found_cfg = file.meta(META_CONFIG)?;
    let same = match (
        serde_json::from_str::<serde_json::Value>(found_cfg),
        serde_json::from_str::<serde_json::Value>(config_json),
    ) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if !same {
        return Err(WeightsError::ConfigMismatch {
            expected: config_json.into(),
            found: found_cfg.into(),
        });
    }
    for (name, var) in store.vars() {
        let Some((shape, _)) = file.tensors.get(name) else {
            return Err(WeightsError::MissingTensor { name: name.clone() });
        };
        if shape.as_slice() != var.as_tensor().dims() {
            return Err(WeightsError::WrongShape {
                name: name.clone(),
                expected: var.as_tensor().dims().to_vec(),
                found: shape.clone(),
            });
        }
    }
    if let Some(name) = file.tensors.keys().find(|k| !store.vars().contains_key(*k)) {
        return Err(WeightsError::UnexpectedTensor { name: name.clone() });
    }
    Ok(())
}

/// Copies the file's values into the store's parameters (after [`check_against`] passed).
pub fn assign(file: &WeightsFile, store: &ParamStore) -> Result<(), WeightsError> {
    for (name, var) in store.vars() {
        let tensor_err = |e: candle_core::Error| WeightsError::Tensor {
            name: name.clone(),
            reason: e.to_string(),
        };
        let Some((shape, values)) = file.tensors.get(name) else {
            return Err(WeightsError::MissingTensor { name: name.clone() });
        };
        let t = Tensor::from_slice(values, shape.as_slice(), store.device()).map_err(tensor_err)?;
        var.set(&t).map_err(tensor_err)?;
    }
    store
        .refresh_transposed()
        .map_err(|e| WeightsError::Tensor {
            name: "transposed copies".into(),
            reason: e.to_string(),
        })
}

/// Reads a file into memory.
pub fn read(path: &Path) -> Result<Vec<u8>, WeightsError> {
    std::fs::read(path).map_err(|e| WeightsError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}

/// Writes bytes to a file.
pub fn write(path: &Path, bytes: &[u8]) -> Result<(), WeightsError> {
    std::fs::write(path, bytes).map_err(|e| WeightsError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}
