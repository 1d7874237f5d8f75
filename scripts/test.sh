#!/usr/bin/env bash
# Runs every check and test of scanservo: formatting, clippy and rustdoc (fail in seconds on
# a slip), the Rust workspace (unit, integration and doc tests), then the Python package's
# pytest suite against a freshly built wheel.
set -euo pipefail
cd "$(dirname "$0")/.."

cargo fmt --all --check
cargo clippy --workspace --all-targets --locked -- -D warnings
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked

cargo test --locked
# The benches must still build (no timing is checked in tests): built with the tests'
# profile, which reuses the build above (`cargo bench` builds everything again with LTO).
cargo test --locked --benches --no-run

venv=target/test-venv
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --upgrade pip
# pin (Pinocchio) is the independent dynamics oracle of py/tests/test_pinocchio.py.
"$venv/bin/pip" install --quiet "maturin>=1.9.4,<2" pytest numpy matplotlib "pin>=3"
# Sweeps: DataFrames (pandas), the results file in pandas and polars (pyarrow), a Dask
# LocalCluster and Ray as executors.
"$venv/bin/pip" install --quiet pandas pyarrow polars dask distributed ray
# The Foxglove view: the official MCAP reader with its protobuf decoder, and a WebSocket
# client for the live view's protocol test.
"$venv/bin/pip" install --quiet mcap mcap-protobuf-support websockets
# The workspace's target directory (and its one Cargo.lock), in the dev profile (the tests'
# settings, Cargo.toml), which reuses part of the tests' build: cold, the release profile's
# LTO build took 538 s here, the dev one 383 s. `pip install ./py` alone builds the module
# in release.
MATURIN_PEP517_ARGS="--profile dev" CARGO_TARGET_DIR="$PWD/target" "$venv/bin/pip" install --quiet ./py
# The CLI built by `cargo test` above: pytest checks that `simulate` reproduces its summary.
SCANSERVO_CLI="$PWD/target/debug/scanservo" "$venv/bin/python" -m pytest -q py/tests
