"""Benchmark: time of the local-stability verdict (docs/local-stability.md) per law.

For each built-in example (default: ``paper`` and ``paper_repaired``) builds the simulator with
tight tolerances once (reported separately), then runs
:func:`nmpnn_design.closed_loop.local_stability.local_stability_of_design` for the three laws of Fig. 2 and
prints the verdict, the transverse spectral radius, the manifold dimension, the number of
Gauss–Newton iterations and the wall time.  The first law also pays for the symbolic Jacobians
(built once per simulator).  Target (issue 12): under 3 s per law on the paper's example.

On a machine shared with other jobs, multi-threaded BLAS can spin and multiply the
linear-algebra time several-fold; ``OPENBLAS_NUM_THREADS=1`` gives stable figures.

Usage: ``python benchmarks/bench_local_stability.py [EXAMPLE ...]``.
"""

from __future__ import annotations

import sys
import time

import nmpnn_design as nd
from nmpnn_design.closed_loop.local_stability import local_stability_of_design
from nmpnn_design.closed_loop.options import SimulationOptions


def main(names) -> None:
    for name in names or ("paper", "paper_repaired"):
        d = nd.Design(name)
        t0 = time.perf_counter()
        d.simulator(None, SimulationOptions(rtol=1e-10, atol=1e-12))
        print(f"{name}: design + simulator {time.perf_counter() - t0:.2f} s")
        for law in nd.LAWS:
            res = local_stability_of_design(d, law)
            print(f"  {law:7s} {res.verdict_word:9s} rho_t = {res.transverse_spectral_radius} "
                  f"k = {res.manifold_dimension} GN iterations = {res.iterations} "
                  f"{res.wall_time:.2f} s")
            print(f"          {res.reason}")


if __name__ == "__main__":
    main(sys.argv[1:])
