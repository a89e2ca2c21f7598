"""Command-line interface ``nmpnn-design``.

Each subcommand lives in ``nmpnn_design/commands/<name>.py`` and exposes
``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.
Exit codes: 0 the command ran (whatever the verdict, except ``verify``),
1 a verification failed, 2 bad input or unreadable file, 3 not built yet.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Optional, Sequence

from . import __version__
from .errors import NmpnnError

#: Subcommands in the order shown by ``--help``, with the issue that builds them.
COMMANDS = {
    "example": "run a built-in example end to end (the main job)",
    "design": "run every design and check of a spec and write a certificate",
    "verify": "re-verify a certificate without trusting it",
    "spr": "exact SPR test and KYP certificate of a transfer function or a design",
    "contraction": "decide the contraction condition (23) on the spec's box",
    "simulate": "simulate the closed loop (Fig. 2 of the paper)",
    "export": "export the controller as .casadi files and C code",
}

NOT_BUILT = 3


def _load(name: str):
    try:
        return importlib.import_module(f"nmpnn_design.commands.{name}")
    except ModuleNotFoundError as exc:
        if exc.name == f"nmpnn_design.commands.{name}":
            return None
        raise


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nmpnn-design",
        description="Design and verify adaptive NN output-feedback controllers for uncertain "
                    "non-minimum-phase nonlinear systems.")
    parser.add_argument("--version", action="version", version=f"nmpnn-design {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in COMMANDS.items():
        module = _load(name)
        if module is None:
            p = sub.add_parser(name, help=f"{help_text} [not built yet]",
                               description=f"{help_text}. Not built yet.")
            p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
            p.set_defaults(handler=_not_built, command_name=name)
        else:
            p = sub.add_parser(name, help=module.HELP, description=module.HELP)
            module.add_arguments(p)
            p.set_defaults(handler=module.run)
    return parser


def _not_built(args) -> int:
    print(f"nmpnn-design {args.command_name}: not built yet in this version", file=sys.stderr)
    return NOT_BUILT


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point; returns the exit code (``sys.exit(main())`` in the script)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    try:
        return int(args.handler(args))
    except NmpnnError as exc:
        print(f"nmpnn-design {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
