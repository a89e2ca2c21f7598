"""``nmpnn-design export SPEC --out DIR``: the controller as .casadi files, C code, README, test vectors.

SPEC is a TOML file or a built-in example name (``paper``).  The reference
y_d(η) comes from the internal design of the spec (Section 3).  A design that is not
certified (a hypothesis or conclusion of the paper's theorems does not hold) is refused unless
``--allow-uncertified``; its files then say NOT CERTIFIED with the failing claims.  Exit code 0
when the files were written, 2 on bad input or a refused uncertified design.
"""

from __future__ import annotations

from ...model.spec import FEEDTHROUGH_MODES
from ._checks import allow_large, nonnegative_int, output_directory, positive_int, spec_source

__all__ = ["HELP", "add_arguments", "run"]

HELP = ("export the controller as .casadi files, C code with header, a standalone C driver, MATLAB MEX and "
        "Simulink S-function sources, README and test vectors")


def add_arguments(parser) -> None:
    parser.add_argument("spec", type=spec_source,
                        help="design spec (TOML) or built-in example name (e.g. paper)")
    parser.add_argument("--out", type=output_directory, required=True,
                        help="output directory (created with its parents if missing)")
    parser.add_argument("--mode", choices=FEEDTHROUGH_MODES, default=None,
                        help="feedthrough mode of the continuous controller (default: the spec's)")
    parser.add_argument("--vectors", type=positive_int, default=8,
                        help="random test vectors per Function (default 8)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the test vectors")
    for target, what in (("driver", "standalone C driver"), ("mex", "MATLAB MEX source"),
                         ("sfunction", "Simulink S-function sources")):
        parser.add_argument(f"--no-{target}", dest=target, action="store_false", help=f"do not write the {what}")
    parser.add_argument("--allow-uncertified", action="store_true",
                        help="export a design whose hypotheses or conclusions do not all hold (for study: every "
                             "file then says NOT CERTIFIED with the failing claims); refused without it (exit 2)")
    allow_large(parser)


def run(args) -> int:
    from ...design import Design

    design = Design(args.spec, allow_large=args.allow_large)
    controller = design.controller(args.mode)
    result = design.export(args.out, mode=args.mode, n_vectors=args.vectors, seed=args.seed, driver=args.driver,
                           mex=args.mex, sfunction=args.sfunction, allow_uncertified=args.allow_uncertified)
    print(design.certification.summary())
    print(f"exported controller of {design.spec.name!r} ({controller.mode} mode, {controller.n_xc} states, "
          f"b̂⁻¹ by {controller.inverse_method}) to {result.directory}")
    for role, path in result.files.items():
        print(f"  {role:16s} {path}")
    for name, reason in result.skipped_c.items():
        print(f"  note: {name} has no C code: {reason}")
    return 0
