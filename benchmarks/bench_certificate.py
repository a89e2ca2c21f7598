"""Certificates: design time, size of the stored proofs, and time of ``verify`` (replay, no search).

    python benchmarks/bench_certificate.py

For every built-in example, and for the committed certificates in ``certificates/``: the time to
compute every claim (``Design(...).certificate()``), the certificate's JSON size, each stored
branch-and-bound proof (leaves, JSON bytes), and the time of ``verify_certificate`` (every proof
replayed leaf by leaf): the first call in the process, and the median of five more.
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import nmpnn_design as nd
from nmpnn_design.proofs.cover import CoverProof

ROOT = Path(__file__).resolve().parents[1]


def verify_seconds(cert: dict, runs: int = 5) -> tuple:
    """(first, median of the rest): the first run re-solves the Section 3 LP and LMI (and the k_c =
    "auto" rule), which later runs of the same design reuse within the process."""
    times = []
    for _ in range(runs + 1):
        t0 = time.perf_counter()
        report = nd.verify_certificate(cert)
        times.append(time.perf_counter() - t0)
        assert report.passed, report.table()
    return times[0], statistics.median(times[1:])


def proofs(cert: dict) -> list:
    rows = []
    for claim in cert["claims"]:
        for name, stored in claim["proofs"].items():
            rows.append((f"{claim['key']}:{name}", CoverProof.from_dict(stored).n_leaves,
                         len(json.dumps(stored))))
    return rows


def report(label: str, cert: dict, design_seconds=None):
    size = len(json.dumps(cert))
    rows = proofs(cert)
    head = f"{label:28s} certificate {size / 1024:7.1f} kB"
    if design_seconds is not None:
        head += f", design {design_seconds:6.2f} s"
    first, again = verify_seconds(cert)
    print(head + f", verify {first * 1e3:7.1f} ms first, {again * 1e3:6.1f} ms again (median of 5)")
    for name, leaves, nbytes in rows:
        print(f"    proof {name:42s} {leaves:7d} leaves {nbytes / 1024:8.1f} kB")
    print(f"    stored proofs in all: {sum(r[1] for r in rows)} leaves, "
          f"{sum(r[2] for r in rows) / 1024:.1f} kB")


def main():
    for name in nd.EXAMPLES:
        t0 = time.perf_counter()
        cert = nd.Design(name).certificate()
        report(f"example {name}", json.loads(json.dumps(cert)), time.perf_counter() - t0)
    for path in sorted((ROOT / "certificates").glob("*.json")):
        report(f"committed {path.name}", nd.load_certificate(path))


if __name__ == "__main__":
    main()
