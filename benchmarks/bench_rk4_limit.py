"""The practical limit of a closed-loop run (issue 13): a compiled fixed-step RK4 of the sampled-data loop.

    python benchmarks/bench_rk4_limit.py [--substeps N] [--name paper_repaired]

Builds, for a design's closed loop (plant (1) + the controller Function, ``delayed`` mode, the tap
bookkeeping of :class:`~nmpnn_design.simulate.ClosedLoop`), one SX Function per sample interval Td —
``substeps`` classical RK4 steps with the taps held, then the tap shift with u(t_{k+1}^-) — chains it over
the horizon with ``mapaccum``, generates C, compiles it with ``gcc -O3`` and loads it with
``casadi.external``.  It prints the wall time of one 20 s run of each law next to the Simulator's
(CVODES, interpreted and JIT) and the largest |Δy| of each against a CVODES reference at rtol 1e-10.
This is the yardstick of issue 13's "≤ 1.5× a compiled fixed-step RK4"; fixed-step RK4 itself is not
a simulator the toolbox offers (no error control: it gets corner states of the basin grid wrong).
"""

from __future__ import annotations

import argparse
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
from nmpnn_design.controller import rk4
from nmpnn_design.simulate import SimulationOptions

T_FINAL = 20.0


def interval_function(cl, substeps: int) -> ca.Function:
    """S = [x; xc; taps] at t_k^+ -> S at t_{k+1}^+ and y(t_k), by RK4 with the taps held (delayed mode)."""
    nx, nxc, nt = cl.n_x, cl.n_xc, cl.n_taps
    S = ca.SX.sym("S", nx + nxc + nt)
    law = ca.SX.sym("law", 2)
    X, taps = S[:nx + nxc], S[nx + nxc:]
    u_now = taps[cl.n_y_taps]

    def rhs(Xv):
        x, xc = Xv[:nx], Xv[nx:]
        y = cl.plant_function(x, 0)[1]
        xc_dot, u, _ = cl.controller_function(xc, y, x[cl.r:], taps, u_now, law)
        return ca.vertcat(cl.plant_function(x, u)[0], xc_dot)

    Xk = rk4(rhs, X, cl.Td, substeps)
    x_next, xc_next = Xk[:nx], Xk[nx:]
    u_next = cl.controller_function(xc_next, cl.plant_function(x_next, 0)[1], x_next[cl.r:], taps, u_now, law)[1]
    S_next = ca.vertcat(Xk, cl.shift_taps(taps, X[0], u_next))
    return ca.Function("interval", [S, law], [S_next, X[0]])


def compiled_run(cl, n: int, substeps: int, workdir: Path) -> ca.Function:
    run = interval_function(cl, substeps).mapaccum("run", n, [0], [0])
    source = workdir / "rk4_run.c"
    generator = ca.CodeGenerator("rk4_run.c", {"with_header": False})
    generator.add(run)
    generator.generate(str(workdir) + "/")
    lib = workdir / "librk4_run.so"
    subprocess.run(["gcc", "-O3", "-shared", "-fPIC", str(source), "-o", str(lib), "-lm"], check=True)
    return ca.external("run", str(lib))


def best_of(fn, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--name", default="paper_repaired")
    parser.add_argument("--substeps", type=int, default=1)
    args = parser.parse_args(argv)
    if shutil.which("gcc") is None:
        print("needs gcc", file=sys.stderr)
        return 1
    design = nd.Design(args.name)
    sim = design.simulator()
    jit = design.simulator(options=SimulationOptions(jit=True))
    ref = design.simulator(options=SimulationOptions(rtol=1e-10, atol=1e-12))
    cl = sim.closed_loop
    x0 = np.array([design.spec.simulation.x0.get(n, 0.0) for n in cl.state_names])
    n = int(round(T_FINAL / cl.Td))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run = compiled_run(cl, n, args.substeps, Path(tmp))
        t_build = time.perf_counter() - t0
        S0 = np.concatenate([x0, cl.initial_controller_state(x0[0]), cl.initial_taps(x0[0])])
        print(f"{args.name}: {n} intervals of Td = {cl.Td:g} s, RK4 with {args.substeps} substep(s); "
              f"generate + gcc -O3: {t_build:.1f} s")
        print(f"{'law':8s} {'RK4 C [ms]':>11s} {'CVODES [ms]':>12s} {'JIT [ms]':>9s} {'ratio':>6s}  "
              f"{'max|Δy| RK4':>12s} {'max|Δy| CVODES':>15s}")
        for law in ("L", "L+ad", "L+ad-R"):
            vec = cl.laws[law]
            t_rk4 = best_of(lambda: run(S0, vec))
            y_rk4 = np.array(run(S0, vec)[1]).ravel()
            t_cv = best_of(lambda: sim.run(x0, law, T_FINAL), 3)
            t_jit = best_of(lambda: jit.run(x0, law, T_FINAL), 3)
            y_ref = ref.run(x0, law, T_FINAL).y[:n]
            y_cv = sim.run(x0, law, T_FINAL).y[:n]
            m = min(len(y_ref), len(y_rk4), len(y_cv))
            print(f"{law:8s} {t_rk4 * 1e3:11.1f} {t_cv * 1e3:12.1f} {t_jit * 1e3:9.1f} {min(t_cv, t_jit) / t_rk4:6.1f}  "
                  f"{np.max(np.abs(y_rk4[:m] - y_ref[:m])):12.3g} {np.max(np.abs(y_cv[:m] - y_ref[:m])):15.3g}")
    print("ratio = the faster Simulator path / compiled RK4 (issue 13 asks for ≤ 1.5 with error control)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
