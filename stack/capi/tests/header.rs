//! SIL-081: the committed include/aeronav_stack.h is what cbindgen generates from this crate.
//! `AERONAV_BLESS=1 cargo test -p aeronav-stack-capi --test header` rewrites it.

use std::path::PathBuf;

#[test]
fn sil_081_stack_header_is_current_and_declares_the_abi() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let mut out = Vec::new();
    cbindgen::Builder::new()
        .with_crate(&dir)
        .with_config(config)
        .generate()
        .expect("cbindgen generates")
        .write(&mut out);
    let generated = String::from_utf8(out).expect("UTF-8 header");
    let path = dir.join("include").join("aeronav_stack.h");
    if std::env::var_os("AERONAV_BLESS").is_some() {
        std::fs::write(&path, &generated).expect("write header");
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "{} is stale; regenerate with AERONAV_BLESS=1 cargo test -p aeronav-stack-capi --test header",
        path.display()
    );
    for name in [
        "#include \"aeronav_fsw.h\"",
        "aeronav_stack_init",
        "aeronav_stack_step",
        "aeronav_stack_telemetry",
        "aeronav_stack_last_error",
        "aeronav_stack_free",
        "typedef struct AeronavStack AeronavStack",
        "AeronavStackFrame",
        "AeronavSensorFrame sensors",
        "AERONAV_STACK_STATUS_BAD_FRAME",
    ] {
        assert!(generated.contains(name), "header lacks {name}");
    }
}
