"""Benchmark: SPR test and KYP certificate (33)-(34), orders 6, 20, 40, 100.

Targets (issue 13, item 5): SPR of order 40 <= 20 ms and of order 100 <= 200 ms with
exact verdicts (state-space input, :func:`spr_test_ss`: float candidate, exact
confirmation); KYP of order 40 <= 300 ms, certified.  Old figures (issue 13): exact TF
test 225-244 ms (order 40), 3.4-3.8 s (order 100, and a wrong verdict: the rounded TF
is not the system); KYP by SDP 3.1-4.5 s (order 40).  Prints figures and ratios; never
asserts.

Systems: G = c^T (sI - A)^{-1} b with A + A^T < 0 and c = b (SPR by construction, P = I)
or c = -b (not SPR by construction: Re G(j0) = b^T A^{-1} b < 0); seeded.  The TF
columns use control.ss2tf of the same system (order <= 40).  Medians over repeats after
one warm-up call.  BLAS is limited to one thread (OPENBLAS_NUM_THREADS=1 unless set):
on this shared 2-core machine the multi-threaded LAPACK calls of order-100 problems
are up to 15x slower.

Run:  python benchmarks/bench_spr.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import statistics  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import control  # noqa: E402
import numpy as np  # noqa: E402

from nmpnn_design.spr import kyp_certificate, spr_test, spr_test_ss  # noqa: E402

TARGETS = {("ss", 40): 0.020, ("ss", 100): 0.200, ("kyp", 40): 0.300}
OLD = {("tf", 40): 0.235, ("tf", 100): 3.6, ("kyp", 40): 3.8}   # issue 13, mid of range


def system(n: int, spr: bool, rng) -> tuple:
    M = rng.normal(size=(n, n))
    K = rng.normal(size=(n, n))
    A = -(M @ M.T / n + 0.1 * np.eye(n)) + (K - K.T)
    b = rng.normal(size=n)
    return A, b, (b if spr else -b)


def timed(fn, repeats: int) -> tuple:
    out, times = None, []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def note(kind: str, n: int, t: float) -> str:
    parts = []
    target = TARGETS.get((kind, n))
    if target is not None:
        parts.append(f"{kind} {'OK' if t <= target else 'MISSED'} (<= {1000 * target:.0f} ms)")
    old = OLD.get(("tf" if kind == "ss" else kind, n))
    if old is not None:
        parts.append(f"{old / t:.0f}x faster than old {1000 * old:.0f} ms")
    return "; ".join(parts)


def main() -> None:
    rng = np.random.default_rng(2024)
    A, b, c = system(3, True, rng)
    spr_test_ss(A, b, c)
    kyp_certificate([1], [1, 1])  # warm-up
    print(f"{'order':>5} {'case':>8} {'SS [ms]':>8} {'verdict':>8} {'route':>16} "
          f"{'TF [ms]':>8} {'TF verdict':>10} {'KYP [ms]':>9} {'KYP':>10} {'route':>7}  notes")
    for n in (6, 20, 40, 100):
        for spr in (True, False):
            A, b, c = system(n, spr, rng)
            t_ss, res = timed(lambda: spr_test_ss(A, b, c), 5)
            t_tf = t_kyp = None
            tf_verdict = kyp_status = kyp_route = "-"
            if n <= 40:
                tf = control.ss2tf(control.ss(A, b[:, None], c[None, :], 0))
                num, den = np.ravel(tf.num[0][0]), np.ravel(tf.den[0][0])
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)   # the coefficient-span warning
                    t_tf, freq = timed(lambda: spr_test(num, den), 3 if n < 40 else 1)
                    t_kyp, kyp = timed(lambda: kyp_certificate(num, den, frequency=freq), 1)
                tf_verdict, kyp_status, kyp_route = str(freq.holds), kyp.status, kyp.route or "-"
            notes = [note("ss", n, t_ss)] + ([note("kyp", n, t_kyp)] if spr and t_kyp else [])
            fmt = lambda t: f"{1000 * t:8.1f}" if t is not None else f"{'-':>8}"  # noqa: E731
            print(f"{n:5d} {'SPR' if spr else 'non-SPR':>8} {fmt(t_ss)} {str(res.holds):>8} "
                  f"{res.route:>16} {fmt(t_tf)} {tf_verdict:>10} {fmt(t_kyp):>9} "
                  f"{kyp_status:>10} {kyp_route:>7}  " + "; ".join(x for x in notes if x))


if __name__ == "__main__":
    main()
