"""Basins of attraction (nmpnn_design.closed_loop.basins): classification, executors, picture.

A linear plant with a linear stand-in controller (see tests/helpers.py) has a
closed loop whose stability is known in closed form (eigenvalues of the sampled
loop), so the expected outcome of every initial condition is known: all converge
for the stable gains, all diverge (except the origin) for the unstable ones.
"""

from __future__ import annotations

import gc
import os
import shutil
import tempfile
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest
from helpers import LAW_VECTORS, PLANT, LinearGains, linear_controller, linear_plant
from scipy.linalg import expm

from nmpnn_design.closed_loop.basins import (
    BasinCriteria,
    classify,
    grid_initial_conditions,
    random_initial_conditions,
    sweep,
)
from nmpnn_design.closed_loop.options import SimulationOptions
from nmpnn_design.closed_loop.plots import plot_basins
from nmpnn_design.closed_loop.simulate import Simulator
from nmpnn_design.core.errors import InputError

NAMES = ("z1", "z2", "eta")
RANGES = {"z1": (-0.5, 0.5), "eta": (-0.3, 0.3)}


def sampled_spectral_radius(gains: LinearGains, law: str, Td=0.01) -> float:
    """Spectral radius of the one-sample map of the linear loop (state + taps), by hand."""
    a_ad, a_R = LAW_VECTORS[law]
    p = PLANT
    A0 = np.array([[0, 1, 0, 0], [p["a0"], p["a1"], p["c"], 0], [p["g"], 0, p["F"], 0],
                   [1, 0, 0, -gains.lam]])
    Bu = np.array([0, 1, 0, 0.0])
    Cx = np.array([-gains.k_y - a_R * gains.rho, 0, -gains.k_eta, -gains.k_q])
    Ct = a_ad * np.array(gains.c[:3]) + a_ad * gains.kappa * np.eye(3)[2]
    M = np.zeros((7, 7))
    M[:4, :4], M[:4, 4:] = A0 + np.outer(Bu, Cx), np.outer(Bu, Ct)
    E = expm(M * Td)
    Phi, Gam = E[:4, :4], E[:4, 4:]
    # taps_{k+1} = [z1_k, y tap 1, u(t_{k+1}^-)] with u(t_{k+1}^-) = Cx X_{k+1} + Ct T_k
    big = np.zeros((7, 7))
    big[:4, :4], big[:4, 4:] = Phi, Gam
    big[4, 0] = 1.0
    big[5, 4] = 1.0
    big[6, :4] = Cx @ Phi
    big[6, 4:] = Cx @ Gam + Ct
    return float(np.max(np.abs(np.linalg.eigvals(big))))


@pytest.fixture(scope="module")
def stable_sim():
    return Simulator(linear_plant(), linear_controller())


@pytest.fixture(scope="module")
def unstable_sim():
    weak = LinearGains(k_y=0.0, k_q=0.0, k_eta=0.0)
    return Simulator(linear_plant(), linear_controller(gains=weak), SimulationOptions(bound=1e3))


def test_reference_radii():
    """The classification below is checked against these hand computations."""
    for law in ("L", "L+ad", "L+ad-R"):
        assert sampled_spectral_radius(LinearGains(), law) < 1
        assert sampled_spectral_radius(LinearGains(k_y=0.0, k_q=0.0, k_eta=0.0), law) > 1


def test_grid_and_random_initial_conditions():
    ics = grid_initial_conditions(NAMES, RANGES, 3, base={"z2": 0.1})
    assert ics.shape == (9, 3)
    assert np.allclose(ics[:, 1], 0.1)
    assert sorted(set(ics[:, 0])) == [-0.5, 0.0, 0.5] and sorted(set(ics[:, 2])) == [-0.3, 0.0, 0.3]
    rnd = random_initial_conditions(NAMES, RANGES, 50, seed=3)
    assert rnd.shape == (50, 3) and np.all(np.abs(rnd[:, 0]) <= 0.5) and np.all(rnd[:, 1] == 0)
    assert np.array_equal(rnd, random_initial_conditions(NAMES, RANGES, 50, seed=3))
    with pytest.raises(InputError, match="ranges"):
        grid_initial_conditions(NAMES, {"q": (0, 1)})
    with pytest.raises(InputError, match="points"):
        grid_initial_conditions(NAMES, RANGES, 0)


@pytest.mark.parametrize("executor_cls", [ThreadPoolExecutor, ProcessPoolExecutor])
def test_sweep_with_local_executors(stable_sim, unstable_sim, executor_cls):
    ics = grid_initial_conditions(NAMES, RANGES, 3)
    with executor_cls(max_workers=2) as ex:
        good = sweep(stable_sim, ics, t_final=15.0, executor=ex, progress=False, batch_size=2)
        bad = sweep(unstable_sim, ics, laws=("L",), t_final=30.0, executor=ex, progress=False)
    for law in good.laws:
        assert good.counts(law) == {"converged": 9, "bounded": 0, "diverged": 0, "failed": 0}
    # the origin stays at rest (converged); every other initial state diverges
    origin = np.all(ics == 0, axis=1)
    assert np.all(bad.outcome["L"][origin] == "converged")
    assert np.all(bad.outcome["L"][~origin] == "diverged")
    assert np.all(bad.t_stop["L"][~origin] < 30.0)
    assert good.axes == ("z1", "eta") and good.to_dict()["counts"]["L"]["converged"] == 9


def _same(a, b):
    return all(np.array_equal(a.outcome[law], b.outcome[law]) and np.array_equal(a.t_stop[law], b.t_stop[law])
               and np.array_equal(a.tail_max[law], b.tail_max[law], equal_nan=True) for law in a.laws)


def test_compiled_sweep_is_the_same_in_this_process_and_in_a_process_pool(unstable_sim):
    """The compiled library travels to the workers (no compilation there); batching and executor do not
    change a single number."""
    ics = grid_initial_conditions(NAMES, RANGES, 4)
    assert unstable_sim.stepper is not None
    inline = sweep(unstable_sim, ics, t_final=20.0, progress=False)
    with ProcessPoolExecutor(max_workers=2) as ex:
        pooled = sweep(unstable_sim, ics, t_final=20.0, executor=ex, progress=False, batch_size=3)
    assert _same(inline, pooled) and inline.integrator == pooled.integrator == "dopri5"
    assert inline.counts("L")["diverged"] == 16  # the 4 x 4 grid misses the origin


@pytest.mark.slow
def test_sweep_on_a_dask_cluster_equals_the_serial_sweep(unstable_sim):
    """A real Dask ``distributed`` LocalCluster (two worker processes) through ``Client.get_executor()``."""
    distributed = pytest.importorskip("distributed")
    ics = grid_initial_conditions(NAMES, RANGES, 4)
    serial = sweep(unstable_sim, ics, t_final=20.0, progress=False, batch_size=len(ics))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) \
            as cluster, distributed.Client(cluster) as client:
        on_dask = sweep(unstable_sim, ics, t_final=20.0, executor=client.get_executor(), progress=False,
                        batch_size=5)
        workers = client.run(os.getpid)
    assert len(workers) == 2 and os.getpid() not in workers.values()
    assert _same(serial, on_dask)


def test_default_process_pool_and_picture(stable_sim, capsys):
    ics = random_initial_conditions(NAMES, RANGES, 4, seed=1)
    res = sweep(stable_sim, ics, laws=("L+ad-R",), t_final=5.0, max_workers=2)
    assert res.n_workers == 2 and res.counts("L+ad-R")["failed"] == 0
    err = capsys.readouterr().err  # the tqdm bar, ending complete
    assert "basins: 100%" in err and "4/4 runs" in err
    fig = plot_basins(res)
    assert len(fig.axes) == 1


@pytest.mark.skipif(shutil.which("gcc") is None, reason="the JIT needs gcc")
def test_jit_sweep_leaves_no_compiled_files(tmp_path, monkeypatch):
    """Pool workers exit with os._exit; their JIT libraries must still be unloaded and deleted."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # inherited by the forked workers
    sim = Simulator(linear_plant(), linear_controller(), SimulationOptions(jit=True, integrator="cvodes"))
    jit_dir = tmp_path / "nmpnn_design_jit"
    assert any(jit_dir.iterdir())  # the parent's own compiled integrator
    ics = grid_initial_conditions(NAMES, RANGES, 2)
    res = sweep(sim, ics, laws=("L",), t_final=15.0, max_workers=2, progress=False)
    assert res.counts("L")["converged"] == 4
    parent = f"_{os.getpid()}_"
    assert [f.name for f in jit_dir.iterdir() if f.suffix == ".c" and parent not in f.name] == []
    assert len(list(jit_dir.glob("*.so"))) == 2  # only the parent's (controller + integrator)
    del sim
    gc.collect()
    assert list(jit_dir.iterdir()) == []


def test_classification_criteria(stable_sim, unstable_sim):
    ok = stable_sim.run({"z1": 0.3}, "L", 15.0)
    assert classify(ok) == "converged"
    # the same run judged over its first second only is not yet converged
    short = stable_sim.run({"z1": 0.3}, "L", 1.0)
    assert classify(short, BasinCriteria(converged_tol=1e-6)) == "bounded"
    assert classify(unstable_sim.run({"z1": 0.3}, "L", 60.0)) == "diverged"
    timed_out = Simulator(linear_plant(), linear_controller(),
                          SimulationOptions(wall_time=1e-3, chunk=5, rtol=1e-12, atol=1e-14))
    assert classify(timed_out.run({"z1": 0.3}, "L", 1e4)) == "failed"
    with pytest.raises(InputError):
        BasinCriteria(converged_tol=1.0, escape_tol=0.5)


def test_sweep_rejects_bad_input(stable_sim):
    with pytest.raises(InputError, match="initial_conditions"):
        sweep(stable_sim, np.zeros((2, 2)), progress=False)
    with pytest.raises(InputError, match="law"):
        sweep(stable_sim, np.zeros((1, 3)), laws=("LQR",), progress=False)
    with pytest.raises(InputError, match="simulator"):
        sweep(object(), np.zeros((1, 3)))


def test_sweep_progress_counts_completed_work_chunk_by_chunk(stable_sim):
    """9 runs of 1500 sample intervals, batches of ceil(9/4) = 3 runs, chunks of 100 intervals: after the
    first chunk the three runs of the first batch have done 100/1500 of their work each, 0.2 runs in all;
    the count rises chunk by chunk to 9, so a rate (and an ETA) is known after the first chunk."""
    assert stable_sim.stepper is not None and stable_sim.stepper.chunk == 100
    ics = grid_initial_conditions(NAMES, RANGES, 3)
    calls = []
    res = sweep(stable_sim, ics, laws=("L",), t_final=15.0, progress=lambda *event: calls.append(event))
    assert res.counts("L")["converged"] == 9
    done = [d for _, d, _ in calls]
    assert {s for s, _, _ in calls} == {"basins"} and {n for _, _, n in calls} == {9} and done[-1] == 9.0
    assert done[0] == pytest.approx(0.2) and np.all(np.diff(done) >= 0)
    assert len(calls) >= 3 * 15 and sum(d != int(d) for d in done) >= 6  # partial runs reported


def test_run_many_reports_each_run_without_the_compiled_stepper():
    sim = Simulator(linear_plant(), linear_controller(), SimulationOptions(integrator="cvodes"))
    assert sim.stepper is None
    seen = []
    sim.run_many(np.zeros((3, 3)), "L", 0.2, progress=lambda *event: seen.append(event))
    assert seen == [("runs", 1.0, 3.0), ("runs", 2.0, 3.0), ("runs", 3.0, 3.0)]


def test_progress_switches(stable_sim, capsys):
    ics = np.zeros((2, 3))
    sweep(stable_sim, ics, laws=("L",), t_final=0.5, progress=False)
    assert capsys.readouterr().err == ""
    with pytest.raises(InputError, match="progress"):
        sweep(stable_sim, ics, progress="yes")
    import nmpnn_design as nd

    with pytest.raises(InputError, match="progress"):
        nd.Design("paper", progress="loud")
    nd.Design("paper", progress=True)._stage("Section 3")
    assert capsys.readouterr().err == "[Section 3]\n"


# -- a stop on |u| or the controller is not a plant divergence (issue 29 item 2) --------------------------------
def fake_run(tail: float, status: str = "ok", t_final: float = 10.0, bound: float = 1e4):
    """A SimulationResult whose plant state sits at ``tail`` over the whole run (one state)."""
    from nmpnn_design.closed_loop.result import SimulationResult

    t = np.arange(0.0, t_final + 1e-9, 1.0)
    return SimulationResult(t=t, x=np.full((t.size, 1), tail), state_names=("z1",), u=np.zeros(t.size), signals={},
                            status=status, reason="", t_stop=t_final if status == "ok" else 3.0, t_final=t_final,
                            mode="delayed", law="L", law_vector=(0.0, 0.0), Td=0.01, x0=np.zeros(1),
                            options={"bound": bound})


def test_a_run_stopped_on_u_or_the_controller_has_failed_and_one_stopped_on_the_plant_diverged():
    assert classify(fake_run(2e4, "diverged")) == "diverged"            # the plant beyond the bound 1e4
    assert classify(fake_run(np.nan, "diverged")) == "diverged"         # non-finite plant
    assert classify(fake_run(0.3, "diverged")) == "failed"              # stopped on |u|: the plant at 0.3
    assert classify(fake_run(0.01)) == "converged" and classify(fake_run(1.0)) == "bounded"
    assert classify(fake_run(150.0)) == "diverged"                       # a tail beyond escape_tol
