"""The code's habits are checked, not hoped for (issue 22, item 5): ruff, configured in pyproject.toml (pyflakes,
pycodestyle errors and warnings, import order), passes on the package, the tests, the benchmarks and the docs'
scripts.  ruff is in the test extras, so the README's test command (what .ci/run runs) runs it."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_passes():
    proc = subprocess.run([sys.executable, "-m", "ruff", "check", "nmpnn_design", "tests", "benchmarks", "docs"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
