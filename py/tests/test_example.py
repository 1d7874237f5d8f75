"""Each notebook runs top to bottom from its own folder (as Jupyter opens it: nbclient, a
fresh kernel) and writes every figure; the committed notebooks have their plain-Python
twins' cells and no outputs."""

import importlib.util
import json
from conftest import require_module
import os
import pathlib
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"


def run_notebook(name, env):
    """Executes py/examples/`name`.ipynb in a fresh kernel from py/examples with `env` on
    top of ours; its printed output."""
    nbformat = require_module("nbformat")
    nbclient = require_module("nbclient")
    require_module("ipykernel")
    notebook = nbformat.read(EXAMPLES / f"{name}.ipynb", as_version=4)
    saved = dict(os.environ)
    os.environ.update(env)
    try:
        nbclient.NotebookClient(notebook, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(EXAMPLES)}}).execute()
    finally:
        os.environ.clear()
        os.environ.update(saved)
    return "".join(
        out.get("text", "") for cell in notebook.cells if cell.cell_type == "code" for out in cell.outputs if out.get("name") == "stdout"
    )


def test_notebooks_match_their_python_twins():
    spec = importlib.util.spec_from_file_location("make_notebook", EXAMPLES / "make_notebook.py")
    make = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make)
    for name in make.NOTEBOOKS:
        assert (EXAMPLES / f"{name}.ipynb").read_text() == make.render(EXAMPLES / f"{name}.py"), "run python py/examples/make_notebook.py"


def test_closed_loop_notebook_runs_from_its_folder(tmp_path):
    require_module("matplotlib")
    stdout = run_notebook("closed_loop", dict(MPLBACKEND="Agg", SCANSERVO_FIGURES=str(tmp_path)))
    for name in ["fig5_3_model_error.png", "fig5_4_errors.png", "fig5_speed_torques.png", "table5_2_beams.png"]:
        png = tmp_path / name
        assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert "640 beams" in stdout and "estimation" in stdout


def test_committed_notebooks_have_no_outputs():
    for name in ["closed_loop", "robustness"]:
        nb = json.loads((EXAMPLES / f"{name}.ipynb").read_text())
        assert all(not c.get("outputs") for c in nb["cells"]), name


def test_scene_still_renders(tmp_path):
    require_module("matplotlib")
    out = tmp_path / "scene.png"
    done = subprocess.run([sys.executable, str(EXAMPLES / "scene_still.py"), str(out)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "converged" in done.stdout


def test_robustness_notebook_runs_from_its_folder(tmp_path):
    require_module("matplotlib")
    require_module("pandas")
    env = dict(MPLBACKEND="Agg", SCANSERVO_FIGURES=str(tmp_path), SCANSERVO_SAMPLES="2",
               SCANSERVO_ROBUSTNESS=str(tmp_path / "none.parquet"))
    stdout = run_notebook("robustness", env)
    for name in ["robustness_distribution.png", "robustness_dependence.png"]:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert "6 runs, 2 scenarios, cases: thesis, precision, precision, fused control" in stdout
