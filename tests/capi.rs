//! FSW-090: the C ABI from C. Builds the `no_std` staticlib exactly as docs/capi.md says (nested
//! cargo, `--profile capi`, panic = "abort"), compiles tests/c/fault_scenario.c with the system
//! `cc` against fsw/include and that library, runs it, and checks its verdict and mode timeline.

use std::mem::{offset_of, size_of};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use fsw::icd::{CycleInputs, CycleOutputs, TelemetryFrame};
use fsw::modes::Trigger;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn show(out: &Output) -> String {
    format!(
        "status {}\n--- stdout\n{}\n--- stderr\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

fn run(cmd: &mut Command, what: &str) -> Output {
    match cmd.output() {
        Ok(o) => o,
        Err(e) => panic!("could not run {what} ({cmd:?}): {e}"),
    }
}

/// The staticlib, built in a target dir of its own so the nested cargo does not wait for the
/// outer build's lock (and its panic = "abort" build never mixes with the test build's).
fn build_staticlib(target_dir: &Path) -> PathBuf {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.args(["rustc", "-p", "aeronav-fsw-capi", "--profile", "capi"])
        .args(["--features", "panic-handler", "--crate-type", "staticlib"])
        .arg("--manifest-path")
        .arg(root().join("Cargo.toml"))
        .arg("--target-dir")
        .arg(target_dir);
    let out = run(&mut cmd, "cargo");
    assert!(
        out.status.success(),
        "staticlib build failed: {}",
        show(&out)
    );
    let lib = target_dir.join("capi").join("libaeronav_fsw.a");
    assert!(lib.is_file(), "no {} after the build", lib.display());
    lib
}

fn cc() -> String {
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    if let Err(e) = Command::new(&cc).arg("--version").output() {
        panic!(
            "FSW-090 needs a system C compiler: `{cc} --version` failed ({e}). Install one \
             (e.g. `apt-get install gcc`) or point CC at it."
        );
    }
    cc
}

fn field<'a>(line: &'a str, key: &str) -> Option<&'a str> {
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(key)?.strip_prefix('='))
}

#[test]
fn fsw_090_c_program_steps_scripted_fault() {
    let cc = cc();
    let work = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("capi");
    let lib = build_staticlib(&work.join("target"));
    let exe = work.join("fault_scenario");

    let mut compile = Command::new(&cc);
    compile
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-I"])
        .arg(root().join("fsw").join("include"))
        .arg(root().join("tests").join("c").join("fault_scenario.c"))
        .arg(&lib)
        .arg("-lm")
        .arg("-o")
        .arg(&exe);
    let out = run(&mut compile, &cc);
    assert!(out.status.success(), "cc failed: {}", show(&out));

    let out = run(&mut Command::new(&exe), "fault_scenario");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "the C scenario failed: {}",
        show(&out)
    );
    assert!(
        text.lines().any(|l| l == "PASS"),
        "no PASS line: {}",
        show(&out)
    );

    let timeline = text
        .lines()
        .find_map(|l| l.strip_prefix("mode timeline: "))
        .unwrap_or_else(|| panic!("no mode timeline: {}", show(&out)));
    assert_eq!(
        timeline,
        "Boot -> Nominal -> SafeHold -> Nominal -> Passive -> SafeHold -> Nominal -> SafeHold \
         -> MpcFallback -> Nominal -> SafeHold -> Nominal"
    );

    // C and Rust agree on the layout of the ICD structs.
    let sizes = text
        .lines()
        .find(|l| l.starts_with("abi sizes:"))
        .unwrap_or_else(|| panic!("no abi sizes line: {}", show(&out)));
    let want = [
        ("CycleInputs", size_of::<CycleInputs>()),
        ("CycleOutputs", size_of::<CycleOutputs>()),
        ("TelemetryFrame", size_of::<TelemetryFrame>()),
    ];
    for (name, size) in want {
        assert_eq!(
            field(sizes, name),
            Some(size.to_string().as_str()),
            "sizeof {name}"
        );
    }
    let at = |key: &str| {
        sizes
            .split_whitespace()
            .find_map(|w| w.strip_prefix(key)?.strip_prefix('@'))
            .and_then(|v| v.parse::<usize>().ok())
    };
    assert_eq!(
        at("scores_fresh"),
        Some(offset_of!(CycleInputs, scores_fresh))
    );
    assert_eq!(at("ground"), Some(offset_of!(CycleInputs, ground)));

    // Passive was left by ground Resume, nothing else; the escalation came from the table.
    let transitions: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("transition "))
        .collect();
    let trigger_of = |from_to: &str| {
        transitions
            .iter()
            .find(|l| l.contains(from_to))
            .and_then(|l| field(l, "trigger"))
            .and_then(|t| t.parse::<u8>().ok())
    };
    assert_eq!(
        trigger_of("Passive -> SafeHold"),
        Some(Trigger::GroundResume as u8)
    );
    assert_eq!(
        trigger_of("SafeHold -> MpcFallback"),
        Some(Trigger::Escalate as u8)
    );
    assert_eq!(
        trigger_of("Boot -> Nominal"),
        Some(Trigger::BootComplete as u8)
    );
    assert!(
        text.contains("slip cycle="),
        "the forced overrun raised no slip event"
    );
}

/// FSW-001: the flight core links into a `#![no_std]` staticlib with no allocator. The build itself
/// would fail if `fsw` pulled in std (a second panic handler) or `alloc` (no global allocator);
/// the symbol table is checked as well, so the evidence does not rest on a compiler diagnostic.
#[test]
fn fsw_001_staticlib_has_no_std_or_allocator() {
    let work = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("capi");
    let lib = build_staticlib(&work.join("target"));
    let out = run(
        Command::new("nm").arg("--defined-only").arg(&lib),
        "nm (binutils)",
    );
    let symbols = String::from_utf8_lossy(&out.stdout);
    assert!(
        symbols.contains("aeronav_fsw_step"),
        "nm listed no ABI symbols: {}",
        show(&out)
    );
    let forbidden = [
        "_ZN3std",
        "_ZN5alloc",
        "__rust_alloc",
        "__rg_alloc",
        "__rust_no_alloc_shim",
    ];
    let found: Vec<&str> = symbols
        .lines()
        .filter(|l| forbidden.iter().any(|f| l.contains(f)))
        .collect();
    assert!(
        found.is_empty(),
        "std or allocator symbols in the staticlib: {found:?}"
    );
}
