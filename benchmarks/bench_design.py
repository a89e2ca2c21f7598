"""Design time per plant and per stage: every built-in example, each in a fresh process.

    python benchmarks/bench_design.py [NAME ...]

For each plant (default: every built-in example, ``nmpnn-design example --list``) a fresh Python
process computes ``Design(name).report`` (every claim of the registry: assumptions, Section 3,
error dynamics, SPR, KYP, Theorem 3, the local stability of the sampled-data loop and the simulation
evidence) and reports the wall time of each stage, timed between the stage messages that
:class:`~nmpnn_design.design.Design` emits through its ``progress`` callback.  Imports are timed
apart.  Target (issue 12): under 15 s per plant on 2 cores.
"""

from __future__ import annotations

import json
import subprocess
import sys

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import nmpnn_design as nd
t_import = time.perf_counter() - t0
marks = []
design = nd.Design(sys.argv[1], progress=lambda stage, *measure: marks.append((stage, time.perf_counter())))
start = time.perf_counter()
report = design.report
end = time.perf_counter()
stages, previous = [], ("start", start)
for stage, t in marks + [("end", end)]:
    stages.append((previous[0], t - previous[1]))
    previous = (stage, t)
print(json.dumps({"import": t_import, "design": end - start, "stages": stages[1:],
                  "verdicts": [c.verdict_word for c in report.claims]}))
"""


def measure(name: str) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, name], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(names):
    from nmpnn_design.model.examples import EXAMPLES

    names = names or list(EXAMPLES)
    print(f"{'plant':28s} {'design [s]':>10s}   slowest stages")
    worst = 0.0
    for name in names:
        m = measure(name)
        worst = max(worst, m["design"])
        slow = sorted(m["stages"], key=lambda s: -s[1])[:3]
        print(f"{name:28s} {m['design']:10.2f}   " + "; ".join(f"{s} {t:.2f} s" for s, t in slow))
    print(f"\nslowest design: {worst:.2f} s (target < 15 s); imports are not included")


if __name__ == "__main__":
    main(sys.argv[1:])
