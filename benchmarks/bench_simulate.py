"""Benchmark of the closed-loop simulator on the paper's example (Section 6, Td = 10 ms).

Prints, in one run:

1. construction time of the controller and of the simulator (integrator + step +
   chunk Functions), interpreted and JIT-compiled;
2. wall time of one 20 s run of each law (L, L+ad, L+ad-R) after construction;
3. the same run with the independent scipy ``solve_ivp`` reference at matched
   tolerance (rtol, atol), as a ratio, with the max deviation between the two;
4. a 400-point basin sweep of 20 s runs (20 × 20 grid in (z1, η)) on all cores:
   one law, then all three.

Targets (issue 7): each 20 s run < 0.5 s after construction on 2 cores, ≥ 20×
faster than the scipy reference at matched tolerance, 400-point sweep < 60 s.
The example uses the corrected k_c = "auto" (the printed k_c = −4 diverges within
1.4 s for every law, so a 20 s run would not be timed; docs/simulation.md).

Usage: ``python benchmarks/bench_simulate.py [--quick]`` (``--quick``: skip the
three-law sweep and use one scipy method).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from nmpnn_design.basins import grid_initial_conditions, sweep
from nmpnn_design.controller import build_controller
from nmpnn_design.examples import load_example
from nmpnn_design.simulate import (SimulationOptions, Simulator, simulate_reference,
                                   spec_with)
from nmpnn_design.spec import LAWS

T_FINAL = 20.0
RTOL, ATOL = 1e-6, 1e-8


def timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()

    print(f"machine: {os.cpu_count()} cores; horizon {T_FINAL:g} s, Td = 10 ms, "
          f"rtol = {RTOL:g}, atol = {ATOL:g}")
    spec = spec_with(load_example("paper"), k_c="auto")
    x0 = [spec.simulation.x0[n] for n in spec.plant.state_names]
    ctrl, t_ctrl = timed(build_controller, spec)
    print(f"\n[construction]\n  controller (build_controller)      {t_ctrl:8.3f} s   n_xc = {ctrl.n_xc}")
    sims = {}
    for jit in (False, True):
        sim, t_sim = timed(Simulator, spec.plant, ctrl, SimulationOptions(rtol=RTOL, atol=ATOL, jit=jit))
        sims[jit] = sim
        print(f"  simulator, jit={jit!s:5s}              {t_sim:8.3f} s")

    print("\n[one 20 s run per law, after construction; best of 3]")
    runs = {}
    for jit, sim in sims.items():
        for law in LAWS:
            times = []
            for _ in range(3):
                res, t = timed(sim.run, x0, law, T_FINAL)
                times.append(t)
            runs[(jit, law)] = res
            print(f"  jit={jit!s:5s} {law:7s} {min(times):7.3f} s  (status {res.status}, "
                  f"final y = {res.y[-1]:+.4f})")

    print("\n[scipy solve_ivp reference at matched tolerance, delayed mode]")
    methods = ("RK45",) if args.quick else ("RK45", "LSODA")
    for law in LAWS:
        for method in methods:
            ref, t_ref = timed(simulate_reference, sims[False].closed_loop, x0, law, T_FINAL,
                               rtol=RTOL, atol=ATOL, method=method)
            for jit in (False, True):
                res = runs[(jit, law)]
                t_cas = res.wall_time
                dev = np.max(np.abs(res.x - ref["x"]))
                print(f"  {law:7s} {method:6s} {t_ref:8.2f} s  vs casadi jit={jit!s:5s} "
                      f"{t_cas:6.3f} s  ratio {t_ref / t_cas:7.1f}x  max|Δx| = {dev:.2e}")

    print("\n[basin sweep: 20 x 20 grid z1 in [-1, 1], eta in [-0.5, 0.5], z2 = 0, 20 s runs, "
          f"{os.cpu_count()} processes, jit]")
    ics = grid_initial_conditions(spec.plant.state_names, {"z1": (-1, 1), "eta": (-0.5, 0.5)}, 20)
    sweeps = [("L+ad-R",)] if args.quick else [("L+ad-R",), LAWS]
    for laws in sweeps:
        res, t = timed(sweep, sims[True], ics, laws=laws, t_final=T_FINAL, progress=False)
        counts = "; ".join(f"{law}: {res.counts(law)}" for law in laws)
        print(f"  {len(ics)} ICs x {len(laws)} law(s) = {len(ics) * len(laws)} runs: {t:7.1f} s "
              f"(worker JIT construction included)\n    {counts}")


if __name__ == "__main__":
    main()
