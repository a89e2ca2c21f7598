"""Every parameter of the public API is documented (issue 22, item 5; python-control keeps the same test): for each
name of ``nd.__all__`` — a function, or a class with its constructor and public methods — every parameter is named
in a numpydoc ``Parameters`` or ``Attributes`` entry of its docstring (a class's own or a base class's, for the
constructor; ``a, b : type`` entries count for both names)."""

from __future__ import annotations

import inspect
import re

import pytest

import nmpnn_design as nd


def documented(doc: str, name: str) -> bool:
    """Is ``name`` an entry of a numpydoc section of ``doc`` (``name : type``, ``a, name : type``, ``a, name``)?"""
    n = re.escape(name)
    return re.search(rf"^\s*(\w+\s*,\s*)*{n}(\s*,\s*\w+)*\s*(:|$)", doc or "", re.M) is not None


def _targets():
    for name in nd.__all__:
        obj = getattr(nd, name)
        if inspect.isfunction(obj):
            yield name, obj, obj.__doc__
        elif inspect.isclass(obj):
            init = obj.__dict__.get("__init__")
            if init is not None and inspect.isfunction(init):
                yield name, init, "".join(c.__doc__ or "" for c in obj.__mro__ if c is not object) + (init.__doc__ or "")
            for attr, member in vars(obj).items():
                if not attr.startswith("_") and inspect.isfunction(member):
                    yield f"{name}.{attr}", member, member.__doc__


def undocumented() -> list:
    missing = []
    for label, function, doc in _targets():
        for p in inspect.signature(function).parameters.values():
            if p.name in ("self", "cls") or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                continue
            if not documented(doc, p.name):
                missing.append(f"{label}({p.name})")
    return missing


def test_every_public_parameter_is_documented():
    assert undocumented() == []


@pytest.mark.parametrize("doc, name, expected", [
    ("Parameters\n----------\nx : int\n    The x.\n", "x", True),
    ("Parameters\n----------\nrtol, atol : float\n", "atol", True),
    ("Parameters\n----------\nmode, options\n    As for simulator.\n", "options", True),
    ("Parameters\n----------\nx : int\n    Uses the y of the plant.\n", "y", False),
    ("One line mentioning ``t_final`` in passing.", "t_final", False),
])
def test_the_reader_of_docstrings_finds_entries_and_only_entries(doc, name, expected):
    assert documented(doc, name) is expected
