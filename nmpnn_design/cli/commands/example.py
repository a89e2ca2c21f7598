"""``nmpnn-design example SPEC --out DIR``: the main job (:func:`nmpnn_design.pipeline.run_main_job`) on a built-in
example or on any spec file (one command for both: a name of the library or a TOML path, as every command's SPEC);
``nmpnn-design example --list``: the built-in examples with their relative degree, number of internal states,
affinity in u and source."""

from __future__ import annotations

from ...closed_loop.options import INTEGRATORS
from ...core.errors import InputError
from ...core.format import table
from ...design import Design
from ...model.examples import EXAMPLES, example_summaries, resolve_spec
from ...pipeline import run_main_job
from ..exit_codes import EXIT_OK, EXIT_WRONG
from ._checks import allow_large, grid_points, output_directory, positive_float, quiet

__all__ = ["HELP", "add_arguments", "run"]

HELP = "run the main job on a built-in example or a spec file: certificate, Fig. 2, basins, exported controller"


def add_arguments(parser):
    parser.add_argument("name", nargs="?", metavar="SPEC",
                        help=f"a built-in example ({', '.join(EXAMPLES)}; see --list) or a spec TOML file")
    parser.add_argument("--list", action="store_true",
                        help="list the built-in examples (name, r, dim eta, affine in u, source) and exit")
    parser.add_argument("--out", type=output_directory, default="nmpnn-out",
                        help="output directory, created with its parents if missing (default: ./nmpnn-out)")
    parser.add_argument("--basin-points", type=grid_points, default=20,
                        help="grid points per axis (≥ 2) of the (z1, eta) basin sweep (default 20: 400 runs per law)")
    parser.add_argument("--tf", type=positive_float, default=None, help="horizon of Fig. 2 and the basins (s)")
    parser.add_argument("--integrator", choices=INTEGRATORS, default="auto",
                        help="integrator of Fig. 2 and the basin sweep (default auto: the compiled stepper, "
                             "cached per design; cvodes = SUNDIALS, interpreted)")
    allow_large(parser)
    quiet(parser)


def run(args) -> int:
    if args.list:
        print(table(("name", "r", "dim eta", "affine in u", "description (source)"),
                    [(s.name, s.r, s.n_eta, "yes" if s.affine else "no", s.description)
                     for s in example_summaries()]))
        return EXIT_OK
    if args.name is None:
        raise InputError("give a built-in example's name or a spec file, or --list to see the examples", "SPEC")

    design = Design(resolve_spec(args.name), progress=not args.quiet, allow_large=args.allow_large)
    result = run_main_job(design, args.out, basin_points=args.basin_points, t_final=args.tf,
                          integrator=args.integrator, progress=not args.quiet)
    print(result.summary())
    return EXIT_OK if result.verification.passed else EXIT_WRONG

