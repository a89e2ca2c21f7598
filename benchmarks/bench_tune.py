"""Issue 14: ``nmpnn-design tune paper`` end to end, on 2 cores (target: under 5 minutes).

    python benchmarks/bench_tune.py [NAME] [--allow-box] [--budget N] [--workers N]

Runs :func:`nmpnn_design.tuning.tune` in this process with the CLI's defaults (64 evaluations, 8 × 8
search grid, 20 × 20 final grid, a process pool of the CPUs) and prints: the wall time of the search
and of the finishing stage (before/after on the final grid, certificate, re-verification, Fig. 2),
evaluations per second (feasible and infeasible apart: an infeasible candidate needs no basin sweep),
the best feasible converging fraction after every 8 evaluations, and the result.  The default runs the
paper's example twice: with its operating box kept (no candidate can satisfy (23) there, the run ends
with the named hypothesis) and with ``--allow-box``.  For the CLI's wall time including imports use
``farm-bench`` on ``nmpnn-design tune paper -o /tmp/t.toml``.

``--library`` (issue 26 item 2): ``tune`` with the defaults (``time = DEFAULT_TIME``) on every library plant, one
after another, with the wall time of each against the 3-minute target of ``tune SPEC`` on 2 cores.
"""

from __future__ import annotations

import argparse
import math
import time


def run(name: str, allow_box: bool, budget: int, workers, seconds=None):
    from nmpnn_design.tuning import tune

    start = time.perf_counter()
    result = tune(name, allow_box=allow_box, budget=budget, workers=workers, progress=False, time=seconds)
    total = time.perf_counter() - start
    feasible = [c for c in result.history if c.feasible]
    infeasible = [c for c in result.history if not c.feasible]
    mean = lambda cs: sum(c.seconds for c in cs) / len(cs) if cs else float("nan")
    print(f"\n== tune {name}{' --allow-box' if allow_box else ''}: {total:.1f} s in total "
          f"(search {result.search_time:.1f} s, finishing stage {total - result.search_time:.1f} s; target < 300 s for tune paper --allow-box, 180 s for tune SPEC)")
    print(f"   {result.evaluations} evaluations, {result.evaluations_per_second:.2f} /s; "
          f"{len(feasible)} feasible ({mean(feasible):.2f} s each, one worker), "
          f"{len(infeasible)} infeasible ({mean(infeasible):.2f} s each)")
    marks = list(range(7, result.evaluations, 8)) + [result.evaluations - 1]
    progress = ", ".join(f"{i + 1}: {'—' if math.isnan(result.best_so_far[i]) else f'{result.best_so_far[i]:.0%}'}"
                         for i in sorted(set(marks)))
    print(f"   best feasible fraction (search grid) after N evaluations: {progress}")
    print("   " + result.summary().replace("\n", "\n   "))
    return result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("name", nargs="?", default=None)
    parser.add_argument("--allow-box", action="store_true")
    parser.add_argument("--budget", type=int, default=64)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--library", action="store_true", help="every library plant with the defaults (time included)")
    args = parser.parse_args(argv)
    if args.library:
        library()
    elif args.name is None:
        for allow_box in (False, True):
            run("paper", allow_box, args.budget, args.workers)
    else:
        run(args.name, args.allow_box, args.budget, args.workers)


def library():
    """``tune NAME`` with every default on each library plant: the wall times against the 3-minute target."""
    import sys

    sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1] / "docs"))
    from regenerate import library_names

    from nmpnn_design.tuning import DEFAULT_TIME

    rows = []
    for name in library_names():
        start = time.perf_counter()
        result = run(name, False, 64, None, DEFAULT_TIME)
        rows.append((name, time.perf_counter() - start, result.search_time, result.evaluations, result.stop,
                     result.certified))
    print(f"\n== tune SPEC with the defaults (time = {DEFAULT_TIME:g} s of search), 2 cores; target < 180 s each")
    for name, total, search, n, stop, certified in rows:
        print(f"   {name:24s} {total:6.1f} s (search {search:5.1f} s, {n:2d} evaluations, stop: {stop}, "
              f"{'certified' if certified else 'not certified'})")
    print(f"   slowest: {max(r[1] for r in rows):.1f} s")


if __name__ == "__main__":
    main()
