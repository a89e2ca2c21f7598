"""``nmpnn-design spr``: exact SPR test and KYP certificate (Section 4.2, eqs. 27-34).

Two forms:

* ``nmpnn-design spr --num "b0 b1 ..." --den "a0 a1 ..." [--json]`` -- one
  transfer function (coefficients highest power first, separated by spaces or commas;
  each an integer, a decimal or an exact rational ``p/q``, all kept exact: ``0.1`` is 1/10).
* ``nmpnn-design spr SPEC [--synthesize] [--json]`` -- a design spec (TOML file
  or a built-in example name such as ``paper``): the error dynamics of Section
  4.2 with all their checks, the exact SPR test of Gbar = G T and the KYP
  certificate (33)-(34); ``--synthesize`` adds the SPR synthesis of N_ad, T.

Exit code 0 whenever the analysis ran (whatever the verdict), 2 on bad input.
JSON is strict: non-finite numbers (e.g. a margin of -inf for a repeated pole on
the imaginary axis) are written as the strings "inf" / "-inf".
"""

from __future__ import annotations

import re

from ...core.errors import InputError
from ._checks import (
    coefficients,
    json_option,
    make_parents,
    plot_file,
    positive_float,
    spec_source,
    text_stream,
    write_json,
)

__all__ = ["HELP", "add_arguments", "run"]

HELP = "exact SPR test and KYP certificate of a transfer function or of a design spec"


def add_arguments(parser) -> None:
    parser.add_argument("spec", nargs="?", default=None, type=spec_source,
                        help="design spec (TOML) or built-in example name (e.g. paper)")
    parser.add_argument("--num", type=coefficients,
                        help='numerator coefficients, highest power first; integers, decimals or '
                             'rationals p/q: "1 2", "1/3 0.5"')
    parser.add_argument("--den", type=coefficients,
                        help='denominator coefficients, highest power first: "1 4 3"')
    json_option(parser, "the results")
    parser.add_argument("--omega-ref", type=positive_float, default=1.0,
                        help="reference frequency of the SPR margin weight (rad/s, default 1)")
    parser.add_argument("--synthesize", action="store_true",
                        help="with SPEC: also synthesise N_ad, T for the largest SPR margin")
    parser.add_argument("--plot", type=plot_file, metavar="PNG",
                        help="save Re G(jw) (and Nyquist, *_nyquist.png) plots to this file")


def _save_plots(G, res, path) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ...error_dynamics.spr.plots import plot_nyquist, plot_real_part

    make_parents(path)
    path, out = str(path), []
    for fig, target in ((plot_real_part(G, result=res), path),
                        (plot_nyquist(G, result=res),
                         re.sub(r"(\.\w+)?$", r"_nyquist\1", path, count=1))):
        fig.savefig(target, dpi=120, bbox_inches="tight")
        plt.close(fig.figure)
        out.append(target)
    return out


def run(args) -> int:
    from ...error_dynamics.spr.decision import spr_test
    from ...error_dynamics.spr.kyp import kyp_certificate
    from ...error_dynamics.spr.synthesis import synthesize_spr

    if args.spec is not None and (args.num is not None or args.den is not None):
        raise InputError("give either SPEC or --num/--den, not both", "spec")
    if args.spec is None:
        if args.num is None or args.den is None:
            raise InputError("give SPEC, or both --num and --den", "num")
        res = spr_test(args.num, args.den, omega_ref=args.omega_ref)
        kyp = kyp_certificate(res.G, frequency=res)
        plots = _save_plots(res.G, res, args.plot) if args.plot else []
        out = text_stream(args)
        print(res.summary(), file=out)
        print(kyp.summary(), file=out)
        for p in plots:
            print(f"plot written to {p}", file=out)
        if args.json is not None:
            write_json(args.json, {"spr": res.to_dict(), "kyp": kyp.to_dict(), "plots": plots})
        return 0

    from ...design import Design

    design = Design(args.spec)
    spec, ed = design.spec, design.error_dynamics
    if args.omega_ref == 1.0:                       # the design's own test (default weight)
        res, kyp = design.spr, design.kyp
    else:
        res = spr_test(ed.Gbar, omega_ref=args.omega_ref)
        kyp = kyp_certificate(res.G, frequency=res)
    synth = None
    if args.synthesize:
        lin = spec.linear
        synth = synthesize_spr(ed.r, (lin.N_L, lin.D_L), lin.D_ad, dc_gain=ed.gad_dc,
                               T_degree=max(ed.r - 1, 0), omega_ref=args.omega_ref)
    plots = _save_plots(res.G, res, args.plot) if args.plot else []
    from ...error_dynamics.passivity import passivity_indices

    indices = passivity_indices(ed.Gbar)
    out = text_stream(args)
    print(f"spec: {args.spec}", file=out)
    print(ed.summary(), file=out)
    print("-- exact SPR test of Gbar = G T (eq. 31)", file=out)
    print(res.summary(), file=out)
    print("-- passivity indices of Gbar (exact critical points)", file=out)
    print("\n".join(indices.summary().splitlines()[1:]), file=out)
    print(kyp.summary(), file=out)
    if synth is not None:
        print("-- SPR synthesis (N_ad, T)", file=out)
        print(synth.summary(), file=out)
    for p in plots:
        print(f"plot written to {p}", file=out)
    if args.json is not None:
        write_json(args.json, {"spr": res.to_dict(), "kyp": kyp.to_dict(), "passivity": indices.to_dict(),
                               "error_dynamics": ed.to_dict(), "checks": ed.checks(),
                               "synthesis": None if synth is None else synth.to_dict(), "plots": plots})
    return 0
