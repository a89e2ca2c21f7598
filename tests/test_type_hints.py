"""Type hints on the public API (issue 22 item 5): every parameter and return of every public function and method
(the names of ``nd.__all__``) is annotated, and every annotation resolves to real types — with the names a module
imports for type checking only (its ``if TYPE_CHECKING:`` block) — so that a hint cannot name a type that does not
exist."""

import ast
import inspect
import sys
import typing

import pytest

import nmpnn_design as nd


def public_functions():
    for name in nd.__all__:
        obj = getattr(nd, name)
        if inspect.isfunction(obj):
            yield name, obj
        elif inspect.isclass(obj) and obj.__module__.startswith("nmpnn_design"):
            for attr, f in vars(obj).items():
                if inspect.isfunction(f) and (not attr.startswith("_") or attr == "__init__"):
                    yield f"{name}.{attr}", f


FUNCTIONS = dict(public_functions())


def type_checking_namespace(function) -> dict:
    """The globals of the function's module with the names of its ``if TYPE_CHECKING:`` imports bound."""
    module = sys.modules[function.__module__]
    namespace = dict(vars(module))
    tree = ast.parse(inspect.getsource(module))
    for node in tree.body:
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            exec(compile(ast.Module(body=node.body, type_ignores=[]), module.__file__, "exec"), namespace)
    return namespace


def test_the_public_api_is_not_empty():
    assert len(FUNCTIONS) > 60 and "Design.simulate" in FUNCTIONS and "spr_test" in FUNCTIONS


@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_every_parameter_and_return_is_annotated_with_a_type_that_exists(name):
    function = FUNCTIONS[name]
    signature = inspect.signature(function)
    missing = [p.name for p in signature.parameters.values()
               if p.name not in ("self", "cls") and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
               and p.annotation is inspect.Parameter.empty]
    if signature.return_annotation is inspect.Signature.empty and not name.endswith("__init__"):
        missing.append("return")
    assert not missing, f"{name}: not annotated: {missing}"
    hints = typing.get_type_hints(function, globalns=type_checking_namespace(function))
    assert set(hints) >= {p for p in signature.parameters if p not in ("self", "cls")} - {
        p.name for p in signature.parameters.values() if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}
