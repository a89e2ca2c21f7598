"""``nmpnn-design contraction SPEC``: decide the contraction condition (23) (Assumption 3).

Exit code 0 when the check ran, whatever the verdict; bad input (unreadable
spec, bad option) raises the package's errors, which the CLI turns into 2.
"""

from __future__ import annotations

from ...core.errors import InputError
from ...core.files import atomic_path
from ...design import Design
from ...model.contraction import (
    VALID_RANGE_MODES,
    contraction_map,
    find_valid_range,
    plot_contraction_map,
    spec_contraction_inputs,
)
from ...proofs.prover import PROOF_BOXES
from ._checks import json_option, make_parents, plot_file, positive_int, spec_source, text_stream, write_json

__all__ = ["HELP", "add_arguments", "run"]

HELP = "decide the contraction condition (23) (Assumption 3) on the spec's box"


def add_arguments(parser):
    parser.add_argument("spec", type=spec_source, help="spec TOML file, or a built-in example name (paper, paper_affine)")
    json_option(parser, "the result")
    parser.add_argument("--plot", type=plot_file, metavar="FIG.png",
                        help="save a picture of the (z1, u) slice (other axes over their whole "
                             "ranges) with proved / refuted / undecided regions shaded")
    parser.add_argument("--max-boxes", type=positive_int, default=PROOF_BOXES, metavar="N",
                        help=f"budget of each proof, in box evaluations (default {PROOF_BOXES}; a count, not "
                             "seconds, so the verdict is the same on every machine)")
    parser.add_argument("--valid-range", action="append", default=[], metavar="AXIS[:MODE]",
                        help="also find by bisection how far AXIS must shrink for (23) to hold; "
                             "MODE is lower (raise the lower bound, default), upper or symmetric; "
                             "may be repeated")


def _parse_valid_range(text: str, names) -> tuple:
    axis, _, mode = text.partition(":")
    mode = mode or "lower"
    if axis not in names:
        raise InputError(f"unknown axis {axis!r}; axes are {', '.join(names)}", "--valid-range")
    if mode not in VALID_RANGE_MODES:
        raise InputError(f"unknown mode {mode!r}; use one of {', '.join(VALID_RANGE_MODES)}", "--valid-range")
    return axis, mode


def run(args) -> int:
    design = Design(args.spec, proof_boxes=args.max_boxes)
    spec = design.spec
    b, bhat, u, box = spec_contraction_inputs(spec)
    ranges = [_parse_valid_range(t, box.names) for t in args.valid_range]
    make_parents(args.plot)
    result = design.contraction
    valid = [find_valid_range(b, bhat, u, box, axis, mode, max_boxes=2 * args.max_boxes)
             for axis, mode in ranges]
    if args.plot is not None:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        proof = contraction_map(b, bhat, u, box, ("z1", "u"))
        ax = plot_contraction_map(proof, ("z1", "u")).axes[0]
        others = ", ".join(n for n in box.names if n not in ("z1", "u"))
        ax.set_title(f"(23) for {spec.name}, b̂ = {spec.model.text.get('bhat', '')}"
                     + (f"\n({others} over their whole ranges)" if others else ""))
        ax.figure.tight_layout()
        with atomic_path(args.plot) as tmp:
            ax.figure.savefig(tmp, dpi=120)
        plt.close(ax.figure)
    out = text_stream(args)
    print(f"contraction condition (23) for {spec.name} on the box "
          + ", ".join(f"{k} ∈ [{lo:g}, {hi:g}]" for k, (lo, hi) in result.box.items()), file=out)
    print(f"  ∂b/∂u = {result.db_du}    ∂b̂/∂u = {result.dbhat_du}", file=out)
    print(f"  verdict: {result.verdict.upper()}", file=out)
    print(f"  {result.reason}", file=out)
    for label, p in (("sign  b_u·b̂_u > 0", result.sign_condition),
                     ("ratio 2|b̂_u| − |b_u| > 0", result.ratio_condition)):
        margin = "" if p.min_margin is None else f", margin ≥ {p.min_margin:.6g}"
        print(f"  {label}: {p.verdict} ({p.n_boxes} boxes, {p.elapsed_seconds:.3f} s{margin})", file=out)
    if result.contraction_bound is not None:
        print(f"  |∂Δ/∂u_ad| ≤ {result.contraction_bound:.6g} on the box (eq. 22)", file=out)
    for v in valid:
        print(f"  valid range of {v.axis} ({v.mode}): {v.reason}", file=out)
    if args.plot is not None:
        print(f"  picture written to {args.plot}", file=out)
    if args.json is not None:
        write_json(args.json, {"spec": spec.name, "contraction": result.to_dict(),
                               "valid_ranges": [v.to_dict() for v in valid],
                               "plot": None if args.plot is None else str(args.plot)})
    return 0
