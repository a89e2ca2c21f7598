"""``nmpnn-design design SPEC.toml -o CERT.json``: every design step and check, as a certificate."""

from __future__ import annotations

from ...design import Design
from ._checks import allow_large, output_file, quiet, spec_source

__all__ = ["HELP", "add_arguments", "run"]

HELP = "run every design step and check of a spec and write a certificate"


def add_arguments(parser):
    parser.add_argument("spec", type=spec_source, help="spec file (TOML) or a built-in example name")
    parser.add_argument("-o", "--output", type=output_file, required=True,
                        help="certificate JSON to write (missing parent directories are created)")
    allow_large(parser)
    quiet(parser)


def run(args) -> int:
    design = Design(args.spec, progress=not args.quiet, allow_large=args.allow_large)
    path = design.write_certificate(args.output)
    print(design.report.table())
    print(f"\ncertificate written to {path}")
    return 0
