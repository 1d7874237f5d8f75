#!/usr/bin/env bash
# Runs every check and test of scanservo: formatting, clippy and rustdoc (fail in seconds on
# a slip), the Rust workspace (unit, integration and doc tests), then the Python package's
# pytest suite against a freshly built wheel.
set -euo pipefail
cd "$(dirname "$0")/.."

# The Python suite's environment is installed in the background while Rust builds and
# tests: downloading and unpacking the wheels costs the network, not the two cores.
venv=target/test-venv
mkdir -p target
(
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
  # ROS 2 bags: foreign readers of what `--ros2-bag` writes (rosbags: rosbag2, MCAP and CDR
  # of its own with ROS 2 Humble's types; mcap-ros2-support: decodes by the file's schemas).
  "$venv/bin/pip" install --quiet rosbags mcap-ros2-support
  # The notebooks, run from their folder in a fresh kernel.
  "$venv/bin/pip" install --quiet nbclient nbformat ipykernel
) > target/test-venv.log 2>&1 &
venv_pid=$!
trap 'kill "$venv_pid" 2>/dev/null || true' EXIT

cargo fmt --all --check
cargo clippy --workspace --all-targets --locked -- -D warnings
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked

cargo test --locked
# The benches must still build (no timing is checked in tests): built with the tests'
# profile, which reuses the build above (`cargo bench` builds everything again with LTO).
cargo test --locked --benches --no-run

if ! wait "$venv_pid"; then
  cat target/test-venv.log >&2
  echo "installing the Python test environment failed (above)" >&2
  exit 1
fi
# The workspace's target directory (and its one Cargo.lock), in the dev profile (the tests'
# settings, Cargo.toml): the module's dependencies carry the features the tests' build
# turned on (py/Cargo.toml), so only pyo3, numpy and the module itself are compiled here.
# `pip install ./py` alone builds the module in release. `[all]`: its extras resolve (all
# installed above).
MATURIN_PEP517_ARGS="--profile dev" CARGO_TARGET_DIR="$PWD/target" "$venv/bin/pip" install --quiet "./py[all]"
# The CLI built by `cargo test` above: pytest checks that `simulate` reproduces its summary.
SCANSERVO_CLI="$PWD/target/debug/scanservo" "$venv/bin/python" -m pytest -q py/tests
