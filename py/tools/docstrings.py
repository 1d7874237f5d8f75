"""Writes the runtime docstrings of `scanservo._native` from its stubs (`_native.pyi`), so
`help()`, Jupyter's `?` and an editor's hover say the same: each class's, method's,
property's, attribute's and function's text in the stubs becomes the `///` comment of its
Rust item in py/src (pyo3 makes those the `__doc__`). A class's `__init__` text follows
its own (Python shows the class's for the constructor). Dunder methods other than
`__init__` keep Python's own.

    python3 py/tools/docstrings.py            # rewrite py/src/*.rs
    python3 py/tools/docstrings.py --check    # exit 1 where a comment differs

py/tests/test_docstrings.py checks the built module against the stubs."""

import ast
import pathlib
import re
import sys

PY = pathlib.Path(__file__).resolve().parents[1]
STUB = PY / "python/scanservo/_native.pyi"
SOURCES = sorted((PY / "src").glob("*.rs"))


def stub_docs(text):
    """{(class or None, name or None): docstring}: a class's at (Class, None), a module
    function's at (None, name)."""
    docs = {}
    for node in ast.parse(text).body:
        if isinstance(node, ast.FunctionDef):
            docs[(None, node.name)] = ast.get_docstring(node)
        if not isinstance(node, ast.ClassDef) or node.name == "RobustKernel":
            continue
        own = ast.get_docstring(node) or ""
        body = node.body
        for i, item in enumerate(body):
            if isinstance(item, ast.FunctionDef):
                doc = ast.get_docstring(item)
                if item.name == "__init__":
                    own = f"{own}\n\n{doc}" if doc else own
                elif not item.name.startswith("__") and doc:
                    docs[(node.name, item.name)] = doc
            elif isinstance(item, ast.AnnAssign) and i + 1 < len(body):
                after = body[i + 1]
                if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str):
                    docs[(node.name, item.target.id)] = ast.get_docstring(ast.Module(body=[after], type_ignores=[]))
        docs[(node.name, None)] = own
    return docs


def doc_lines(doc, indent):
    return [f"{indent}///" + (f" {line}" if line else "") for line in doc.split("\n")]


def replace_doc(lines, at, doc):
    """Puts `doc` as the `///` block of the item whose first line (after its attributes)
    is `at`; returns how many lines the file grew by."""
    indent = re.match(r"\s*", lines[at]).group(0)
    top = at
    # Up over the item's attributes, each one line or several (`#[pyo3(` to `)]`).
    while top > 0:
        above = lines[top - 1].strip()
        if above.startswith("#["):
            top -= 1
        elif above.endswith("]"):
            first = top - 1
            while first > 0 and not lines[first].strip().startswith("#["):
                first -= 1
            top = first
        else:
            break
    start = top
    while start > 0 and lines[start - 1].strip().startswith("///"):
        start -= 1
    new = doc_lines(doc, indent)
    lines[start:top] = new
    return len(new) - (top - start)


def items(lines):
    """{(class or None, name or None): line index} of the Rust items the stubs document:
    `struct` of a `#[pyclass]` (and its fields), `fn`s of its `#[pymethods]` blocks (a
    `#[new]` one as `__init__`), `#[pyfunction]` fns."""
    found = {}
    impl = None
    pyclass = pymethods = pyfunction = get_all = False
    struct = None
    for i, line in enumerate(lines):
        s = line.strip()
        if s.startswith("#[pyclass"):
            pyclass, get_all = True, "get_all" in s
        elif s == "#[pymethods]":
            pymethods = True
        elif s == "#[pyfunction]":
            pyfunction = True
        m = re.match(r"pub\(crate\) struct (\w+)", s)
        if m and pyclass:
            found[(m.group(1), None)] = i
            # The fields of a `get_all` class are its attributes.
            struct = m.group(1) if s.endswith("{") and get_all else None
            pyclass = False
            continue
        if struct:
            if s == "}":
                struct = None
            else:
                f = re.match(r"pub\(crate\) (\w+):", s)
                if f:
                    found[(struct, f.group(1))] = i
            continue
        m = re.match(r"impl (\w+) \{", s)
        if m:
            impl = m.group(1) if pymethods else None
            pymethods = False
            continue
        if line.startswith("}"):
            impl = None
        m = re.match(r"(?:pub\(crate\) )?fn (\w+)", s)
        if m and impl:
            found.setdefault((impl, m.group(1)), i)
        elif m and pyfunction:
            found[(None, m.group(1))] = i
            pyfunction = False
    return found


def sync(check):
    docs = stub_docs(STUB.read_text())
    placed, changed = set(), []
    for path in SOURCES:
        lines = path.read_text().split("\n")
        before = list(lines)
        for _ in range(2):  # positions move as blocks change length: find them again
            for key, doc in docs.items():
                where = items(lines).get(key)
                if where is not None and doc:
                    replace_doc(lines, where, doc)
                    placed.add(key)
        if lines != before:
            changed.append(path)
            if not check:
                path.write_text("\n".join(lines))
    missing = [k for k in docs if k not in placed]
    return changed, missing


if __name__ == "__main__":
    check = "--check" in sys.argv[1:]
    changed, missing = sync(check)
    for key in missing:
        print(f"no Rust item for the stub's {key}", file=sys.stderr)
    for path in changed:
        print(("differs: " if check else "wrote ") + str(path.relative_to(PY.parent)))
    sys.exit(1 if (check and changed) or missing else 0)
