"""The optional dependencies are declared as extras, and a missing one is an ImportError
that names the extra to install."""

import os
import sys

import pytest

import scanservo

tomllib = pytest.importorskip("tomllib")

PYPROJECT = os.path.join(os.path.dirname(__file__), "..", "pyproject.toml")


def test_each_optional_module_is_in_an_extra():
    with open(PYPROJECT, "rb") as f:
        extras = tomllib.load(f)["project"]["optional-dependencies"]
    names = {k: {r.split(">")[0].split("[")[0] for r in v} for k, v in extras.items()}
    assert names["sweep"] == {"pandas", "pyarrow"}
    assert names["plot"] == {"matplotlib"}
    assert names["cluster"] == {"distributed", "ray"}
    assert extras["all"] == ["scanservo[sweep,plot,cluster]"]


@pytest.mark.parametrize(
    "module, call, extra",
    [
        ("pandas", lambda: scanservo.sweep("examples/sweep.toml"), "sweep"),
        ("pandas", lambda: scanservo.replay("no-bag", config={}), "sweep"),
        ("ray", lambda: scanservo.RayExecutor(), "cluster"),
    ],
)
def test_a_missing_optional_module_names_its_extra(monkeypatch, module, call, extra):
    # A None entry in sys.modules makes `import` of it raise ImportError.
    monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(ImportError, match=rf"needs {module}: pip install 'scanservo\[{extra}\]'"):
        call()
