#!/usr/bin/env bash
# Builds the `aeronav` Python extension into a private virtualenv and runs its pytest
# suite. Needs only python3 (>= 3.11) with venv/pip, and the Rust toolchain. Idempotent: a rerun
# reuses the virtualenv (reinstalling the pins only when requirements-test.txt changed) and
# cargo's incremental build, so it takes seconds.
#
#   AERONAV_PYENV       virtualenv path          (default: <repo>/target/pyenv)
#   AERONAV_PY_PROFILE  cargo profile            (default: dev, the test build's)
#   PYTHON              interpreter for the venv (default: python3)
# Extra arguments go to pytest.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
VENV="${AERONAV_PYENV:-$ROOT/target/pyenv}"
PYTHON="${PYTHON:-python3}"
# The workspace's target directory and, by default, the test build's profile: the extension is a
# workspace member, so this build reuses the dependencies `cargo test` already compiled.
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}"
PROFILE="${AERONAV_PY_PROFILE:-dev}"
export PIP_DISABLE_PIP_VERSION_CHECK=1

"$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' \
  || { echo "run_tests.sh: $PYTHON is older than 3.11" >&2; exit 2; }
command -v cargo >/dev/null || { echo "run_tests.sh: cargo not found" >&2; exit 2; }

if ! "$VENV/bin/python" -c 'import sys' 2>/dev/null; then
  echo "== creating virtualenv $VENV"
  rm -rf "$VENV"
  "$PYTHON" -m venv "$VENV"
fi

REQ="$HERE/requirements-test.txt"
REQ_TB="$HERE/requirements-tensorboard.txt"
STAMP="$VENV/.aeronav-requirements.sha256"
WANT="$(cat "$REQ" "$REQ_TB" | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$STAMP" 2>/dev/null || true)" != "$WANT" ]; then
  echo "== installing pinned requirements"
  "$VENV/bin/python" -m pip install -q -r "$REQ"
  "$VENV/bin/python" -m pip install -q --no-deps -r "$REQ_TB"
  echo "$WANT" > "$STAMP"
fi

echo "== building the extension (profile $PROFILE)"
WHEELS="$CARGO_TARGET_DIR/wheels"
rm -rf "$WHEELS"
"$VENV/bin/maturin" build --profile "$PROFILE" --strip --quiet --interpreter "$VENV/bin/python" \
  -m "$HERE/Cargo.toml" -o "$WHEELS"
"$VENV/bin/python" -m pip install -q --no-deps --force-reinstall "$WHEELS"/aeronav-*.whl

echo "== pytest"
cd "$HERE"
exec "$VENV/bin/python" -m pytest -q -p no:cacheprovider tests "$@"
