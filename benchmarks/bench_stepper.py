"""Benchmark of the compiled closed-loop stepper (issue 13): speed against the practical limit, accuracy
against a tight CVODES reference, sweeps.

    python benchmarks/bench_stepper.py [--name paper_repaired] [--grid paper] [--skip-reference]

1. **The practical limit.**  The benchmark builds, for the design's closed loop (``delayed`` mode), a
   compiled fixed-step RK4 of the same sampled-data loop: one SX Function per sample interval Td (one
   classical RK4 step with the taps held, the tap shift with u(t_{k+1}^-), the same record column as the
   Simulator: states, u, signals), chained over the horizon with ``mapaccum``, generated C, ``gcc -O3``,
   ``casadi.external``.  For each law it prints the wall time of one 20 s run of the yardstick, of every
   Simulator integrator (``run`` = full records; ``lean`` = ``run_many`` of one state without signals,
   against the yardstick recording states and u only), the ratios, and max |Δy| against CVODES at rtol
   1e-10; and the scipy reference (``simulate_reference``, RK45 at rtol 1e-8) for the ≥ 100× figure.
   Fixed-step RK4 is not a simulator the toolbox offers (no error control).
2. **Sweeps.**  The 20 × 20 grid of the ``--grid`` design's (z1, η) operating box, every law: wall time
   of ``run_many`` (the compiled library loaded, i.e. after the one-time compile) and, unless
   ``--skip-reference``, the outcome of each run against CVODES at rtol 1e-10 (process pool, JIT).
3. **Compile and cache.**  Generation + gcc time of a fresh cache directory and the load time of a hit.
Prints figures; never asserts.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

import nmpnn_design as nd
from nmpnn_design.closed_loop import stepper
from nmpnn_design.closed_loop.basins import classify, grid_initial_conditions
from nmpnn_design.closed_loop.options import DEFAULT_PAIR, DEFAULT_TOLERANCES, SimulationOptions
from nmpnn_design.closed_loop.reference import simulate_reference
from nmpnn_design.closed_loop.simulate import PAIRS
from nmpnn_design.controller.build import rk4
from nmpnn_design.model.spec import LAWS

T_FINAL = 20.0
REFERENCE = SimulationOptions(rtol=1e-10, atol=1e-12, integrator="cvodes", max_num_steps=100000)


def interval_function(cl, records: bool) -> ca.Function:
    """S = [x; xc; taps] at t_k^+ -> S at t_{k+1}^+ and the record column at t_k (one RK4 step, taps held)."""
    nx, nxc, nt = cl.n_x, cl.n_xc, cl.n_taps
    S = ca.SX.sym("S", nx + nxc + nt)
    law = ca.SX.sym("law", 2)
    X, taps = S[:nx + nxc], S[nx + nxc:]
    u_now = taps[cl.n_y_taps]

    def controller(Xv):
        return cl.controller_function(Xv[nx:], cl.plant_function(Xv[:nx], 0)[1], Xv[cl.r:nx], taps, u_now, law)

    def rhs(Xv):
        xc_dot, u, _ = controller(Xv)
        return ca.vertcat(cl.plant_function(Xv[:nx], u)[0], xc_dot)

    Xk = rk4(rhs, X, cl.Td, 1)
    _, u_k, signals = controller(X)
    record = ca.vertcat(X[:nx], u_k, signals) if records else ca.vertcat(X[:nx], u_k)
    S_next = ca.vertcat(Xk, cl.shift_taps(taps, X[0], controller(Xk)[1]))
    return ca.Function("interval", [S, law], [S_next, record])


def compiled_rk4(cl, n: int, records: bool, workdir: Path) -> ca.Function:
    run = interval_function(cl, records).mapaccum("run", n, [0], [0])
    generator = ca.CodeGenerator("rk4_run.c", {"with_header": False})
    generator.add(run)
    generator.generate(str(workdir) + "/")
    lib = workdir / f"librk4_{int(records)}.so"
    subprocess.run(["gcc", "-O3", "-shared", "-fPIC", str(workdir / "rk4_run.c"), "-o", str(lib), "-lm"],
                   check=True)
    return ca.external("run", str(lib))


def median_time(fn, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def speed_table(design, repeats: int):
    sims = {name: design.simulator(options=SimulationOptions(integrator=name)) for name in PAIRS}
    sims["cvodes"] = design.simulator(options=SimulationOptions(integrator="cvodes"))
    sims["cvodes JIT"] = design.simulator(options=SimulationOptions(integrator="cvodes", jit=True))
    ref = design.simulator(options=REFERENCE)
    cl = sims["dopri5"].closed_loop
    x0 = np.array([design.spec.simulation.x0.get(n, 0.0) for n in cl.state_names])
    n = int(round(T_FINAL / cl.Td))
    S0 = np.concatenate([x0, cl.initial_controller_state(x0[0]), cl.initial_taps(x0[0])])
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        full, lean = compiled_rk4(cl, n, True, Path(tmp)), compiled_rk4(cl, n, False, Path(tmp))
        print(f"{design.spec.name}: {n} intervals of Td = {cl.Td:g} s; the RK4 yardstick (one step per Td) "
              f"generated + gcc -O3 in {time.perf_counter() - t0:.1f} s\n")
        header = f"{'law':7s} {'integrator':11s} {'run [ms]':>9s} {'/RK4':>6s} {'lean [ms]':>10s} {'/RK4':>6s} " \
                 f"{'max|Δy| vs CVODES 1e-10':>24s}  steps  fallbacks"
        for law in LAWS:
            vec = cl.laws[law]
            y_ref = ref.run(x0, law, T_FINAL).y
            t_full = median_time(lambda: full(S0, vec), repeats)
            t_lean = median_time(lambda: lean(S0, vec), repeats)
            y_rk4 = np.array(lean(S0, vec)[1])[0]
            m = min(len(y_ref), len(y_rk4))
            print(header if law == LAWS[0] else "")
            print(f"{law:7s} {'RK4 fixed':11s} {t_full * 1e3:9.1f} {1:6.2f} {t_lean * 1e3:10.1f} {1:6.2f} "
                  f"{np.max(np.abs(y_rk4[:m] - y_ref[:m])):24.3g}")
            for name, sim in sims.items():
                t_run = median_time(lambda: sim.run(x0, law, T_FINAL), repeats if sim.stepper else 2)
                t_many = median_time(lambda: sim.run_many(x0[None, :], law, T_FINAL, signals=False),
                                     repeats if sim.stepper else 2)
                res = sim.run(x0, law, T_FINAL)
                m = min(len(y_ref), len(res.y))
                stats = res.integrator_stats
                print(f"{'':7s} {name:11s} {t_run * 1e3:9.1f} {t_run / t_full:6.2f} {t_many * 1e3:10.1f} "
                      f"{t_many / t_lean:6.2f} {np.max(np.abs(res.y[:m] - y_ref[:m])):24.3g}  "
                      f"{stats.get('accepted', '-')!s:>5s}  {len(stats.get('fallbacks', []))}")
            t0 = time.perf_counter()
            simulate_reference(cl, x0, law, T_FINAL, rtol=1e-8, atol=1e-10, method="RK45")
            t_scipy = time.perf_counter() - t0
            t_default = median_time(lambda: sims[DEFAULT_PAIR].run(x0, law, T_FINAL), repeats)
            print(f"{'':7s} {'scipy RK45':11s} {t_scipy * 1e3:9.0f}   (default integrator "
                  f"{DEFAULT_PAIR}: {t_scipy / t_default:.0f}x faster)")
    print("\nrun = Simulator.run (records states, u, signals); lean = run_many of one state, no signals; "
          "/RK4 = ratio to the yardstick recording the same (issue 13: <= 1.5); default tolerances: "
          f"{DEFAULT_TOLERANCES}")


def sweep_table(design, reference: bool):
    ranges = {"z1": design.spec.sets.z.range_of("z1"),
              design.plant.symbols.eta_names[0]: design.spec.sets.eta.range_of(design.plant.symbols.eta_names[0])}
    ics = grid_initial_conditions(design.plant.state_names, ranges, 20)
    sim = design.simulator()
    print(f"\n{design.spec.name}: 20 x 20 grid of {ranges}, {sim.integrator} at rtol {sim.rtol:g}, "
          f"{sim.options.threads or 'all'} threads, {os.cpu_count()} CPUs")
    total = 0.0
    ref_sim = design.simulator(options=REFERENCE) if reference else None
    for law in LAWS:
        t0 = time.perf_counter()
        runs = sim.run_many(ics, law, T_FINAL, signals=False)
        elapsed = time.perf_counter() - t0
        total += elapsed
        ours = np.array([classify(r) for r in runs])
        fallbacks = sum(len(r.integrator_stats["fallbacks"]) for r in runs)
        line = f"  {law:7s} 400 runs in {elapsed:5.2f} s ({fallbacks} CVODES fallback intervals)"
        if reference:
            t0 = time.perf_counter()
            theirs = np.array([classify(r) for r in _reference_runs(ref_sim, ics, law)])
            agree = int(np.sum(ours == theirs))
            line += f"; outcome = CVODES 1e-10 on {agree}/400 ({time.perf_counter() - t0:.0f} s reference)"
            for i in np.flatnonzero(ours != theirs)[:5]:
                line += f"\n      differs at {ics[i].tolist()}: {ours[i]} vs {theirs[i]}"
        print(line)
    print(f"  1200 runs in {total:.2f} s (issue 13: 400 runs <= 6 s, the main job's 1200 <= 15 s)")


def _reference_runs(ref_sim, ics, law):
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=os.cpu_count()) as pool:
        return list(pool.map(_one_reference, [(ref_sim, x0, law) for x0 in ics], chunksize=20))


def _one_reference(args):
    sim, x0, law = args
    return sim.run(x0, law, T_FINAL)


def compile_table(design):
    sim = design.simulator()
    rhs, record = sim._stepper_functions
    cl = sim.closed_loop
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["NMPNN_DESIGN_CACHE"] = tmp
        stepper._LOADED.clear()
        t0 = time.perf_counter()
        fresh = stepper.compiled_stepper(rhs, record, Td=cl.Td, n_y_taps=cl.n_y_taps, n_rec_state=cl.n_x,
                                         chunk=sim.options.chunk, pair=sim.integrator)
        t_compile = time.perf_counter() - t0
        stepper._LOADED.clear()
        t0 = time.perf_counter()
        hit = stepper.compiled_stepper(rhs, record, Td=cl.Td, n_y_taps=cl.n_y_taps, n_rec_state=cl.n_x,
                                       chunk=sim.options.chunk, pair=sim.integrator)
        t_hit = time.perf_counter() - t0
        size = fresh.path.stat().st_size
    del os.environ["NMPNN_DESIGN_CACHE"]
    print(f"\ncompile ({sim.integrator}, {cl.n_x + cl.n_xc} states): generate + {stepper.compiler()} "
          f"{' '.join(stepper._FLAGS)}: {t_compile:.2f} s, library {size / 1e3:.0f} kB; cache hit "
          f"(generate + hash + load): {t_hit:.2f} s, compiled again: {hit.compiled}")


def main(argv) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--name", default="paper_repaired", help="design of the speed table")
    parser.add_argument("--grid", default="paper", help="design of the sweep table (the main job's basins)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--skip-reference", action="store_true", help="no CVODES 1e-10 sweep (about 3 min)")
    args = parser.parse_args(argv)
    if shutil.which("gcc") is None:
        print("needs gcc", file=sys.stderr)
        return 1
    speed_table(nd.Design(args.name), args.repeats)
    sweep_table(nd.Design(args.grid), not args.skip_reference)
    compile_table(nd.Design(args.grid))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
