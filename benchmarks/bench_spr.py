"""Benchmark: SPR test and KYP certificate (33)-(34), orders 6, 20, 40, 100.

Targets (issue 13, item 5): SPR of order 40 <= 20 ms and of order 100 <= 200 ms with
exact verdicts; KYP of order 40 <= 300 ms, certified.  Old figures (issue 13): exact TF
test 225-244 ms (order 40), 3.4-3.8 s (order 100, and a wrong verdict: the rounded TF
is not the system); KYP by SDP 3.1-4.5 s (order 40).  Prints figures, routes, verdicts
and the ratio time / target; never asserts.

Systems: G = c^T (sI - A)^{-1} b with A + A^T < 0 and c = b (SPR by construction, P = I)
or c = -b (not SPR by construction: Re G(j0) = b^T A^{-1} b < 0); seeded.  Input kinds:
``ss`` = :func:`spr_test_ss` on (A, b, c); ``tf`` = :func:`spr_test` on control.ss2tf of
the same system with the SPR margin (the default); ``tf-verdict`` = the same with
``margin=False``; ``kyp`` = :func:`kyp_certificate` from the TF (SPR case).  TF inputs only
up to order 40 (at order 100 the rounded TF coefficients reach 1e98 and describe another
system).  Medians over repeats after one warm-up call.  BLAS is limited to one thread
(OPENBLAS_NUM_THREADS=1 unless set): on this shared 2-core machine the multi-threaded
LAPACK calls of order-100 problems are up to 15x slower.

Issue 21 item 5 adds ``kyp-ss``: :func:`kyp_certificate` of a python-control ``StateSpace``
A = -diag(1..n), b = 1, c = b/n (the certificate P = I/n lies in the given coordinates; its exact
TF spans 1e19 at n = 20 and 1e48 at n = 40, where the companion route used to raise Clarabel's
SolverError), target <= 300 ms at orders 20 and 40.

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

from nmpnn_design.error_dynamics.spr.decision import spr_test, spr_test_ss  # noqa: E402
from nmpnn_design.error_dynamics.spr.kyp import kyp_certificate  # noqa: E402

#: Issue 13 targets [s]: the SPR verdict (any input kind) and the KYP certificate.
TARGETS = {("spr", 40): 0.020, ("spr", 100): 0.200, ("kyp", 40): 0.300, ("kyp", 20): 0.300}


def system(n: int, spr: bool, rng) -> tuple:
    M = rng.normal(size=(n, n))
    K = rng.normal(size=(n, n))
    A = -(M @ M.T / n + 0.1 * np.eye(n)) + (K - K.T)
    b = rng.normal(size=n)
    return A, b, (b if spr else -b)


def timed(fn, repeats: int) -> tuple:
    out, times = fn(), []     # warm-up call
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def row(n: int, case: str, kind: str, t: float, verdict, route: str) -> str:
    target = TARGETS.get(("kyp" if kind.startswith("kyp") else "spr", n))
    ratio = f"{t / target:5.2f} x target ({1000 * target:.0f} ms)" if target else "-"
    return (f"{n:5d} {case:>8} {kind:>10} {1000 * t:9.1f} {str(verdict):>10} {route:>16}  "
            f"{ratio}")


def main() -> None:
    rng = np.random.default_rng(2024)
    print(f"{'order':>5} {'case':>8} {'input':>10} {'median ms':>9} {'verdict':>10} "
          f"{'route':>16}  time / target")
    for n in (6, 20, 40, 100):
        repeats = 7 if n < 40 else 5
        for spr in (True, False):
            case = "SPR" if spr else "non-SPR"
            A, b, c = system(n, spr, rng)
            t, res = timed(lambda: spr_test_ss(A, b, c), repeats)
            print(row(n, case, "ss", t, res.holds, res.route))
            if n > 40:
                continue
            tf = control.ss2tf(control.ss(A, b[:, None], c[None, :], 0))
            num, den = np.ravel(tf.num[0][0]), np.ravel(tf.den[0][0])
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)   # the coefficient-span warning
                for kind, margin in (("tf", True), ("tf-verdict", False)):
                    t, freq = timed(lambda: spr_test(num, den, margin=margin), 3)
                    print(row(n, case, kind, t, freq.holds, freq.route))
                if spr:
                    freq = spr_test(num, den)
                    t, kyp = timed(lambda: kyp_certificate(num, den, frequency=freq), 1)
                    print(row(n, case, "kyp", t, kyp.status, kyp.route or "-"))
    for n in (20, 40):
        diagonal = control.ss(-np.diag(np.arange(1.0, n + 1)), np.ones((n, 1)), np.ones((1, n)) / n, 0)
        t, kyp = timed(lambda: kyp_certificate(diagonal), 3)
        print(row(n, "diagonal", "kyp-ss", t, kyp.status, kyp.route or "-"))


if __name__ == "__main__":
    main()
