"""Every Python snippet of README.md, py/README.md and docs/ runs as written: each in a
fresh interpreter (`python -c`, as pasted into a REPL or a notebook cell), from a
directory of its own where `examples/` is the repository's (as from the repository's
root), with the extras installed."""

import os
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
DOCUMENTS = ["README.md", "py/README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md"))]


def snippets():
    for name in DOCUMENTS:
        text = (ROOT / name).read_text()
        for k, block in enumerate(re.findall(r"^```python\n(.*?)^```", text, re.S | re.M)):
            yield pytest.param(block, id=f"{name}:{k}")


SNIPPETS = list(snippets())


def test_the_documents_have_snippets():
    # The expression would find none after a change of fences: the test below would pass empty.
    assert len(SNIPPETS) >= 8, [p.id for p in SNIPPETS]


@pytest.mark.parametrize("code", SNIPPETS)
def test_snippet_runs_as_written(code, tmp_path):
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    env = dict(os.environ, MPLBACKEND="Agg")
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, f"{code}\n--- stderr:\n{done.stderr[-4000:]}"
