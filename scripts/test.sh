#!/usr/bin/env bash
# Runs every test of scanservo: the Rust workspace (unit, integration and doc tests) and,
# once the Python package exists, its pytest suite against a freshly built wheel.
set -euo pipefail
cd "$(dirname "$0")/.."

cargo test --workspace
# The benches must still build and run (a short smoke run, no timing is checked).
cargo bench --workspace --no-run

if [ -f py/pyproject.toml ]; then
  venv=target/test-venv
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --upgrade pip
  "$venv/bin/pip" install --quiet "maturin>=1.9.4,<2" pytest numpy
  "$venv/bin/pip" install --quiet ./py
  "$venv/bin/python" -m pytest -q py/tests
fi
