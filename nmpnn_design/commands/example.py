"""``nmpnn-design example NAME --out DIR``: the main job on a built-in example."""

from __future__ import annotations

import sys
from pathlib import Path

from ..design import run_design, write_report
from ..examples import EXAMPLES, load_example

HELP = "run a built-in example (paper, paper_affine) end to end and print the verdict table"


def add_arguments(parser):
    parser.add_argument("name", choices=EXAMPLES, help="built-in example")
    parser.add_argument("--out", type=Path, default=Path("nmpnn-out"),
                        help="output directory (default: ./nmpnn-out)")


def run(args) -> int:
    spec = load_example(args.name)
    report = run_design(spec, progress=lambda s: print(f"[{s}]", file=sys.stderr))
    path = write_report(report, args.out / f"{args.name}_report.json")
    print(f"example {args.name}: {spec.description}")
    print(report.table())
    print(f"\nreport written to {path}")
    return 0
