"""Sweeps from Python (docs/sweeps.md): the same spec through the CLI and through
`scanservo.sweep` on a Dask LocalCluster, on Ray and on the default process pool gives the
same rows; the result file reads in pandas and polars; a bad spec is a clear error."""

import os
import subprocess

import pytest

import scanservo
from conftest import require_cli, require_module

pd = require_module("pandas")

# Short runs: a 1 cm course, 0.2 s of settling; the thesis's estimator and ours on the same
# random model errors and speeds.
SPEC = {
    "samples": 3,
    "seed": 11,
    "fixed": {"trajectory": {"length": 0.01}, "loop": {"settle_time": 0.2}},
    "grid": {"preset": ["estimation", "precision"]},
    "random": {
        "robot": {"model_error_d_y": {"uniform": [-0.002, 0.002]}},
        "trajectory": {"speed": {"uniform": [0.007, 0.035]}},
    },
}

SPEC_TOML = """
samples = 3
seed = 11
[fixed]
trajectory.length = 0.01
loop.settle_time = 0.2
[grid]
preset = ["estimation", "precision"]
[random]
robot.model_error_d_y = { uniform = [-0.002, 0.002] }
trajectory.speed = { uniform = [0.007, 0.035] }
"""


def _comparable(df):
    """The machine-independent columns, missing values as None."""
    df = df.drop(columns=list(scanservo.MACHINE_DEPENDENT))
    return df.astype(object).where(df.notna(), None)


def _assert_same_rows(a, b):
    assert list(a.columns) == list(b.columns)
    pd.testing.assert_frame_equal(_comparable(a), _comparable(b), check_dtype=False, check_exact=True)


@pytest.fixture(scope="module")
def cli_table(tmp_path_factory):
    cli = require_cli()
    d = tmp_path_factory.mktemp("sweep")
    (d / "spec.toml").write_text(SPEC_TOML)
    subprocess.run([cli, "sweep", str(d / "spec.toml"), "--out", str(d / "out"), "--quiet"], check=True)
    return d / "out" / "results.parquet"


def test_the_table_reads_in_pandas_and_polars(cli_table):
    df = pd.read_parquet(cli_table)
    assert len(df) == 6 and list(df["index"]) == list(range(6))
    assert list(df["preset"]) == ["estimation"] * 3 + ["precision"] * 3
    # Both cells saw the same draws (common random numbers).
    assert list(df["trajectory.speed"][:3]) == list(df["trajectory.speed"][3:])
    assert df["error"].isna().all()
    assert (df["max_total_error_mm"] > 0).all()
    # The calibrating estimator's section is null for the thesis's runs.
    assert df["calibration.course_error_mm"][:3].isna().all()
    assert df["calibration.course_error_mm"][3:].notna().all()
    polars = require_module("polars")
    p = polars.read_parquet(cli_table)
    assert p.columns == list(df.columns)
    assert p["max_total_error_mm"].to_list() == list(df["max_total_error_mm"])


def test_dask_local_cluster_gives_the_cli_rows(cli_table):
    distributed = require_module("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            df = scanservo.sweep(SPEC, executor=client.get_executor(), progress=False)
    _assert_same_rows(df, pd.read_parquet(cli_table))


def test_ray_gives_the_cli_rows(cli_table):
    ray = require_module("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        df = scanservo.sweep(SPEC, executor=scanservo.RayExecutor(), progress=False)
    finally:
        ray.shutdown()
    _assert_same_rows(df, pd.read_parquet(cli_table))


def test_the_default_process_pool_and_a_toml_file_give_the_cli_rows(cli_table, tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC_TOML)
    seen = []
    df = scanservo.sweep(spec, progress=lambda done, runs: seen.append((done, runs)))
    assert seen[-1] == (6, 6) and len(seen) == 6
    _assert_same_rows(df, pd.read_parquet(cli_table))


def test_a_run_is_reproducible_from_spec_and_index():
    a = scanservo.sweep_run(SPEC, 4)
    b = scanservo.sweep_run(SPEC_TOML, 4)
    for k in scanservo.MACHINE_DEPENDENT:
        a.pop(k), b.pop(k)
    assert a == b
    assert (a["index"], a["sample"], a["preset"]) == (4, 1, "precision")
    assert len([k for k in a if k.startswith("robot.model_error_d_y[")]) == 7


@pytest.mark.parametrize(
    "spec, names",
    [
        ({**SPEC, "samples": -1}, "`samples`"),
        ({**SPEC, "grid": {"trajectory": {"speed": []}}}, "`grid.trajectory.speed`"),
        ({**SPEC, "random": {"trajectory": {"speed": {"uniform": [0.02, 0.01]}}}}, "`random.trajectory.speed`"),
        ({**SPEC, "fixed": {"trajectory": {"sped": 0.01}}}, "sped"),
        ({**SPEC, "sampels": 2}, "sampels"),
    ],
)
def test_a_bad_spec_names_the_key_before_any_run(spec, names):
    with pytest.raises(ValueError, match=names):
        scanservo.sweep(spec, executor=_NoRuns(), progress=False)


def test_a_spec_of_the_wrong_type_is_a_type_error():
    with pytest.raises(TypeError, match="spec"):
        scanservo.sweep_run(3.5, 0)
    with pytest.raises(ValueError, match="has 6 runs"):
        scanservo.sweep_run(SPEC, 6)


class _NoRuns:
    """An executor that fails the test if anything is submitted."""

    def submit(self, *args, **kwargs):  # pragma: no cover - reached only on a bug
        raise AssertionError("a run was submitted for a bad spec")
