"""The code's habits are checked, not hoped for (issue 22, items 3 and 5): no function over 80 lines of code, ruff, configured in pyproject.toml (pyflakes,
pycodestyle errors and warnings, import order), passes on the package, the tests, the benchmarks and the docs'
scripts.  ruff is in the test extras, so the README's test command (what .ci/run runs) runs it."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_passes():
    proc = subprocess.run([sys.executable, "-m", "ruff", "check", "nmpnn_design", "tests", "benchmarks", "docs"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]


#: Most lines of code (no docstring, comments or blank lines) of one function (issue 22, item 3).
MAX_FUNCTION_LINES = 80


def code_lines(node, lines) -> int:
    """Lines of code of a function: its body without the docstring, blank lines and comment lines."""
    body = node.body
    start = body[0].lineno
    if isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
        start = body[0].end_lineno + 1
    return sum(1 for line in lines[start - 1:node.end_lineno] if line.strip() and not line.strip().startswith("#"))


def test_no_function_is_longer_than_the_limit_unless_its_docstring_says_why():
    """A long function is split into named steps; one that is not says why in its docstring ("long because")."""
    long = []
    for path in sorted((ROOT / "nmpnn_design").rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        lines = text.splitlines()
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = code_lines(node, lines)
                if n > MAX_FUNCTION_LINES and "long because" not in (ast.get_docstring(node) or ""):
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({n} lines)")
    assert not long, long


def test_the_length_count_sees_code_and_skips_docstrings_and_comments():
    source = 'def f():\n    """Doc.\n\n    More."""\n    # a comment\n    x = 1\n\n    return x\n'
    assert code_lines(ast.parse(source).body[0], source.splitlines()) == 2
