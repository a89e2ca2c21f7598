"""The house keeps its layering (issue 22, item 2): read every import of the package — at module level and inside
functions, relative and absolute, and ``importlib.import_module`` of a literal or an f-string with a literal
prefix — and require (1) that a part of the package imports only parts below it (docs/architecture.md draws
them, and an import for type checking only must go down too) and (2) that no module imports itself back through
others at run time (no cycle, lazy imports included; an ``if TYPE_CHECKING:`` import runs at no time)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "nmpnn_design"

#: The parts of the package, lowest first: a part may import the parts of lower rank (and itself).  The session
#: modules sit on top of the parts, the command line above them, the face ``nmpnn_design`` (lazy names) on top.
RANKS = {"core": 0, "proofs": 1, "model": 2, "section3": 3, "error_dynamics": 3, "controller": 4,
         "closed_loop": 5, "claims": 6, "design": 7, "pipeline": 8, "tuning": 8, "cli": 9, "__main__": 10, "": 11}


def _modules() -> dict:
    """``{dotted name: path}`` of every module of the package (a package by its ``__init__``)."""
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _package_of(name: str) -> str:
    return name if MODULES[name].name == "__init__.py" else name.rsplit(".", 1)[0]


def _targets(importer: str, dotted: str) -> set:
    """The modules of the package an import of ``dotted`` loads (a prefix ending in "." loads every module
    below it)."""
    if dotted.endswith("."):
        return {m for m in MODULES if m.startswith(dotted)}
    return {dotted} if dotted in MODULES else set()


def _type_checking_only(tree) -> set:
    """The ids of the nodes inside ``if TYPE_CHECKING:`` blocks."""
    return {id(inner) for node in ast.walk(tree)
            if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING"
            for statement in node.body for inner in ast.walk(statement)}


def imports(name: str, type_checking: bool = True) -> set:
    """Every module of the package that module ``name`` imports, anywhere in its body (without the imports for type
    checking only when ``type_checking`` is False)."""
    tree = ast.parse(MODULES[name].read_text(encoding="utf-8"))
    package = _package_of(name)
    skipped = set() if type_checking else _type_checking_only(tree)
    found = set()
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            for alias in node.names:
                child = f"{module}.{alias.name}"
                found |= _targets(name, child) or _targets(name, module)
        elif isinstance(node, ast.Import):
            for alias in node.names:
                found |= _targets(name, alias.name)
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module":
            first = node.args[0] if node.args else None
            text = (first.value if isinstance(first, ast.Constant) else
                    first.values[0].value + "." * (not first.values[0].value.endswith("."))
                    if isinstance(first, ast.JoinedStr) and first.values and isinstance(first.values[0], ast.Constant)
                    else None)
            if text is None:
                raise AssertionError(f"{name}: import_module of something this test cannot read: {ast.unparse(node)}")
            if text.startswith("."):
                text = package + text if text != "." else package + "."
            found |= _targets(name, text)
    found.discard(name)
    return {m for m in found if m.startswith("nmpnn_design")}


GRAPH = {name: imports(name) for name in MODULES}
#: The imports that run (the cycles' graph).
RUN_TIME = {name: imports(name, type_checking=False) for name in MODULES}


def part(name: str) -> str:
    rest = name.split(".")[1:]
    return rest[0] if rest else ""


def test_every_part_is_ranked():
    assert {part(m) for m in MODULES} <= set(RANKS), {part(m) for m in MODULES} - set(RANKS)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_a_part_imports_only_the_parts_below_it(name):
    upward = sorted(t for t in GRAPH[name] if part(t) != part(name) and RANKS[part(t)] >= RANKS[part(name)])
    assert not upward, f"{name} ({part(name) or 'the face'}) imports {upward}, which is not below it"


def test_no_import_cycle():
    """Tarjan's strongly connected components of the run-time import graph: each must be a single module."""
    index, low, stack, on_stack, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(RUN_TIME[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(RUN_TIME):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_the_reader_sees_lazy_and_importlib_imports():
    """The graph is not vacuous: a function-level import and an import_module of an f-string are both read."""
    assert "nmpnn_design.cli.commands.verify" in GRAPH["nmpnn_design.cli"]
    assert "nmpnn_design.closed_loop.options" in GRAPH["nmpnn_design.closed_loop.local_stability"]


def test_imports_for_type_checking_only_are_read_and_kept_apart():
    """validity's hints name spec's types, and spec imports validity: no cycle at run time, still a downward
    import (both in model)."""
    assert "nmpnn_design.model.spec" in GRAPH["nmpnn_design.model.validity"]
    assert "nmpnn_design.model.spec" not in RUN_TIME["nmpnn_design.model.validity"]
    assert "nmpnn_design.model.validity" in RUN_TIME["nmpnn_design.model.spec"]
