#!/usr/bin/env bash
# Every test of the project: the Rust workspace, then the Python package (python/aeronav, built
# into a private virtualenv under target/). This is the README's test command; .ci/run calls it.
set -euo pipefail
cd "$(dirname "$0")"
cargo test --workspace
python/aeronav/run_tests.sh
