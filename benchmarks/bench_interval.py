"""Benchmark of the interval engine on the contraction condition (23) of the paper.

Prints
* box evaluations per second of the (23) expressions (b_u = 1 + z1² exp(−z1² u),
  b̂_u = 1, non-affine reading) for batches of random sub-boxes of the default box
  (target ≥ 100,000 box evaluations/s);
* the time to decide (23) on the default box of the built-in specs, and on boxes where
  it holds, so that the prover really has to prove (target < 5 s).

Run: ``python benchmarks/bench_interval.py``.
"""

from __future__ import annotations

import time

import numpy as np

from nmpnn_design.contraction import (check_contraction, contraction_functions,
                                      spec_contraction_inputs)
from nmpnn_design.examples import load_example
from nmpnn_design.interval import IntervalProgram
from nmpnn_design.sets import Box


def _best_of(fn, repeats: int = 5) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def box_evaluations_per_second() -> None:
    b, bhat, u, box = spec_contraction_inputs(load_example("paper"))
    rng = np.random.default_rng(0)
    print("interval evaluation of the (23) expressions, paper spec (non-affine), default box")
    for name, f in contraction_functions(b, bhat, u, box).items():
        prog = IntervalProgram(f)
        for n in (1_000, 10_000, 100_000):
            a = box.sample(n, rng)
            c = box.sample(n, rng)
            lo, hi = np.minimum(a, c), np.maximum(a, c)
            t = _best_of(lambda: prog.evaluate(lo, hi))
            print(f"  {name:8s} ({len(prog.steps):2d} steps)  N = {n:7d}: "
                  f"{n / t:12,.0f} box evaluations/s  ({t * 1e3:7.2f} ms per batch)")


def decision_times() -> None:
    print("\ntime to decide (23) (sign, ratio and, when both hold, the bound from (22))")
    cases = []
    for name in ("paper", "paper_affine"):
        b, bhat, u, box = spec_contraction_inputs(load_example(name))
        cases.append((f"{name}, default box {box.to_dict()}", b, bhat, u, box))
    b, bhat, u, box = spec_contraction_inputs(load_example("paper"))
    held = Box(box.names, np.where(np.array(box.names) == "u", 0.01, box.lower), box.upper)
    cases.append((f"paper, u in [0.01, 5] (holds)", b, bhat, u, held))
    narrow = Box(box.names, np.where(np.array(box.names) == "z1", -0.5, box.lower),
                 np.where(np.array(box.names) == "z1", 0.5, box.upper))
    cases.append((f"paper, z1 in [-0.5, 0.5] (holds)", b, bhat, u, narrow))
    near = Box(box.names, np.where(np.array(box.names) == "z1", -2.0,
                                   np.where(np.array(box.names) == "u", 0.4, box.lower)),
               np.where(np.array(box.names) == "z1", 2.0, box.upper))
    cases.append((f"paper, z1 in [-2, 2], u in [0.4, 5] (holds, close to the boundary)",
                  b, bhat, u, near))
    b, bhat, u, box = spec_contraction_inputs(load_example("paper_affine"))
    off = Box(box.names, np.where(np.array(box.names) == "z1", 0.05, box.lower), box.upper)
    cases.append((f"paper_affine, z1 in [0.05, 1] (holds)", b, bhat, u, off))
    for label, b, bhat, u, bx in cases:
        t0 = time.perf_counter()
        res = check_contraction(b, bhat, u, bx)
        wall = time.perf_counter() - t0
        boxes = res.sign_condition.n_boxes + res.ratio_condition.n_boxes + (
            res.factor_condition.n_boxes if res.factor_condition else 0)
        extra = "" if res.contraction_bound is None else f", |dDelta/du_ad| <= {res.contraction_bound:.6g}"
        print(f"  {label}\n      -> {res.verdict} in {wall:.3f} s wall ({boxes} boxes{extra})")


if __name__ == "__main__":
    box_evaluations_per_second()
    decision_times()
