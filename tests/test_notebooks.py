"""Every design notebook runs, and the certificates committed in certificates/ match what the notebooks produce
now (that they re-verify, here and without a compiler, is tests/test_portability.py)."""

import re

import nbformat
import numpy as np
import pytest
from helpers import NOTEBOOKS, ROOT, NotebookRun

from nmpnn_design.claims.certificate import decode, load_certificate

CERTIFICATES = sorted((ROOT / "certificates").glob("*.json"))


def test_there_are_notebooks_and_certificates():
    assert {p.name for p in NOTEBOOKS} >= {"paper_example.ipynb", "spr_design.ipynb"}
    assert {p.name for p in CERTIFICATES} >= {"paper.json", "paper_repaired.json"}


@pytest.fixture(scope="module")
def executed():
    """Every notebook run once, headless, its certificates written into a temporary directory: (that directory,
    {notebook path: executed notebook}) (:class:`helpers.NotebookRun`, started when the suite is collected)."""
    return NotebookRun.result()


@pytest.fixture(scope="module")
def produced(executed):
    return executed[0]


#: A verdict row of a claims table ("Assumption 2: sign of db/du   holds   proved ...") or a printed agreement figure
#: ("max |C − toolbox| = 0"): the lines of a committed notebook's outputs that must still read the same.
KEY_LINE = re.compile(r"^(?P<key>\S.{2,60}?)\s{2,}(?P<verdict>holds|FAILS|fails|undecided)\s|max \|.*\| = \S+")


def key_lines(book) -> list:
    lines = []
    for cell in book.cells:
        for output in cell.get("outputs", []) if cell.cell_type == "code" else ():
            text = output.get("text") or output.get("data", {}).get("text/plain", "")
            for line in str(text).splitlines():
                match = KEY_LINE.search(line)
                if match:
                    lines.append(match.group(0).strip())
    return lines


@pytest.mark.slow
@pytest.mark.parametrize("path", [p for p in NOTEBOOKS if key_lines(nbformat.read(p, as_version=4))],
                         ids=lambda p: p.name)
def test_committed_notebook_outputs_are_current(path, executed):
    """A notebook committed with its outputs (figures inline, readable on a repository page) shows what it
    produces now: the same verdict rows and agreement figures."""
    committed = key_lines(nbformat.read(path, as_version=4))
    assert committed == key_lines(executed[1][path])


def test_notebooks_leave_the_backend_to_the_environment():
    """No ``matplotlib.use(...)`` inside a notebook: the tests run them headless through MPLBACKEND."""
    for path in NOTEBOOKS:
        sources = "\n".join(c.source for c in nbformat.read(path, as_version=4).cells if c.cell_type == "code")
        assert "matplotlib.use(" not in sources, path.name


def same_numbers(a, b):
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same_numbers(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(same_numbers(x, y) for x, y in zip(a, b))
    if isinstance(a, (int, float, complex, np.ndarray)) and not isinstance(a, bool):
        return np.allclose(a, b, rtol=1e-6, atol=1e-12, equal_nan=True)
    return a == b


@pytest.mark.slow
@pytest.mark.parametrize("path", CERTIFICATES, ids=lambda p: p.name)
def test_committed_certificate_matches_what_the_notebooks_produce_now(path, produced):
    fresh_path = produced / path.name
    assert fresh_path.exists(), f"no notebook writes {path.name}"
    committed, fresh = load_certificate(path), load_certificate(fresh_path)
    assert committed["spec"] == fresh["spec"] and committed["plant_hash"] == fresh["plant_hash"]
    old = {c["key"]: c for c in committed["claims"]}
    new = {c["key"]: c for c in fresh["claims"]}
    assert old.keys() == new.keys()
    for key in old:
        assert old[key]["holds"] == new[key]["holds"], key
        assert old[key]["proofs"] == new[key]["proofs"], key
        assert old[key]["method"] == new[key]["method"], key
        if old[key]["method"] in ("numeric", "sampled"):
            continue          # recomputed in floating point: agreement within the stored tolerances is verify's check
        assert same_numbers(decode(old[key]["numbers"]), decode(new[key]["numbers"])), key   # (test_portability)
        assert same_numbers(decode(old[key]["witness"]), decode(new[key]["witness"])), key
