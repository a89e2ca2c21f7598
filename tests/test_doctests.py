"""The examples in the package's docstrings run and say what they show (issue 22, item 5): every module's ``>>>``
examples are executed by doctest (those marked ``+SKIP`` excepted)."""

import doctest
import importlib
import pkgutil

import pytest

import nmpnn_design as nd

MODULES = sorted(info.name for info in pkgutil.walk_packages(nd.__path__, "nmpnn_design.")
                 if info.name != "nmpnn_design.__main__") + ["nmpnn_design"]


def _examples(name: str) -> int:
    return sum(len(test.examples) for test in doctest.DocTestFinder().find(importlib.import_module(name)))


WITH_EXAMPLES = [name for name in MODULES if _examples(name)]


def test_the_package_has_examples():
    assert {"nmpnn_design", "nmpnn_design.design", "nmpnn_design.core.memo"} <= set(WITH_EXAMPLES)


@pytest.mark.slow
@pytest.mark.parametrize("name", WITH_EXAMPLES)
def test_docstring_examples_run(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
                             verbose=False, report=True)
    assert result.failed == 0 and result.attempted > 0, result
