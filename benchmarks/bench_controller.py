"""Benchmark: evaluations per second of the paper's controller Function.

Measures, for the paper's controller (m = 20 tanh neurons, ζ with 7 entries, 326 states):

0. ``build_controller`` itself, with y_d(η) given (the Design's path; target of issue 13: ≤ 0.3 s) and
   without it (then it runs the Section 3 design first, which dominates);
1. ``Controller.function`` called from Python (numpy arguments, and pre-built DM arguments);
2. the generated C code of ``controller`` (ẋ_c, u and the signals in one call) and of
   ``controller_step`` (one RK4 step over Td), called in a C loop compiled by this script
   with ``gcc -O2``.

Target (issue 6): one compiled evaluation of ẋ_c and u under 5 µs.  The script prints the
figures; it asserts nothing about speed (it does check that C and Python agree).

Usage: ``python benchmarks/bench_controller.py [--n-python N] [--n-c N]``.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from nmpnn_design.controller.build import build_controller
from nmpnn_design.controller.export import C_BASENAME, export_controller
from nmpnn_design.model.examples import load_example
from nmpnn_design.section3.reference import design_internal

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "nmpnn_controller.h"

#define NXC %(n_xc)d
#define NSIG %(n_sig)d
#define NTAPS %(n_taps)d
static casadi_real xc[NXC] = {%(xc)s};
static casadi_real taps[NTAPS] = {%(taps)s};
static casadi_real y = %(y)r, eta = %(eta)r, u_now = 0.0, law[2] = {1.0, 1.0};
static casadi_real xc_out[NXC], u, sig[NSIG], taps_out[NTAPS];

static double now(void) {
  struct timespec ts; clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

#define BENCH(F, NIN, NOUT, SETUP)                                                       \
  {                                                                                      \
    const casadi_real* arg[F##_SZ_ARG + 1]; casadi_real* res[F##_SZ_RES + 1];             \
    casadi_int iw[F##_SZ_IW + 1]; casadi_real w[F##_SZ_W + 1];                           \
    SETUP;                                                                               \
    for (long i = 0; i < 1000; ++i) F(arg, res, iw, w, 0);                               \
    double t0 = now();                                                                   \
    for (long i = 0; i < n; ++i) { y += 1e-9; F(arg, res, iw, w, 0); }                   \
    double t1 = now();                                                                   \
    printf(#F " %%.6e %%.17g %%.17g\n", (t1 - t0) / n, u, y);                           \
  }

int main(int argc, char** argv) {
  long n = argc > 1 ? atol(argv[1]) : 100000;
  double y0 = y;
  BENCH(controller, 6, 3, {
    arg[0] = xc; arg[1] = &y; arg[2] = &eta; arg[3] = taps; arg[4] = &u_now; arg[5] = law;
    res[0] = xc_out; res[1] = &u; res[2] = sig; })
  y = y0;
  BENCH(controller_step, 5, 4, {
    arg[0] = xc; arg[1] = &y; arg[2] = &eta; arg[3] = taps; arg[4] = law;
    res[0] = xc_out; res[1] = &u; res[2] = sig; res[3] = taps_out; })
  return 0;
}
"""


def _fmt(values) -> str:
    return ", ".join(repr(float(v)) for v in values)


def bench_python(ctrl, args, n: int) -> dict:
    fn = ctrl.function
    fn(*args)
    t0 = time.perf_counter()
    for _ in range(n):
        fn(*args)
    numpy_s = (time.perf_counter() - t0) / n
    dm = [ca.DM(np.asarray(a, float)) for a in args]
    t0 = time.perf_counter()
    for _ in range(n):
        fn.call(dm)
    dm_s = (time.perf_counter() - t0) / n
    return {"numpy args": numpy_s, "DM args": dm_s}


def bench_c(ctrl, spec, args, n: int, workdir: Path) -> dict:
    export_controller(ctrl, workdir, spec=spec, n_vectors=1)
    xc, y, eta, taps, _, _ = args
    driver = workdir / "driver.c"
    driver.write_text(DRIVER % dict(n_xc=ctrl.n_xc, n_sig=len(ctrl.signal_names), n_taps=ctrl.n_taps,
                                    xc=_fmt(xc), taps=_fmt(taps), y=float(y), eta=float(eta)))
    exe = workdir / "bench"
    cmd = ["gcc", "-O2", "-o", str(exe), str(driver), str(workdir / f"{C_BASENAME}.c"),
           f"-I{workdir}", "-lm"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    out = subprocess.run([str(exe), str(n)], check=True, capture_output=True, text=True).stdout
    figures = {}
    for line in out.strip().splitlines():
        name, seconds, u_last, y_last = line.split()
        figures[name] = (float(seconds), float(u_last), float(y_last))
    return figures


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-python", type=int, default=5000)
    parser.add_argument("--n-c", type=int, default=200000)
    args = parser.parse_args(argv)

    spec = load_example("paper")
    t0 = time.perf_counter()
    reference = design_internal(spec, certify=False).reference_function
    ctrl = build_controller(spec, reference=reference)   # first call: the imports and the Section 3 design first
    t_first = time.perf_counter() - t0
    builds = []
    for _ in range(5):                     # the Design path: y_d(η) given, only the controller is assembled
        t0 = time.perf_counter()
        build_controller(spec, reference=reference)
        builds.append(time.perf_counter() - t0)
    print(f"build_controller: {statistics.median(builds) * 1e3:.1f} ms with y_d(η) given (median of 5; target "
          f"≤ 300 ms), {t_first:.2f} s for the first (imports and the Section 3 design)")
    print(f"paper controller: m = {ctrl.mlp.m}, n_zeta = {ctrl.n_zeta}, n_xc = {ctrl.n_xc}, "
          f"mode = {ctrl.mode}, SX instructions: controller {ctrl.function.n_instructions()}, "
          f"controller_step {ctrl.step_function.n_instructions()}")
    rng = np.random.default_rng(0)
    xc = ctrl.xc0 + 0.05 * rng.normal(size=ctrl.n_xc)
    xc[ctrl.state_layout["phi"]] = 0.3
    call_args = [xc, 0.2, 0.1, np.array([0.19, 0.18, 0.17, -0.4, -0.3]), 0.0,
                 ctrl.law_vector("L+ad-R")]

    py = bench_python(ctrl, call_args, args.n_python)
    for how, seconds in py.items():
        print(f"Python  controller ({how:10s}): {seconds * 1e6:9.2f} µs/eval  "
              f"{1 / seconds:12,.0f} eval/s")

    with tempfile.TemporaryDirectory() as tmp:
        c_figs = bench_c(ctrl, spec, call_args, args.n_c, Path(tmp))
    for name, (seconds, _, _) in c_figs.items():
        print(f"C       {name:27s}: {seconds * 1e6:9.3f} µs/eval  {1 / seconds:12,.0f} eval/s")
    # the C loop perturbs y by 1e-9 per call; check the last u against Python at the last y
    _, u_c, y_last = c_figs["controller"]
    u_py = float(ctrl.function(xc, y_last, *call_args[2:])[1])
    print(f"check: u(C) = {u_c:.15g}, u(Python) = {u_py:.15g}, rel. diff "
          f"{abs(u_c - u_py) / max(abs(u_py), 1e-300):.2e}")
    target = 5e-6
    t = c_figs["controller"][0]
    print(f"target: compiled ẋ_c and u under 5 µs -> {t * 1e6:.3f} µs "
          f"({'met' if t < target else 'NOT met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
