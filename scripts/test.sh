#!/usr/bin/env bash
# Runs every test of scanservo: the Rust workspace (unit, integration and doc tests) and,
# once the Python package exists, its pytest suite against a freshly built wheel.
set -euo pipefail
cd "$(dirname "$0")/.."

cargo test --workspace
# The benches must still build (no timing is checked in tests).
cargo bench --workspace --no-run

if [ -f py/pyproject.toml ]; then
  venv=target/test-venv
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --upgrade pip
  "$venv/bin/pip" install --quiet "maturin>=1.9.4,<2" pytest numpy matplotlib
  # Share the Rust build with the workspace.
  CARGO_TARGET_DIR="$PWD/target" "$venv/bin/pip" install --quiet ./py
  # The CLI built by `cargo test` above: pytest checks that `simulate` reproduces its summary.
  SCANSERVO_CLI="$PWD/target/debug/scanservo" "$venv/bin/python" -m pytest -q py/tests
fi
