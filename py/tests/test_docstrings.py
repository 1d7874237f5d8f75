"""`help()` says what the stubs say: every class, method, property, attribute and function
of `scanservo._native` that the stubs document has the stubs' text as its runtime
docstring (py/tools/docstrings.py writes them into the Rust source), and every public
name has a docstring."""

import importlib.util
import inspect
import pathlib

import scanservo
from scanservo import _native

PY = pathlib.Path(__file__).resolve().parents[1]


def _tool():
    spec = importlib.util.spec_from_file_location("docstrings", PY / "tools" / "docstrings.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    return tool


def _runtime_doc(cls, name):
    if cls is None:
        return getattr(_native, name).__doc__
    owner = getattr(_native, cls)
    if name is None:
        return owner.__doc__
    # A property's or an attribute's descriptor carries its doc; a method its own.
    return _doc(inspect.getattr_static(owner, name))


def _doc(value):
    if isinstance(value, (staticmethod, classmethod)):
        value = value.__func__
    return getattr(value, "__doc__", None)


def test_the_rust_source_has_the_stubs_docstrings():
    changed, missing = _tool().sync(check=True)
    assert not missing, missing
    assert not changed, f"run python3 py/tools/docstrings.py: {changed}"


def test_runtime_docstrings_are_the_stubs():
    docs = _tool().stub_docs((PY / "python/scanservo/_native.pyi").read_text())
    assert len(docs) > 60
    for (cls, name), doc in docs.items():
        assert _runtime_doc(cls, name) == doc, (cls, name)


def test_every_public_name_has_a_docstring():
    for name in scanservo.__all__:
        obj = getattr(scanservo, name)
        if callable(obj) or inspect.isclass(obj):
            assert inspect.getdoc(obj), name
        if inspect.isclass(obj):
            for member, value in vars(obj).items():
                if not member.startswith("_") and (callable(value) or isinstance(value, property) or inspect.isgetsetdescriptor(value) or inspect.ismemberdescriptor(value)):
                    assert _doc(value), f"{name}.{member}"
