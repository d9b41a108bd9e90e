//! FSW-063 from the main workspace: builds and runs `fsw/defmt-host`'s decoding test with a nested
//! cargo, so that `cargo test` proves the defmt path.
//!
//! The shim is its own workspace (the root `exclude`s it): in this one, its `defmt` feature on fsw
//! would be unified into every test binary, and none of them links a global logger. It gets its own
//! target directory under this package's test scratch space, so reruns are incremental and its
//! artifacts never mix with the workspace's.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The test that must have run and passed in the shim package.
const SHIM_TEST: &str = "fsw_063_events_logged_through_defmt_decode_from_own_elf";

#[test]
fn fsw_063_defmt_host_shim_decodes_core_events() {
    let cargo: PathBuf =
        std::env::var_os("CARGO").map_or_else(|| env!("CARGO").into(), PathBuf::from);
    let shim = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fsw")
        .join("defmt-host");
    let target_dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("defmt-host");

    let out = Command::new(&cargo)
        .current_dir(&shim)
        .args(["test", "--locked", "--manifest-path"])
        .arg(shim.join("Cargo.toml"))
        .arg("--target-dir")
        .arg(&target_dir)
        // defmt compiles out levels below `error` by default; the core's events are info and warn.
        .env("DEFMT_LOG", "info")
        // Only --target-dir decides where the shim builds.
        .env_remove("CARGO_TARGET_DIR")
        .output()
        .expect("run nested cargo");

    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "defmt-host tests failed ({}):\n--- stdout\n{stdout}\n--- stderr\n{stderr}",
        out.status
    );
    assert!(
        stdout.contains(&format!("test {SHIM_TEST} ... ok")),
        "{SHIM_TEST} did not run:\n{stdout}"
    );
}
