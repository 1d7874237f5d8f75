"""Writes each notebook (closed_loop.ipynb, robustness.ipynb) from its plain-Python twin
("# %%" cells), so the two never drift apart: `python py/examples/make_notebook.py`. The
test suite checks that the committed notebooks match."""

import json
import pathlib
import sys

HERE = pathlib.Path(__file__).parent


def cells(source: str):
    """Splits percent-format source into (kind, lines) cells."""
    out = []
    for block in source.split("# %%")[1:]:
        head, _, body = block.partition("\n")
        kind = "markdown" if "[markdown]" in head else "code"
        lines = body.strip("\n").split("\n")
        if kind == "markdown":
            lines = [l[2:] if l.startswith("# ") else l.lstrip("#") for l in lines]
        out.append((kind, lines))
    return out


def notebook(source: str) -> dict:
    nb_cells = []
    for i, (kind, lines) in enumerate(cells(source)):
        text = [l + "\n" for l in lines[:-1]] + [lines[-1]]
        # nbformat 4.5 gives every cell an id.
        cell = {"cell_type": kind, "id": f"cell-{i}", "metadata": {}, "source": text}
        if kind == "code":
            cell.update(execution_count=None, outputs=[])
        nb_cells.append(cell)
    return {
        "cells": nb_cells,
        "metadata": {"kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"}, "language_info": {"name": "python"}},
        "nbformat": 4,
        "nbformat_minor": 5,
    }


def render(py_path: pathlib.Path) -> str:
    return json.dumps(notebook(py_path.read_text()), indent=1, ensure_ascii=False) + "\n"


NOTEBOOKS = ["closed_loop", "robustness"]

if __name__ == "__main__":
    for name in NOTEBOOKS:
        target = HERE / f"{name}.ipynb"
        target.write_text(render(HERE / f"{name}.py"))
        print(f"wrote {target}", file=sys.stderr)
