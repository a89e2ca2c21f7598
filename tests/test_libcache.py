"""The private cache of compiled libraries trusts nothing by name (nmpnn_design/closed_loop/libcache.py, issue 21 item 3).

Every way an entry can be wrong — truncated, another closed loop's library under this name, a symbolic link, a
FIFO, a manifest of another source — is ignored with one warning and the library is compiled anew (or CVODES
runs without a compiler): never a crash, a hang or a wrong run.  A cache folder that is not private (others may
write it, another owner, a link) is not used at all: the process takes a fresh private folder of its own.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from helpers import PLANT
from test_simulate import X0, linear_controller, linear_plant

from nmpnn_design.closed_loop import libcache, stepper
from nmpnn_design.closed_loop.options import SimulationOptions
from nmpnn_design.closed_loop.simulate import Simulator

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty cache folder for this test, nothing loaded and nothing said yet in this process."""
    root = tmp_path / "cache"
    monkeypatch.setenv("NMPNN_DESIGN_CACHE", str(root))
    monkeypatch.setattr(stepper, "_LOADED", {})
    monkeypatch.setattr(libcache, "_SAID", set())
    monkeypatch.setattr(libcache, "_PRIVATE", {})
    return root / f"casadi-{ca.__version__}"


def build(plant=None, **options):
    return Simulator(plant or linear_plant(), linear_controller(), SimulationOptions(**options))


def fresh_build(monkeypatch, plant=None):
    """A Simulator built as a new process would: nothing loaded, nothing said; (simulator, warnings)."""
    monkeypatch.setattr(stepper, "_LOADED", {})
    monkeypatch.setattr(libcache, "_SAID", set())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sim = build(plant)
    return sim, [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]


def other_plant():
    """The linear test plant with another b: another C source, another library."""
    return linear_plant(a0=PLANT["a0"] - 0.5)


def entry(sim) -> tuple:
    path = sim.stepper.entry
    return path, path.with_suffix(".json")


@pytest.fixture
def reference():
    return build(integrator="cvodes", rtol=1e-10, atol=1e-12).run(X0, "L", 1.0).x


def test_a_fresh_entry_has_a_manifest_and_is_loaded_without_compiling(cache, monkeypatch, reference):
    first = build()
    library, manifest = entry(first)
    meta = json.loads(manifest.read_text())
    assert first.stepper.compiled and library.parent == cache
    assert first.stepper.path.parent == libcache._PRIVATE["dir"]      # what runs is a private copy
    assert meta["library_sha256"] == libcache.sha256(library.read_bytes()) and meta["size"] == library.stat().st_size
    assert meta["source_sha256"] == first.stepper.source_sha256 and meta["key"] == first.stepper.key
    for folder in (cache, cache.parent):
        assert oct(os.stat(folder).st_mode & 0o777) == "0o700"
    assert oct(library.stat().st_mode & 0o777) == "0o600"
    second, said = fresh_build(monkeypatch)
    assert not second.stepper.compiled and not said
    assert np.max(np.abs(second.run(X0, "L", 1.0).x - reference)) < 1e-6


def test_a_library_truncated_in_place_is_ignored_and_compiled_anew(cache, monkeypatch, reference):
    """Truncated in place while this process has it loaded (the SIGBUS of issue 21): what runs is a private copy,
    so the process lives on, and the next build ignores the entry."""
    first = build()
    library, _ = entry(first)
    library.write_bytes(library.read_bytes()[:4096])
    assert first.run(X0, "L", 1.0).status == "ok"
    sim, said = fresh_build(monkeypatch)
    assert sim.stepper.compiled and any("does not have the manifest's SHA-256" in m for m in said)
    assert np.max(np.abs(sim.run(X0, "L", 1.0).x - reference)) < 1e-6
    _, said_again = fresh_build(monkeypatch)                         # the new entry replaced the bad one
    assert not said_again


def test_a_truncated_library_does_not_kill_a_fresh_process(cache, tmp_path):
    library, _ = entry(build())
    library.write_bytes(library.read_bytes()[:4096])
    code = ("from test_simulate import linear_plant, linear_controller, X0\n"
            "from nmpnn_design.closed_loop.simulate import Simulator\n"
            "sim = Simulator(linear_plant(), linear_controller())\n"
            "print(sim.stepper.compiled, sim.run(X0, 'L', 1.0).status)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO / "tests",
                          env=dict(os.environ, NMPNN_DESIGN_CACHE=str(cache.parent)), timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["True", "ok"] and "ignored the cached library" in proc.stderr


def test_another_closed_loops_library_under_this_name_is_ignored(cache, monkeypatch, reference):
    ours = entry(build())
    theirs = entry(build(other_plant()))
    assert ours[0] != theirs[0]
    shutil.copyfile(theirs[0], ours[0])                              # the library alone
    sim, said = fresh_build(monkeypatch)
    assert sim.stepper.compiled and any("does not have the manifest's SHA-256" in m for m in said)
    for src, dst in zip(theirs, ours):                               # library and manifest together
        shutil.copyfile(src, dst)
    sim, said = fresh_build(monkeypatch)
    assert sim.stepper.compiled and any("of another C source" in m for m in said)
    assert np.max(np.abs(sim.run(X0, "L", 1.0).x - reference)) < 1e-6


def test_a_symbolic_link_is_not_followed(cache, monkeypatch):
    ours, theirs = entry(build()), entry(build(other_plant()))
    for src, dst in zip(ours, theirs):                               # a valid entry elsewhere, linked in
        shutil.copyfile(src, dst.with_name("elsewhere" + dst.suffix))
    ours[0].unlink()
    ours[0].symlink_to(theirs[0].with_name("elsewhere.so"))
    sim, said = fresh_build(monkeypatch)
    assert sim.stepper.compiled and any("a symbolic link" in m for m in said)
    assert not ours[0].is_symlink()                                  # replaced by the new entry


@pytest.mark.timeout(120)
def test_a_fifo_in_the_cache_does_not_hang_the_process(cache, monkeypatch):
    library, manifest = entry(build())
    for path in (manifest, library):
        path.unlink()
        os.mkfifo(path)
        sim, said = fresh_build(monkeypatch)
        assert sim.stepper.compiled and any("not a regular file" in m for m in said)


def test_a_manifest_that_does_not_parse_is_ignored(cache, monkeypatch):
    _, manifest = entry(build())
    manifest.write_text("{not json")
    sim, said = fresh_build(monkeypatch)
    assert sim.stepper.compiled and any("does not parse" in m for m in said)


def test_an_entry_others_may_write_is_ignored(cache, monkeypatch):
    library, _ = entry(build())
    library.chmod(0o666)
    sim, said = fresh_build(monkeypatch)
    assert sim.stepper.compiled and any("writable by others" in m for m in said)


def test_a_cache_folder_others_may_write_is_not_used(cache, monkeypatch):
    """A planted library in a world-writable cache (the old fallback into the shared temporary folder) is never
    loaded: the process compiles into a private folder of its own."""
    library, _ = entry(build())
    cache.chmod(0o777)
    sim, said = fresh_build(monkeypatch)
    own = libcache._PRIVATE["dir"]
    assert sim.stepper.compiled and sim.stepper.entry.parent == own
    assert any("is not used: others may write it" in m for m in said)
    assert oct(os.stat(own).st_mode & 0o777) == "0o700"


def test_a_cache_folder_that_is_a_link_is_not_used(cache, monkeypatch, tmp_path):
    build()
    target = tmp_path / "real"
    cache.rename(target)
    cache.symlink_to(target)
    sim, said = fresh_build(monkeypatch)
    assert sim.stepper.entry.parent == libcache._PRIVATE["dir"] and any("a symbolic link" in m for m in said)


@pytest.mark.skipif(os.geteuid() != 0, reason="giving a file to another user needs root")
def test_an_entry_or_folder_of_another_user_is_not_used(cache, monkeypatch):
    library, manifest = entry(build())
    os.chown(manifest, 65534, 65534)                                 # nobody
    sim, said = fresh_build(monkeypatch)
    assert sim.stepper.compiled and any("owned by another user" in m for m in said)
    os.chown(cache, 65534, 65534)
    sim, said = fresh_build(monkeypatch)
    assert sim.stepper.entry.parent == libcache._PRIVATE["dir"] and any("belongs to another user" in m for m in said)


def test_without_a_compiler_a_bad_entry_means_cvodes(cache, monkeypatch):
    library, _ = entry(build())
    library.write_bytes(b"\x7fELF not really")
    monkeypatch.setattr(stepper, "compiler", lambda: None)
    sim, said = fresh_build(monkeypatch)
    assert sim.stepper is None and sim.integrator == "cvodes"
    assert any("does not have the manifest's SHA-256" in m for m in said)
    assert sim.run(X0, "L", 0.5).status == "ok"


@pytest.mark.slow
def test_verify_of_a_genuine_certificate_is_not_misled_by_a_planted_library(tmp_path):
    """Another closed loop's stepper (library and manifest) under the name of the certificate's stepper: verify,
    in a fresh process with that cache, ignores it and confirms every claim."""
    env = dict(os.environ, NMPNN_DESIGN_CACHE=str(tmp_path / "cache"))
    code = ("import nmpnn_design as nd, shutil\n"
            "from test_simulate import linear_plant, linear_controller\n"
            "from nmpnn_design.closed_loop.simulate import Simulator\n"
            "d = nd.Design('paper_repaired')\n"
            "ours = d.simulator().stepper.entry\n"
            "theirs = Simulator(linear_plant(), linear_controller()).stepper.entry\n"
            "for suffix in ('.so', '.json'):\n"
            "    shutil.copyfile(theirs.with_suffix(suffix), ours.with_suffix(suffix))\n"
            "print(ours)")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, cwd=REPO / "tests", env=env,
                   timeout=600)
    proc = subprocess.run([sys.executable, "-m", "nmpnn_design", "verify", str(REPO / "certificates" /
                                                                                   "paper_repaired.json")],
                          capture_output=True, text=True, cwd=tmp_path, env=env, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "ignored the cached library" in proc.stderr and "of another C source" in proc.stderr
