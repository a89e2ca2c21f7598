"""Benchmark: exact SPR test and KYP certificate (33)-(34) for orders 6, 20, 40.

Targets (issue 5): exact test of order 6 < 20 ms and of order 40 < 500 ms;
KYP of order 6 < 200 ms.  Prints figures; never asserts.

Systems: G = c^T (sI - A)^{-1} b with A + A^T < 0 and c = b (so P = I proves
SPR) and c = b + 1.5 |b| w with w a unit vector orthogonal to b (so c^T b > 0 and
the LMI really has to be solved), redrawn until the exact test says "not SPR";
seeded.  Times are medians over repeats, after one warm-up call (imports, cvxpy
canonicalisation caches).

Run:  python benchmarks/bench_spr.py
"""

from __future__ import annotations

import statistics
import time

import control
import numpy as np

from nmpnn_design.spr import kyp_certificate, spr_test

TARGETS = {("exact", 6): 0.020, ("exact", 40): 0.500, ("kyp", 6): 0.200}


def system(n: int, spr: bool, rng) -> tuple:
    while True:
        M = rng.normal(size=(n, n))
        K = rng.normal(size=(n, n))
        A = -(M @ M.T / n + 0.1 * np.eye(n)) + (K - K.T)
        b = rng.normal(size=n)
        w = rng.normal(size=n)
        w -= (w @ b) / (b @ b) * b
        c = b.copy() if spr else b + 1.5 * np.linalg.norm(b) * w / np.linalg.norm(w)
        tf = control.ss2tf(control.ss(A, b[:, None], c[None, :], 0))
        num, den = np.ravel(tf.num[0][0]), np.ravel(tf.den[0][0])
        if spr or not spr_test(num, den).is_spr:
            return num, den


def timed(fn, repeats: int) -> tuple:
    out, times = None, []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def main() -> None:
    rng = np.random.default_rng(2024)
    num, den = system(3, True, rng)
    kyp_certificate(num, den)  # warm-up
    print(f"{'order':>5} {'case':>8} {'exact [ms]':>11} {'verdict':>8} {'KYP [ms]':>10} "
          f"{'KYP status':>12}  targets")
    for n in (6, 20, 40):
        for spr in (True, False):
            num, den = system(n, spr, rng)
            t_exact, res = timed(lambda: spr_test(num, den), 7 if n < 40 else 3)
            t_kyp, kyp = timed(lambda: kyp_certificate(num, den, frequency=res),
                               5 if n < 20 else 1)
            notes = []
            for kind, t in (("exact", t_exact), ("kyp", t_kyp)):
                target = TARGETS.get((kind, n))
                if target is not None:
                    notes.append(f"{kind} {'OK' if t < target else 'MISSED'} "
                                 f"(< {1000 * target:.0f} ms)")
            print(f"{n:5d} {'SPR' if spr else 'non-SPR':>8} {1000 * t_exact:11.2f} "
                  f"{str(res.is_spr):>8} {1000 * t_kyp:10.1f} {kyp.status:>12}  "
                  + "; ".join(notes))


if __name__ == "__main__":
    main()
