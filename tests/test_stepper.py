"""The compiled closed-loop stepper (nmpnn_design/closed_loop/stepper.py): tableaux, accuracy against CVODES, the disk
cache, pickling to workers, the no-compiler path, batched runs."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import warnings
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from test_simulate import X0, linear_controller, linear_plant

import nmpnn_design as nd
from nmpnn_design.closed_loop import stepper
from nmpnn_design.closed_loop.basins import classify, grid_initial_conditions
from nmpnn_design.closed_loop.options import SimulationOptions
from nmpnn_design.closed_loop.simulate import PAIRS, Simulator
from nmpnn_design.core.errors import InputError
from nmpnn_design.model.spec import LAWS

REPO = Path(__file__).resolve().parents[1]

# rooted-tree order conditions up to order 4 (Hairer, Nørsett & Wanner I, Table II.2.2)
CONDITIONS = {1: [(lambda b, c, A: sum(b), Fraction(1))],
              2: [(lambda b, c, A: b @ c, Fraction(1, 2))],
              3: [(lambda b, c, A: b @ c ** 2, Fraction(1, 3)), (lambda b, c, A: b @ (A @ c), Fraction(1, 6))],
              4: [(lambda b, c, A: b @ c ** 3, Fraction(1, 4)), (lambda b, c, A: (b * c) @ (A @ c), Fraction(1, 8)),
                  (lambda b, c, A: b @ (A @ c ** 2), Fraction(1, 12)),
                  (lambda b, c, A: b @ (A @ (A @ c)), Fraction(1, 24))]}
ORDERS = {"dopri5": (5, 4), "rk43": (4, 3), "bs32": (3, 2)}


def tableau(pair):
    c, rows, b, e, q = PAIRS[pair]
    s = len(c)
    A = np.array([[Fraction(rows[i][j]).limit_denominator(10 ** 6) if j < len(rows[i]) else Fraction(0)
                   for j in range(s)] for i in range(s)], dtype=object)
    frac = lambda v: np.array([Fraction(x).limit_denominator(10 ** 6) for x in v], dtype=object)  # noqa: E731
    return frac(c), A, frac(b), frac(b) - frac(e), q


@pytest.mark.parametrize("pair", sorted(PAIRS))
def test_pairs_satisfy_their_order_conditions(pair):
    """b of order p and the embedded b̂ = b − e of order q (up to 4), c = A·1, first same as last; the
    next order fails for b̂ (the estimate really is of order q)."""
    c, A, b, bhat, q = tableau(pair)
    p, q_expected = ORDERS[pair]
    assert q == q_expected
    assert all(sum(A[i]) == c[i] for i in range(len(c)))
    assert list(A[-1][:-1]) == list(b[:-1]) and b[-1] == 0
    for order in range(1, min(p, 4) + 1):
        for cond, value in CONDITIONS[order]:
            assert cond(b, c, A) == value, (pair, "b", order)
    for order in range(1, q + 1):
        for cond, value in CONDITIONS[order]:
            assert cond(bhat, c, A) == value, (pair, "b̂", order)
    if q + 1 <= 4:
        assert any(cond(bhat, c, A) != value for cond, value in CONDITIONS[q + 1])


@pytest.mark.parametrize("pair", sorted(PAIRS))
def test_every_pair_matches_the_closed_form_loop(pair):
    """A linear loop: each pair at rtol 1e-10 agrees with CVODES at rtol 1e-12 (itself checked against the
    matrix exponential in test_simulate) to 1e-8, and tightening the tolerance tightens the agreement."""
    plant, Td = linear_plant(), 0.25  # long intervals: the steps are set by the tolerance, not by Td
    ref = Simulator(plant, linear_controller(Td=Td), SimulationOptions(
        rtol=1e-12, atol=1e-14, integrator="cvodes", max_num_steps=100000)).run(X0, "L+ad-R", 3.0)
    errors = []
    for rtol in (1e-4, 1e-10):
        res = Simulator(plant, linear_controller(Td=Td), SimulationOptions(rtol=rtol, atol=rtol * 1e-2,
                                                                           integrator=pair)).run(X0, "L+ad-R", 3.0)
        assert res.integrator == pair and res.status == "ok" and not res.integrator_stats["fallbacks"]
        errors.append(np.max(np.abs(res.x - ref.x)) / np.max(np.abs(ref.x)))
    assert errors[1] < 1e-8 and errors[1] < errors[0] / 10


def test_run_many_equals_run_bit_for_bit_and_threads_do_not_matter():
    plant = linear_plant()
    x0s = np.array([[0.2, -0.1, 0.1], [0.0, 0.0, 0.0], [-0.5, 0.3, 0.2], [1.0, 0.0, -0.4]])
    one = Simulator(plant, linear_controller(), SimulationOptions(threads=1))
    two = Simulator(plant, linear_controller(), SimulationOptions(threads=2))
    singles = [one.run(x0, "L+ad", 2.0) for x0 in x0s]
    for batch in (one.run_many(x0s, "L+ad", 2.0), two.run_many(x0s, "L+ad", 2.0)):
        for a, b in zip(singles, batch):
            assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u) and a.status == b.status
            assert all(np.array_equal(a.signals[k], b.signals[k]) for k in a.signals)
    lean = one.run_many(x0s, "L+ad", 2.0, signals=False)
    assert all(np.array_equal(a.x, b.x) and b.signals == {} for a, b in zip(singles, lean))
    with pytest.raises(InputError, match="initial_states"):
        one.run_many(x0s[:, :2], "L", 1.0)


def test_integrator_choices_and_modes():
    plant = linear_plant()
    with pytest.raises(InputError, match="integrator"):
        SimulationOptions(integrator="euler")
    with pytest.raises(InputError, match="implicit"):
        Simulator(plant, linear_controller("implicit"), SimulationOptions(integrator="dopri5"))
    assert Simulator(plant, linear_controller("implicit")).integrator == "idas"
    auto = Simulator(plant, linear_controller())
    assert auto.integrator == "dopri5" and (auto.rtol, auto.atol) == (1e-8, 1e-10)
    cv = Simulator(plant, linear_controller(), SimulationOptions(integrator="cvodes"))
    assert (cv.rtol, cv.atol) == (1e-6, 1e-8) and cv.stepper is None
    idas = Simulator(plant, linear_controller(), SimulationOptions(integrator="idas", rtol=1e-10, atol=1e-12))
    a = idas.run(X0, "L", 1.0)
    b = Simulator(plant, linear_controller(), SimulationOptions(integrator="cvodes", rtol=1e-10,
                                                                atol=1e-12)).run(X0, "L", 1.0)
    assert a.integrator == "idas" and np.max(np.abs(a.x - b.x)) < 1e-7


def _run_in_fresh_process(code: str, cache: Path, **env) -> str:
    environment = dict(os.environ, NMPNN_DESIGN_CACHE=str(cache), PYTHONPATH=f"{REPO}:{REPO / 'tests'}",
                       **env)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=environment,
                          cwd=REPO, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip().splitlines()[-1]


BUILD = ("from test_simulate import linear_plant, linear_controller, X0\n"
         "from nmpnn_design.closed_loop.simulate import Simulator\n"
         "sim = Simulator(linear_plant(), linear_controller())\n"
         "res = sim.run(X0, 'L', 1.0)\n"
         "print(sim.stepper.compiled, repr(float(res.x[-1, 0])))")


def test_one_compile_per_closed_loop_shared_by_processes(tmp_path):
    """The first process compiles into the cache directory, the second loads the library: same key,
    same numbers, nothing compiled."""
    first = _run_in_fresh_process(BUILD, tmp_path)
    second = _run_in_fresh_process(BUILD, tmp_path)
    assert first.split()[0] == "True" and second.split()[0] == "False"
    assert first.split()[1] == second.split()[1]
    libraries = list((tmp_path / f"casadi-{__import__('casadi').__version__}").glob("stepper_*.so"))
    assert len(libraries) == 1


def test_a_pickled_simulator_carries_its_library_to_a_machine_without_compiler(tmp_path):
    sim = Simulator(linear_plant(), linear_controller())
    expected = sim.run(X0, "L", 1.0)
    blob = tmp_path / "sim.pkl"
    blob.write_bytes(pickle.dumps(sim))
    code = ("import pickle, sys\n"
            f"sim = pickle.loads(open({str(blob)!r}, 'rb').read())\n"
            "from test_simulate import X0\n"
            "res = sim.run(X0, 'L', 1.0)\n"
            "print(sim.integrator, sim.stepper.compiled, repr(float(res.x[-1, 0])))")
    out = _run_in_fresh_process(code, tmp_path / "elsewhere", CC="/nonexistent/cc", PATH="/nonexistent")
    assert out.split() == ["dopri5", "False", repr(float(expected.x[-1, 0]))]


def test_without_a_compiler_cvodes_runs_and_says_so_once(tmp_path, monkeypatch):
    monkeypatch.setenv("NMPNN_DESIGN_CACHE", str(tmp_path))
    monkeypatch.setattr(stepper, "compiler", lambda: None)
    monkeypatch.setattr(stepper, "_LOADED", {})
    from nmpnn_design.closed_loop import simulate

    monkeypatch.setattr(simulate, "_SAID", set())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sims = [Simulator(linear_plant(), linear_controller()) for _ in range(2)]
    said = [w for w in caught if "no C compiler" in str(w.message)]
    assert len(said) == 1 and all(s.integrator == "cvodes" and s.stepper is None for s in sims)
    res = sims[0].run(X0, "L", 0.5)
    assert res.integrator == "cvodes" and res.status == "ok"
    assert (sims[0].rtol, sims[0].atol) == (1e-8, 1e-10)  # the tolerances asked for are kept


@pytest.fixture(scope="module")
def paper_design():
    return nd.Design("paper")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper", "paper_repaired"])
def test_nominal_runs_agree_with_tight_cvodes(name):
    """Each law from the spec's x0 over 20 s: |Δy| ≤ 1e-4·max(1, |y|) against CVODES at rtol 1e-10 (issue 13
    item 4; relative beyond |y| = 1, where the printed design's runs escape towards the bound)."""
    design = nd.Design(name)
    sim = design.simulator()
    ref = design.simulator(options=SimulationOptions(rtol=1e-10, atol=1e-12, integrator="cvodes",
                                                     max_num_steps=100000))
    x0 = design.spec.simulation.x0
    for law in LAWS:
        a, b = sim.run(x0, law, 20.0), ref.run(x0, law, 20.0)
        assert a.integrator == "dopri5" and a.status == b.status and len(a.y) == len(b.y)
        assert np.all(np.abs(a.y - b.y) <= 1e-4 * np.maximum(1.0, np.abs(b.y))), (name, law)


@pytest.mark.slow
def test_basin_outcomes_agree_with_tight_cvodes_on_a_coarse_grid(paper_design):
    """The paper's basin box on a 4 x 4 grid, every law: the outcome class of each run equals that of
    CVODES at rtol 1e-10 (the full 20 x 20 grid is in benchmarks/bench_stepper.py)."""
    sim = paper_design.simulator()
    ref = paper_design.simulator(options=SimulationOptions(rtol=1e-10, atol=1e-12, integrator="cvodes",
                                                           max_num_steps=100000))
    ranges = {"z1": paper_design.spec.sets.z.range_of("z1"), "eta": paper_design.spec.sets.eta.range_of("eta")}
    ics = grid_initial_conditions(paper_design.plant.state_names, ranges, 4)
    for law in LAWS:
        ours = [classify(r) for r in sim.run_many(ics, law, 20.0, signals=False)]
        theirs = [classify(ref.run(x0, law, 20.0)) for x0 in ics]
        assert ours == theirs, law


def test_an_unwritable_cache_directory_falls_back_to_a_private_folder_of_the_process(tmp_path, monkeypatch):
    """A cache under a file (as a read-only HOME on a cluster node): the library goes to a fresh private folder
    of this process (mode 0700, never a shared temporary folder), said once, and the run is the same."""
    from nmpnn_design.closed_loop import libcache

    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("NMPNN_DESIGN_CACHE", str(blocker / "cache"))
    monkeypatch.setattr(stepper, "_LOADED", {})
    monkeypatch.setattr(libcache, "_SAID", set())
    monkeypatch.setattr(libcache, "_PRIVATE", {})
    with pytest.warns(RuntimeWarning, match="is not used: it cannot be read"):
        sim = Simulator(linear_plant(), linear_controller())
    own = libcache._PRIVATE["dir"]
    assert sim.integrator == "dopri5" and sim.stepper.entry.parent == own and sim.stepper.path.parent == own
    assert oct(os.stat(own).st_mode & 0o777) == "0o700" and own.name.startswith("nmpnn-design-cache-")
    reference = Simulator(linear_plant(), linear_controller(), SimulationOptions(integrator="cvodes", rtol=1e-10,
                                                                                 atol=1e-12))
    assert np.max(np.abs(sim.run(X0, "L", 1.0).x - reference.run(X0, "L", 1.0).x)) < 1e-6


def test_a_nan_in_the_state_is_out_of_bound_in_any_position():
    """The chunk's bound check keeps a NaN whatever finite components follow it (status 1, not integrated)."""
    sim = Simulator(linear_plant(), linear_controller())
    cl = sim.closed_loop
    x0 = np.array([X0.get(name, 0.0) for name in cl.state_names]) if isinstance(X0, dict) else np.asarray(X0)
    for position in range(3):
        S = np.concatenate([x0, cl.initial_controller_state(x0[0]), cl.initial_taps(x0[0])])
        S[position] = np.nan
        info = np.array(sim.stepper.function(S, 0.0, cl.laws["L"], [1e-8, 1e-10, 1e4, 5000, 2])[3]).ravel()
        assert info[1] == 1 and info[0] == 0, position
