"""``nmpnn-design simulate SPEC --law L|L+ad|L+ad-R|all --tf T [--json OUT] [--plot FIG.png]``.

Simulates the closed loop of a spec (a TOML path or a built-in example name) with
one or all of the laws of Fig. 2 and prints one line per run (status, reason,
final and tail values).  ``--plot`` draws Fig. 2 (``all``) or the single-run
figure; ``--json`` writes every run's summary.  Exit code 0 whenever the runs
were made, whatever their status (a diverging law is a result).  Every option is
checked before the first line is printed; missing parent directories of the
``--json`` / ``--csv`` / ``--plot`` outputs are created.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from ...closed_loop.options import INTEGRATORS
from ...core.errors import InputError
from ._checks import (
    allow_large,
    gain,
    json_option,
    make_parents,
    output_prefix,
    plot_file,
    positive_float,
    spec_source,
    text_stream,
    write_json,
)

__all__ = ["HELP", "add_arguments", "run"]

HELP = "simulate the closed loop (Fig. 2 of the paper) with CVODES/IDAS"


def add_arguments(parser):
    from ...model.examples import EXAMPLES

    parser.add_argument("spec", type=spec_source, help=f"spec TOML file or built-in example name ({', '.join(EXAMPLES)})")
    parser.add_argument("--law", default=None, choices=("L", "L+ad", "L+ad-R", "all"),
                        help="control law (default: the spec's simulation.law)")
    parser.add_argument("--tf", type=positive_float, default=None,
                        help="horizon in seconds (default: the spec's simulation.t_final)")
    parser.add_argument("--x0", type=_parse_x0, default=None, metavar="NAME=VALUE,...",
                        help="initial plant state, e.g. z1=0.2,eta=0.1 (default: spec)")
    parser.add_argument("--mode", choices=("delayed", "implicit"), default=None,
                        help="feedthrough of u(t) in the delay line (default: spec)")
    parser.add_argument("--k-c", dest="k_c", type=gain, default=None,
                        help="override internal.k_c: a number or 'auto' (the printed k_c = -4 "
                             "destabilises the internal dynamics, erratum 2)")
    parser.add_argument("--rtol", type=positive_float, default=None, help="integrator relative tolerance")
    parser.add_argument("--atol", type=positive_float, default=None, help="integrator absolute tolerance")
    parser.add_argument("--integrator", choices=INTEGRATORS, default="auto",
                        help="auto (default: the compiled stepper in delayed mode, IDAS in implicit mode), "
                             "a compiled pair (dopri5, rk43, bs32), cvodes or idas")
    parser.add_argument("--jit", action="store_true",
                        help="JIT-compile CVODES' / IDAS' right-hand side (with --integrator cvodes/idas)")
    json_option(parser, "the runs' summaries")
    parser.add_argument("--csv", type=output_prefix, default=None, metavar="PREFIX",
                        help="write each run's trajectory to PREFIX_<law>.csv")
    parser.add_argument("--plot", type=plot_file, default=None, metavar="FIG.png", help="save the figure")
    allow_large(parser)


def _parse_x0(text: str) -> dict:
    """``NAME=VALUE,...`` with finite values (the names are checked against the spec in :func:`run`)."""
    out = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        if not sep:
            raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {item!r}")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {value!r}") from None
        if not math.isfinite(out[name.strip()]):
            raise argparse.ArgumentTypeError(f"must be finite, got {value!r}")
    return out


def run(args) -> int:
    from ...closed_loop.basins import classify
    from ...closed_loop.options import SimulationOptions
    from ...closed_loop.plots import plot_fig2, plot_run
    from ...controller.limits import check_size
    from ...core import format as _format
    from ...design import Design
    from ...model.examples import resolve_spec
    from ...model.spec import spec_with

    spec = resolve_spec(args.spec)
    if args.k_c is not None:
        spec = spec_with(spec, k_c=args.k_c)
    law = args.law or spec.simulation.law
    laws = ("L", "L+ad", "L+ad-R") if law == "all" else (law,)
    x0 = dict(spec.simulation.x0)
    unknown = sorted(set(args.x0 or ()) - set(x0))
    if unknown:
        raise InputError(f"unknown state {', '.join(unknown)}; the states are {', '.join(x0)}", "--x0")
    x0.update(args.x0 or {})
    t_final = spec.simulation.t_final if args.tf is None else args.tf
    check_size(spec, simulations=len(laws), t_final=t_final, override=args.allow_large)     # before any work
    make_parents(None if args.json == "-" else args.json, args.plot, args.csv)
    opts = {k: v for k, v in (("rtol", args.rtol), ("atol", args.atol)) if v is not None}
    options = SimulationOptions(jit=args.jit, integrator=args.integrator, **opts)
    design = Design(spec, allow_large=args.allow_large)
    sim = design.simulator(args.mode, options)
    out = text_stream(args)
    kc_text = _format.kc(spec.internal.k_c, design.internal.k_c, source=design.internal.kc_choice.source)
    print(f"simulate {spec.name}: x0 = {_format.point(x0)}, t_final = {t_final:g} s, mode = {sim.mode}, "
          f"{kc_text} (integrators built in {sim.construction_time:.2f} s)", file=out)
    results = {}
    for name in laws:
        res = sim.run(x0, name, t_final)
        results[name] = res
        final = float(res.y[-1]) if len(res.y) else float("nan")
        tail = np.abs(res.y[-max(1, len(res.y) // 10):]) if len(res.y) else np.array([np.nan])
        print(f"  {name:7s} {classify(res):9s} {res.status:12s} t_stop = {res.t_stop:7.3f} s  "
              f"final y = {final:+.4g}  tail max|y| = {float(np.max(tail)):.4g}  "
              f"({res.wall_time:.2f} s)  {res.reason}", file=out)
        if args.csv is not None:
            res.to_csv(f"{args.csv}_{name}.csv")
    if args.json is not None:
        payload = {"spec": spec.name, "x0": x0, "t_final": t_final, "mode": sim.mode,
                   "k_c": design.internal.k_c, "k_c_spec": spec.internal.k_c,
                   "runs": {name: dict(r.to_dict(), verdict=classify(r)) for name, r in results.items()}}
        write_json(args.json, payload)
        if args.json != "-":
            print(f"summary written to {args.json}", file=out)
    if args.plot is not None:
        fig = plot_fig2(results, title=f"{spec.name}: x0 = {_format.point(x0, 4)}, {kc_text}, {sim.mode} mode") \
            if len(results) > 1 else plot_run(next(iter(results.values())))
        fig.savefig(args.plot, dpi=120)
        print(f"figure written to {args.plot}", file=out)
    out.flush()
    return 0
