"""The notebook's plain-Python twin runs headless and writes every figure; the committed
notebook has the twin's cells."""

import importlib.util
from conftest import require_module
import os
import pathlib
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"


def test_notebooks_match_their_python_twins():
    spec = importlib.util.spec_from_file_location("make_notebook", EXAMPLES / "make_notebook.py")
    make = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make)
    for name in make.NOTEBOOKS:
        assert (EXAMPLES / f"{name}.ipynb").read_text() == make.render(EXAMPLES / f"{name}.py"), "run python py/examples/make_notebook.py"


def test_closed_loop_example_runs_headless(tmp_path):
    require_module("matplotlib")
    env = dict(os.environ, MPLBACKEND="Agg", SCANSERVO_FIGURES=str(tmp_path))
    done = subprocess.run([sys.executable, str(EXAMPLES / "closed_loop.py")], env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    for name in ["fig5_3_model_error.png", "fig5_4_errors.png", "fig5_speed_torques.png", "table5_2_beams.png"]:
        png = tmp_path / name
        assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert "640 beams" in done.stdout and "estimation" in done.stdout


def test_scene_still_renders(tmp_path):
    require_module("matplotlib")
    out = tmp_path / "scene.png"
    done = subprocess.run([sys.executable, str(EXAMPLES / "scene_still.py"), str(out)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "converged" in done.stdout


def test_robustness_example_runs_headless(tmp_path):
    require_module("matplotlib")
    require_module("pandas")
    env = dict(os.environ, MPLBACKEND="Agg", SCANSERVO_FIGURES=str(tmp_path), SCANSERVO_SAMPLES="2",
               SCANSERVO_ROBUSTNESS=str(tmp_path / "none.parquet"))
    done = subprocess.run([sys.executable, str(EXAMPLES / "robustness.py")], env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    for name in ["robustness_distribution.png", "robustness_dependence.png"]:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert "6 runs, 2 scenarios, cases: thesis, precision, precision, fused control" in done.stdout
