//! Fuzz targets: every reader of input from outside the process, driven by arbitrary bytes.
//!
//! Each target returns normally for any input; a panic, an abort, a hang or an out-of-memory
//! is the defect a fuzzer reports. The readers must answer bad input with their typed errors,
//! so the targets discard those. The two C ABI targets also assert what the ABIs promise for
//! every input (a finite command within ±1 whenever a step succeeds).
//!
//! The same functions run under libFuzzer (`fuzzing/libfuzzer`, docs/reliability.md) and in the
//! test suite over the committed corpus (`corpus_tests.rs`, FUZ-001).

use std::path::Path;

pub mod abi;
#[cfg(test)]
mod corpus_tests;

/// A fuzz target: any bytes in, a normal return out.
pub type Target = fn(&[u8]);

/// Every target by the name of its corpus folder and libFuzzer binary.
pub const TARGETS: [(&str, Target); 8] = [
    ("weights", weights),
    ("calibration", calibration),
    ("config_file", config_file),
    ("config_record", config_record),
    ("episode_record", episode_record),
    ("shard_manifest", shard_manifest),
    ("fsw_abi", abi::fsw_step),
    ("stack_abi", abi::stack_step),
];

/// A safetensors weights file: the structural parse, then the agent its metadata describes.
pub fn weights(data: &[u8]) {
    let _ = models::weights::parse(data);
    let _ = models::Agent::from_bytes_with_mode(data, models::params::ParamMode::Inference);
}

/// A detector calibration file (`<method>.calibration.json`).
pub fn calibration(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = stack::calibration::DetectorCalibration::parse(
            text,
            Path::new("fuzz.calibration.json"),
        );
    }
}

/// A `--config` TOML file.
pub fn config_file(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = aeronav::config_file::flags_of(text, Path::new("fuzz.toml"));
    }
}

/// A manifest read by `--config FILE.json`: its training run record, and its calibration's.
pub fn config_record(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let path = Path::new("fuzz.manifest.json");
        let _ = aeronav::config_file::flags_of_record(text, path, "run", "train");
        let _ = aeronav::config_file::flags_of_record(text, path, "calibration.run", "calibrate");
    }
}

/// A stored episode: the record's JSON, a NUL byte, then the telemetry CSV. Read as it is (a
/// mutated record fails its digest first), then with its digest made to match, so the fuzzer
/// also reaches every check behind the digest.
pub fn episode_record(data: &[u8]) {
    let (json, csv) = match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (data, &[][..]),
    };
    let (Ok(json), Ok(csv)) = (std::str::from_utf8(json), std::str::from_utf8(csv)) else {
        return;
    };
    let files = (Path::new("fuzz.csv"), Path::new("fuzz.json"));
    let seed = serde_json::from_str::<serde_json::Value>(json)
        .ok()
        .and_then(|v| v.get("seed").and_then(serde_json::Value::as_u64))
        .unwrap_or(0);
    let _ = sim_harness::sil::record::parse(json, csv, seed, files);
    if let Ok(sealed) = sim_harness::sil::record::with_digest(json, csv, files.1) {
        let _ = sim_harness::sil::record::parse(&sealed, csv, seed, files);
    }
}

/// A shard folder's `shard.json`: as it is, then with its digest made to match (as for
/// [`episode_record`]).
pub fn shard_manifest(data: &[u8]) {
    use sim_harness::sil::shard::{parse_manifest, ShardManifest};
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("shard.json");
    let _ = parse_manifest(text, path);
    if let Ok(mut m) = serde_json::from_str::<ShardManifest>(text) {
        if let Ok(digest) = m.digest_of() {
            m.digest = digest;
            if let Ok(sealed) = serde_json::to_string(&m) {
                let _ = parse_manifest(&sealed, path);
            }
        }
    }
}
