//! Build identity of what a flight is made of, for the SIL's episode keys.
//!
//! A stored SIL episode is reused (resume, `aeronav paper`) only when its key matches; the key
//! hashes the configuration and the weights, and — from this script — the sources of every crate
//! a flight runs: the flight crates (`fsw`, `gnc`, `models`, `stack`) and this one (plant,
//! sensors, SIL executive, store), the locked dependency versions, and how they are compiled
//! (optimization level, debug assertions, target features). Training (`train/`) and presentation
//! (`report/`) are other crates, so they are outside the digest by construction. Without it, a
//! campaign resumed after a code change (a kernel that rounds differently, a new filter gain)
//! would mix episodes of two programs in one table. The digest is conservative: a change anywhere
//! in these sources, even a comment, gives new keys, and the episodes are flown again.

use std::fs;
use std::path::{Path, PathBuf};

/// Sources that decide a flight, relative to this crate's manifest directory.
const FLIGHT_SOURCES: [&str; 6] = [
    "src",
    "../fsw/src",
    "../gnc/src",
    "../models/src",
    "../stack/src",
    "../Cargo.lock",
];

/// FNV-1a 64 (the same function as `sil::spec::fnv1a64`, which a build script cannot import).
fn fnv1a64(mut h: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Every file under `path` (or `path` itself), recursively; unreadable entries are skipped,
/// since a missing optional file (no `Cargo.lock` in a packaged build) must not fail the build.
fn collect(path: &Path, out: &mut Vec<PathBuf>) {
    if path.is_file() {
        out.push(path.to_path_buf());
    } else if let Ok(entries) = fs::read_dir(path) {
        for entry in entries.flatten() {
            collect(&entry.path(), out);
        }
    }
}

fn main() {
    let root =
        PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for rel in FLIGHT_SOURCES {
        let p = root.join(rel);
        println!("cargo:rerun-if-changed={}", p.display());
        collect(&p, &mut files);
    }
    // Sorted relative paths: the digest does not depend on the directory order or the checkout.
    let mut named: Vec<(String, PathBuf)> = files
        .into_iter()
        .map(|p| {
            let rel = p
                .strip_prefix(&root)
                .unwrap_or(&p)
                .to_string_lossy()
                .replace('\\', "/");
            (rel, p)
        })
        .collect();
    named.sort();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for (rel, p) in &named {
        if let Ok(bytes) = fs::read(p) {
            h = fnv1a64(h, rel.as_bytes());
            h = fnv1a64(h, &(bytes.len() as u64).to_le_bytes());
            h = fnv1a64(h, &bytes);
        }
    }
    // The same sources built another way can be another program to the bit: until SIM-018 the
    // dev profile and release flew an episode identically for a few hundred cycles and then
    // parted in the last digits (an optimized build folded `sinf` over the LiDAR's constant
    // elevation table at compile time, in double; opt-level 1 called glibc's `sinf`, one ulp
    // off at −13°). That one is fixed; others like it would be silent. So the optimization
    // level, the debug assertions, the target and its compile-time features are part of the
    // identity; `release` and `campaign` (fat LTO, verified bit-identical to release) share
    // theirs.
    let codegen = [
        "TARGET",
        "OPT_LEVEL",
        "CARGO_CFG_DEBUG_ASSERTIONS",
        "CARGO_CFG_TARGET_FEATURE",
    ]
    .map(|k| format!("{k}={}", std::env::var(k).unwrap_or_default()))
    .join(";");
    h = fnv1a64(h, codegen.as_bytes());
    println!("cargo:rustc-env=AERONAV_FLIGHT_CODE_DIGEST={h:016x}");
}
