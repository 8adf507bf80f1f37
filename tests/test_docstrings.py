"""Every public name has a numpydoc docstring, with a Parameters section where it takes parameters.

The public names are those of each package's ``__all__``; the API reference of the documentation site
(``docs/conf.py``, ``PACKAGES``) is generated from the same lists.
"""

from __future__ import annotations

import ast
import doctest
import importlib
import inspect
import re
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: every package with an ``__all__`` (``studies`` has none: its modules are commands)
PACKAGES = ["vsadyn", "vsadyn.metrics", "vsadyn.io", "vsadyn.sim", "identification", "observers", "learned"]
TOP = {p.split(".")[0] for p in PACKAGES} | {"studies"}
SECTION = re.compile(r"^[ \t]*Parameters[ \t]*\n[ \t]*-{3,}[ \t]*$", re.MULTILINE)
SELF = {"self", "cls"}


def _public(package: str) -> list[tuple[str, object]]:
    mod = importlib.import_module(package)
    return [(f"{package}.{name}", getattr(mod, name)) for name in mod.__all__]


def _documented(obj: object) -> bool:
    """Classes, functions and other callables are documented; constants and modules are not checked."""
    return inspect.isclass(obj) or inspect.isroutine(obj) or (callable(obj) and not inspect.ismodule(obj))


def _parameters(obj: object) -> list[str]:
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):  # a builtin without a signature
        return []
    return [p for p in sig.parameters if p not in SELF]


def _own_constructor(cls: type) -> bool:
    """Whether the ``__init__`` or ``__new__`` that builds ``cls`` is this library's (not Exception's, Module's)."""
    for k in cls.__mro__:
        if "__init__" in vars(k) or "__new__" in vars(k):
            return k.__module__.split(".")[0] in TOP
    return False


def _docstrings(obj: object) -> tuple[str, list[str]]:
    """The name's own docstring, and every text its Parameters section may be in."""
    if inspect.isclass(obj):
        own = vars(obj).get("__doc__") or ""
        init = vars(obj).get("__init__")
        texts = [own] + ([init.__doc__ or ""] if inspect.isfunction(init) else [])
        return own, texts
    own = getattr(obj, "__doc__", None) or ""
    if not (inspect.isroutine(obj) or inspect.isclass(obj)) and own == (type(obj).__doc__ or ""):
        own = ""  # a callable instance with only its type's docstring
    return own, [own]


def _problems() -> list[str]:
    out = []
    for package in PACKAGES:
        for name, obj in _public(package):
            if not _documented(obj):
                continue
            own, texts = _docstrings(obj)
            if not own.strip():
                out.append(f"{name}: no docstring")
                continue
            takes = _parameters(obj) if not inspect.isclass(obj) or _own_constructor(obj) else []
            if takes and not any(SECTION.search(inspect.cleandoc(t)) for t in texts):
                out.append(f"{name}: takes {takes} but its docstring has no Parameters section")
    return out


def test_every_public_name_has_a_docstring_with_its_parameters():
    problems = _problems()
    assert not problems, f"{len(problems)} public names lack a docstring or its Parameters:\n" + "\n".join(problems)


def test_the_check_catches_a_missing_docstring_and_missing_parameters(monkeypatch):
    mod = importlib.import_module("vsadyn")

    def undocumented(x):
        return x

    def no_parameters(x):
        """Says nothing of ``x``."""
        return x

    class Holder:
        """A class whose constructor's parameters are not described."""

        def __init__(self, value):
            self.value = value

    def no_arguments():
        """Takes nothing, so needs no Parameters section."""

    for fn in (undocumented, no_parameters, Holder, no_arguments):
        fn.__module__ = "vsadyn.fake"
        monkeypatch.setattr(mod, fn.__name__, fn, raising=False)
    monkeypatch.setattr(mod, "__all__", [*mod.__all__, "undocumented", "no_parameters", "Holder", "no_arguments"])
    problems = _problems()
    assert "vsadyn.undocumented: no docstring" in problems
    assert any(p.startswith("vsadyn.no_parameters: takes ['x']") for p in problems)
    assert any(p.startswith("vsadyn.Holder: takes ['value']") for p in problems)
    assert not any(p.startswith("vsadyn.no_arguments") for p in problems)


def test_the_api_reference_lists_every_package():
    tree = ast.parse((ROOT / "docs" / "conf.py").read_text())
    listed = next(ast.literal_eval(node.value) for node in ast.walk(tree) if isinstance(node, ast.Assign)
                  and any(isinstance(t, ast.Name) and t.id == "PACKAGES" for t in node.targets))
    assert sorted(listed) == sorted(PACKAGES)
    # every package of the library that declares __all__ in its __init__ is in the list
    declared = {".".join(p.parent.relative_to(ROOT).parts) for top in TOP for p in (ROOT / top).rglob("__init__.py")
                if "__all__" in p.read_text()}
    assert declared <= set(PACKAGES), sorted(declared - set(PACKAGES))


@pytest.mark.parametrize("package", PACKAGES)
def test_docstrings_parse_as_numpydoc(package):
    docscrape = pytest.importorskip("numpydoc.docscrape")
    bad = []
    for name, obj in _public(package):
        if not _documented(obj):
            continue
        for text in _docstrings(obj)[1]:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                try:
                    docscrape.NumpyDocString(inspect.cleandoc(text))
                except Exception as exc:  # noqa: BLE001 - numpydoc raises ValueError or warns
                    bad.append(f"{name}: {type(exc).__name__}: {exc}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("package", PACKAGES)
def test_docstring_examples_run(package):
    """The ``>>>`` examples of every public name's own docstring give the output they show.

    They run in the package's namespace, as doctest runs a module's examples in the module's.
    """
    finder = doctest.DocTestFinder(recurse=False, exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    ran, report = 0, []
    for name, obj in _public(package):
        if not _documented(obj) or not isinstance(getattr(obj, "__doc__", None), str):
            continue
        for test in finder.find(obj, name, globs=dict(vars(importlib.import_module(package)))):
            runner.run(test, out=report.append)
            ran += len(test.examples)
    assert runner.failures == 0, f"{runner.failures} of {ran} examples failed:\n" + "".join(report)
