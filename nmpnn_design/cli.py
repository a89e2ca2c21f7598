"""Command-line interface ``nmpnn-design``.

Each subcommand lives in ``nmpnn_design/commands/<name>.py`` and exposes
``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.

Exit codes (:data:`EXIT_CODES`): 0 the command ran (whatever the verdict, except ``verify``
and ``example``), 1 the certificate is wrong (``verify``; ``example`` when its fresh certificate
does not re-verify), 2 bad input or an unreadable file, 3 an internal error of the toolbox (a
bug: please report it with the message).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback
from typing import Optional, Sequence

from . import __version__
from .errors import NmpnnError

__all__ = ["EXIT_CODES", "COMMANDS", "build_parser", "main"]

#: Exit codes of ``nmpnn-design``, one meaning each.
EXIT_CODES = {0: "success", 1: "the certificate is wrong", 2: "bad input or usage", 3: "internal error"}
EXIT_OK, EXIT_WRONG, EXIT_INPUT, EXIT_INTERNAL = 0, 1, 2, 3

#: Subcommands in the order shown by ``--help``.
COMMANDS = {
    "example": "run a built-in example end to end (the main job)",
    "design": "run every design and check of a spec and write a certificate",
    "verify": "re-verify a certificate without trusting it",
    "spr": "exact SPR test and KYP certificate of a transfer function or a design",
    "contraction": "decide the contraction condition (23) on the spec's box",
    "simulate": "simulate the closed loop (Fig. 2 of the paper)",
    "export": "export the controller as .casadi files and C code",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nmpnn-design",
        description="Design and verify adaptive NN output-feedback controllers for uncertain "
                    "non-minimum-phase nonlinear systems.")
    parser.add_argument("--version", action="version", version=f"nmpnn-design {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in COMMANDS.items():
        module = importlib.import_module(f"nmpnn_design.commands.{name}")
        p = sub.add_parser(name, help=help_text, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(handler=module.run)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point; returns the exit code (``sys.exit(main())`` in the script)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return EXIT_INPUT
    try:
        return int(args.handler(args))
    except NmpnnError as exc:
        print(f"nmpnn-design {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except Exception as exc:                       # a bug: say so, with where, and a distinct code
        where = traceback.extract_tb(exc.__traceback__)[-1]
        print(f"nmpnn-design {args.command}: internal error: {type(exc).__name__}: {exc} "
              f"({where.filename}:{where.lineno}); please report it", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
