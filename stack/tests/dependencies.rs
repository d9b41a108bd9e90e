//! STK-001: what flies is a build fact. The flight stack and its C ABI depend on the flight
//! crates (`fsw`, `gnc`, `models`) and their libraries only: no plant (rapier3d), no plotting,
//! no trainer, no report writer, in any normal dependency, direct or transitive.

use std::path::PathBuf;
use std::process::Command;

/// Crates that must never reach a flight build.
const GROUND_ONLY: [&str; 6] = [
    "rapier3d",
    "plotters",
    "aeronav-sim",
    "aeronav-train",
    "aeronav-report",
    "aeronav",
];

/// Every package in the normal (non-dev, non-build) dependency tree of `package`.
fn normal_tree(package: &str) -> Vec<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
    let out = Command::new(cargo)
        .args([
            "tree",
            "--offline",
            "-e",
            "normal",
            "--prefix",
            "none",
            "-p",
            package,
        ])
        .arg("--manifest-path")
        .arg(&manifest)
        .output()
        .expect("cargo tree runs");
    assert!(
        out.status.success(),
        "cargo tree -p {package} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect()
}

#[test]
fn stk_001_flight_stack_and_its_c_abi_have_no_ground_dependency() {
    for package in ["aeronav-stack", "aeronav-stack-capi"] {
        let tree = normal_tree(package);
        for flight in ["aeronav-fsw", "aeronav-gnc", "aeronav-models"] {
            assert!(
                tree.iter().any(|p| p == flight),
                "{package} should depend on {flight}: {tree:?}"
            );
        }
        for ground in GROUND_ONLY {
            assert!(
                !tree.iter().any(|p| p == ground),
                "{package} depends on the ground crate {ground}"
            );
        }
    }
}
