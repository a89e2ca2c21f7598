"""Benchmark of the interval engine on the contraction condition (23) of the paper.

Prints
* box evaluations per second of the (23) expressions (b_u = 1 + z1² exp(−z1² u),
  b̂_u = 1, non-affine reading) for batches of random sub-boxes of the default box
  (target ≥ 100,000 box evaluations/s);
* the time to decide (23) on the default box of the built-in specs, and on boxes where
  it holds, so that the prover really has to prove (target < 5 s);
* for every proof found there, and for a family of proofs with up to ~10⁶ leaves, its
  stored form (:class:`~nmpnn_design.proofs.cover.CoverProof`):
  leaves, bytes of ``json.dumps(proof.to_dict())``, prove time and the time of
  :func:`~nmpnn_design.proofs.cover.replay_proof` (no search: one evaluation per leaf).

Run: ``python benchmarks/bench_interval.py``.
"""

from __future__ import annotations

import json
import time

import casadi as ca
import numpy as np

from nmpnn_design.core.sets import Box
from nmpnn_design.model.contraction import check_contraction, contraction_functions, spec_contraction_inputs
from nmpnn_design.model.examples import load_example
from nmpnn_design.proofs.cover import replay_proof
from nmpnn_design.proofs.interval import IntervalProgram
from nmpnn_design.proofs.prover import prove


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
    cases.append(("paper, u in [0.01, 5] (holds)", b, bhat, u, held))
    narrow = Box(box.names, np.where(np.array(box.names) == "z1", -0.5, box.lower),
                 np.where(np.array(box.names) == "z1", 0.5, box.upper))
    cases.append(("paper, z1 in [-0.5, 0.5] (holds)", b, bhat, u, narrow))
    near = Box(box.names, np.where(np.array(box.names) == "z1", -2.0,
                                   np.where(np.array(box.names) == "u", 0.4, box.lower)),
               np.where(np.array(box.names) == "z1", 2.0, box.upper))
    cases.append(("paper, z1 in [-2, 2], u in [0.4, 5] (holds, close to the boundary)",
                  b, bhat, u, near))
    b, bhat, u, box = spec_contraction_inputs(load_example("paper_affine"))
    off = Box(box.names, np.where(np.array(box.names) == "z1", 0.05, box.lower), box.upper)
    cases.append(("paper_affine, z1 in [0.05, 1] (holds)", b, bhat, u, off))
    for label, b, bhat, u, bx in cases:
        t0 = time.perf_counter()
        res = check_contraction(b, bhat, u, bx)
        wall = time.perf_counter() - t0
        boxes = res.sign_condition.n_boxes + res.ratio_condition.n_boxes + (
            res.factor_condition.n_boxes if res.factor_condition else 0)
        extra = "" if res.contraction_bound is None else f", |dDelta/du_ad| <= {res.contraction_bound:.6g}"
        print(f"  {label}\n      -> {res.verdict} in {wall:.3f} s wall ({boxes} boxes{extra})")
        stored_proofs(contraction_functions(b, bhat, u, bx), res)


def stored_proofs(functions: dict, res) -> None:
    """Size of the stored proof and prove vs replay time, for each proved condition."""
    for name, cond in (("sign", res.sign_condition), ("ratio", res.ratio_condition),
                       ("factor", res.factor_condition)):
        if cond is None or cond.proof is None:
            continue
        size = len(json.dumps(cond.proof.to_dict()))
        t0 = time.perf_counter()
        rep = replay_proof(functions[name], cond.proof, cond.proof.box, cond.relation, cond.bound)
        replay = time.perf_counter() - t0
        print(f"      {name:6s} f {cond.relation} {cond.bound:.6g}: {cond.proof.n_leaves:6d} leaves, "
              f"{size:8,d} bytes JSON, prove {cond.elapsed_seconds:.3f} s, replay {replay:.4f} s "
              f"({'holds' if rep.holds else 'FAILS: ' + rep.reason})")


def replay_scaling() -> None:
    """(x − y)² + ε ≥ 0, written expanded: the cover needs ~1/ε² leaves near the diagonal."""
    print("\nstored proof vs leaves: (x - y)^2 + eps >= 0 (expanded) on [-1, 1] x [-2, 3]")
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    box = Box.from_ranges({"x": (-1.0, 1.0), "y": (-2.0, 3.0)})
    for eps in (1e-1, 1e-2, 1e-3):
        prog = IntervalProgram(ca.Function("f", [x, y], [x ** 2 - 2 * x * y + y ** 2 + eps]))
        res = prove(prog, box, ">=", 0.0, max_boxes=10 ** 7, max_seconds=120.0)
        t0 = time.perf_counter()
        rep = replay_proof(prog, res.proof, box, ">=", 0.0)
        replay = time.perf_counter() - t0
        size = len(json.dumps(res.proof.to_dict()))
        print(f"  eps = {eps:g}: {res.proof.n_leaves:9,d} leaves, {size:12,d} bytes JSON "
              f"({size / res.proof.n_leaves:.1f} per leaf), prove {res.elapsed_seconds:.3f} s, "
              f"replay {replay:.3f} s ({'holds' if rep.holds else 'FAILS: ' + rep.reason})")


if __name__ == "__main__":
    box_evaluations_per_second()
    decision_times()
    replay_scaling()
