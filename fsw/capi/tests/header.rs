//! FSW-089: the committed C header is exactly what cbindgen generates from this crate and the ICD.
//! `AERONAV_BLESS=1 cargo test -p aeronav-fsw-capi --test header` rewrites it.

use std::path::PathBuf;

fn paths() -> (PathBuf, PathBuf, PathBuf) {
    let crate_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let config = crate_dir.join("cbindgen.toml");
    let header = crate_dir.join("..").join("include").join("aeronav_fsw.h");
    (crate_dir, config, header)
}

fn generate() -> String {
    let (crate_dir, config_path, _) = paths();
    let config = match cbindgen::Config::from_file(&config_path) {
        Ok(c) => c,
        Err(e) => panic!("reading {}: {e}", config_path.display()),
    };
    let bindings = match cbindgen::Builder::new()
        .with_crate(&crate_dir)
        .with_config(config)
        .generate()
    {
        Ok(b) => b,
        Err(e) => panic!("cbindgen failed: {e}"),
    };
    let mut out = Vec::new();
    bindings.write(&mut out);
    match String::from_utf8(out) {
        Ok(s) => s,
        Err(e) => panic!("cbindgen wrote non-UTF-8: {e}"),
    }
}

#[test]
fn fsw_089_header_is_current() {
    let (_, _, header) = paths();
    let generated = generate();
    if std::env::var_os("AERONAV_BLESS").is_some() {
        if let Err(e) = std::fs::write(&header, &generated) {
            panic!("writing {}: {e}", header.display());
        }
        return;
    }
    let committed = std::fs::read_to_string(&header).unwrap_or_default();
    if committed != generated {
        let first = committed
            .lines()
            .zip(generated.lines())
            .position(|(a, b)| a != b)
            .unwrap_or_else(|| committed.lines().count().min(generated.lines().count()));
        panic!(
            "{} is stale (first difference at line {}); regenerate with \
             AERONAV_BLESS=1 cargo test -p aeronav-fsw-capi --test header",
            header.display(),
            first + 1
        );
    }
}

/// The header names every exported function and the types their signatures use.
#[test]
fn fsw_089_header_declares_the_abi() {
    let h = generate();
    for name in [
        "aeronav_fsw_default_config",
        "aeronav_fsw_init",
        "aeronav_fsw_step",
        "aeronav_fsw_mode",
        "aeronav_fsw_telemetry",
        "aeronav_fsw_pop_event",
        "typedef struct AeronavCycleInputs",
        "typedef struct AeronavTelemetryFrame",
        "AeronavFswConfig",
        "AeronavEventRecord",
        "AERONAV_STATUS_BUSY",
        "AERONAV_MODE_PASSIVE",
        "aeronav_fsw_abi_version",
        "AERONAV_FSW_ABI_VERSION",
    ] {
        assert!(h.contains(name), "header lacks {name}");
    }
    // The bare-metal link's panic plumbing is for the linker; C must not see it as an API.
    for name in ["abort", "rust_eh_personality"] {
        assert!(!h.contains(name), "header declares {name}");
    }
}
