//! Link flags for the defmt decoding test (SPEC §7).
//!
//! The decoder reads the interned format strings from the `.defmt` section of the test binary's
//! own ELF. defmt's linker script defines that section but is written for bare-metal targets, where
//! it extends the board's script; on a hosted target it must be *inserted* into the linker's default
//! script (`INSERT AFTER .comment;`, which lld accepts only right after a SECTIONS block, so before
//! the script's ASSERT), and the binary linked non-PIE (with PIE the section's symbol addresses are
//! relocated at load time and the process segfaults). Both flags go to this package's test targets
//! only: nothing else is linked this way.
//!
//! `defmt.x.in` is defmt 1.2.0's script verbatim (defmt's build script puts its copy in its own
//! OUT_DIR, which no dependent can name). Keep it identical to the locked defmt's when upgrading;
//! the decoding test fails if the two disagree on the section layout.

use std::{env, fs, path::PathBuf, process::ExitCode};

const SCRIPT: &str = include_str!("defmt.x.in");
const ANCHOR: &str = "\nASSERT(";

fn main() -> ExitCode {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=defmt.x.in");
    let Some(at) = SCRIPT.find(ANCHOR) else {
        eprintln!(
            "defmt.x.in has no top-level ASSERT to insert before: has defmt's script changed?"
        );
        return ExitCode::FAILURE;
    };
    let script = format!(
        "{}\nINSERT AFTER .comment;\n{}",
        &SCRIPT[..at],
        &SCRIPT[at..]
    );
    let Some(out) = env::var_os("OUT_DIR").map(PathBuf::from) else {
        eprintln!("OUT_DIR is not set: run this through cargo");
        return ExitCode::FAILURE;
    };
    let path = out.join("defmt-host.x");
    if let Err(e) = fs::write(&path, script) {
        eprintln!("cannot write {}: {e}", path.display());
        return ExitCode::FAILURE;
    }
    println!("cargo:rustc-link-arg-tests=-no-pie");
    println!("cargo:rustc-link-arg-tests=-T{}", path.display());
    ExitCode::SUCCESS
}
