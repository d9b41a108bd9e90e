#!/usr/bin/env bash
# Every test of the project: the Rust workspace, then the Python package (python/aeronav, built
# into a private virtualenv under target/). This is the README's test command; .ci/run calls it.
#
# `--lib --bins --tests` runs every unit and integration test and skips building the examples
# (benches and tools; `cargo clippy --workspace --all-targets` checks that they compile) and the
# doctests (the crates have none). The Python extension is built by run_tests.sh with maturin.
set -euo pipefail
cd "$(dirname "$0")"
cargo test --workspace --exclude aeronav-py --lib --bins --tests
python/aeronav/run_tests.sh
