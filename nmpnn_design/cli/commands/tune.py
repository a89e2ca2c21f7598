"""``nmpnn-design tune SPEC -o TUNED.toml``: search for the best certified design of a spec
(:func:`nmpnn_design.tuning.tune`) and write the tuned spec, its certificate, a before/after figure and
the search's record.

Exit 0 when the search ran: a tuned design was found and certified (``--robust``: a law beyond the paper with its
closed-loop verdict holding, :attr:`~nmpnn_design.tuning.TuneResult.verified`), or no candidate was feasible (a
verdict: the claims no candidate met are printed, nothing is written to ``-o``); 1 when the tuned design
is not certified (its certificate does not re-verify, or a required claim no longer holds in it).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ...core.errors import InputError
from ...core.files import write_text
from ...tuning import DEFAULT_TIME, MIN_POPULATION, PARAMETERS, check_range
from ..exit_codes import EXIT_OK, EXIT_WRONG
from ._checks import (
    _fail,
    grid_points,
    make_parents,
    nonnegative_float,
    nonnegative_int,
    output_file,
    plot_file,
    positive_int,
    quiet,
    spec_source,
)

__all__ = ["HELP", "add_arguments", "run"]

HELP = ("search the design choices (gains, filters, adaptation rates, optionally the box) for the certified "
        "design whose u_L + u_ad - u_R basin is largest")


def _names(text: str) -> list:
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in PARAMETERS]
    if not names or unknown:
        _fail(f"unknown tunable parameter(s) {', '.join(unknown) or text!r}; known: {', '.join(PARAMETERS)}")
    return names


def _range(text: str) -> tuple:
    name, _, span = text.partition("=")
    name, (lo, _, hi) = name.strip(), span.partition(":")
    if name not in PARAMETERS or not lo or not hi:
        _fail(f"expected NAME=LOWER:UPPER with NAME one of {', '.join(PARAMETERS)}, got {text!r}")
    try:
        return name, check_range(name, nonnegative_float(lo), nonnegative_float(hi))
    except argparse.ArgumentTypeError as exc:
        _fail(f"{text!r}: {exc}")
    except InputError as exc:
        _fail(f"{text!r}: {exc.message}")


def _population(text: str) -> int:
    value = positive_int(text)
    if value < MIN_POPULATION:
        _fail(f"differential evolution needs a population of at least {MIN_POPULATION}, got {value}")
    return value


def sibling(path, suffix: str):
    """``DIR/NAME<suffix>`` for ``-o DIR/NAME.toml`` (only a final ``.toml`` is dropped: ``a.b.toml`` → ``a.b.json``)."""
    name = path.name[:-len(".toml")] if path.name.endswith(".toml") else path.name
    return path.with_name(name + suffix)


def add_arguments(parser):
    parser.add_argument("spec", type=spec_source, help="spec file (TOML) or a built-in example name")
    parser.add_argument("-o", "--output", type=output_file, required=True,
                        help="tuned spec (TOML) to write; the certificate, figure and record go next to it "
                             "(TUNED.json, TUNED.png, TUNED.tune.json) unless given")
    parser.add_argument("--certificate", type=output_file, default=None, help="certificate JSON of the tuned design")
    parser.add_argument("--figure", type=plot_file, default=None, help="before/after figure (basins and Fig. 2)")
    parser.add_argument("--record", type=output_file, default=None,
                        help="JSON record of the search (its stop, times, the number of evaluations, the best feasible "
                             "fraction after each evaluation, the before/best candidates, how close an infeasible "
                             "search came)")
    parser.add_argument("--parameters", type=_names, default=None,
                        help="comma-separated parameters to search (default: all that apply): " + ", ".join(PARAMETERS))
    parser.add_argument("--range", type=_range, action="append", default=[], metavar="NAME=LO:HI",
                        help="search range of a parameter (repeatable; default: nmpnn_design.tuning.PARAMETERS)")
    parser.add_argument("--allow-box", action="store_true",
                        help="also shrink the operating box (z1 and eta ranges; the u-range is kept)")
    parser.add_argument("--robust", action="store_true",
                        help="also search the adaptive law (robust_law: the paper's (47), sigma- or e-modification, and "
                             "its constant): beyond the paper, such a design is feasible on the toolbox's own "
                             "closed-loop verdict (docs/robust-adaptation.md)")
    parser.add_argument("--budget", type=positive_int, default=64, help="evaluations of the search (default 64)")
    parser.add_argument("--population", type=_population, default=None,
                        help="population of differential evolution (default max(8, parameters))")
    parser.add_argument("--time", type=nonnegative_float, default=DEFAULT_TIME, metavar="SECONDS",
                        help=f"wall-clock seconds of the search, then the best candidate so far is finished and "
                             f"written (default {DEFAULT_TIME:g}: tune stays under 3 minutes on 2 cores on every "
                             f"library plant; 0: no limit, the budget alone)")
    parser.add_argument("--points", type=grid_points, default=8,
                        help="grid points per axis of the basin during the search (default 8)")
    parser.add_argument("--final-points", type=grid_points, default=20,
                        help="grid points per axis of the before/after comparison (default 20)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the search (default 0)")
    parser.add_argument("--workers", type=positive_int, default=None,
                        help="evaluation processes (default: the CPUs; 1: in this process)")
    parser.add_argument("--dask", metavar="ADDRESS", default=None,
                        help="evaluate on a running Dask cluster (scheduler address, e.g. tcp://host:8786)")
    quiet(parser)


def run(args) -> int:
    from ...model.examples import resolve_spec
    from ...tuning import tune

    spec = resolve_spec(args.spec)
    out = args.output
    certificate = args.certificate or sibling(out, ".json")
    figure = args.figure or sibling(out, ".png")
    record = args.record or sibling(out, ".tune.json")
    paths = {"--output": out, "--certificate": certificate, "--figure": figure, "--record": record}
    resolved = [p.resolve() for p in paths.values()]
    if len(set(resolved)) < len(resolved):
        raise InputError(f"the outputs must be four different files, got {', '.join(f'{k} {v}' for k, v in paths.items())}",
                         "--output")
    parameters = args.parameters
    if args.range:
        from ...tuning import tunable_parameters

        names = parameters or list(tunable_parameters(spec, allow_box=args.allow_box, robust=args.robust))
        ranges = dict(args.range)
        missing = [n for n in ranges if n not in names]
        if missing:
            raise InputError(f"--range given for {', '.join(missing)}, which is not searched", "--range")
        parameters = {n: ranges.get(n, (PARAMETERS[n].lower, PARAMETERS[n].upper)) for n in names}
    executor = _dask_executor(args.dask) if args.dask else None
    result = tune(spec, parameters=parameters, allow_box=args.allow_box, robust=args.robust, budget=args.budget,
                  population=args.population, time=args.time or None, points=args.points,
                  final_points=args.final_points, executor=executor, workers=args.workers, seed=args.seed,
                  progress=not args.quiet)
    print(result.summary())
    make_parents(out, certificate, figure, record)
    write_text(record, json.dumps(result.to_dict(), indent=1, default=str))
    print(f"\nrecord of the search written to {record}")
    if result.figures:
        result.plot(figure)
        print(f"figure written to {figure}")
    if result.best is None:
        print("no feasible design: nothing written to " + str(out), file=sys.stderr)
        if result.best_infeasible is not None:
            closest = result.write_infeasible_spec(infeasible_path(out))
            print(f"the closest infeasible candidate (NOT CERTIFIED) written to {closest}")
        return EXIT_OK
    result.write_spec(out)
    from ...claims.certificate import write_certificate

    write_certificate(result.certificate, certificate)
    print(f"tuned spec written to {out}\ncertificate written to {certificate}")
    if result.verified and not result.certified:
        print("the tuned design's law is beyond the paper: Theorems 2 and 3 are not concluded, its closed-loop verdict "
              "holds on the toolbox's own claims (docs/robust-adaptation.md)")
    elif not result.verified:
        print("the tuned design is NOT certified: see the certificate (nmpnn-design verify)", file=sys.stderr)
    return EXIT_OK if result.verified else EXIT_WRONG


def _dask_executor(address: str):
    try:
        from distributed import Client
    except ImportError:
        raise InputError("needs the dask extra: pip install 'nmpnn-design[dask]'", "--dask") from None
    try:
        return Client(address, timeout=30).get_executor()
    except Exception as exc:    # a malformed address (ValueError), no scheduler there (OSError, TimeoutError)
        raise InputError(f"cannot connect to the Dask scheduler {address!r}: {type(exc).__name__}: {exc}",
                         "--dask") from None


def infeasible_path(out: Path) -> Path:
    """Where the closest infeasible candidate goes beside the tuned spec's path: ``TUNED.toml`` →
    ``TUNED.infeasible.toml``."""
    out = Path(out)
    return out.with_name((out.stem if out.suffix == ".toml" else out.name) + ".infeasible.toml")

