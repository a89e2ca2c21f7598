"""Command-line interface ``nmpnn-design``.

Each subcommand lives in ``nmpnn_design/cli/commands/<name>.py`` and exposes
``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.

Exit codes (:data:`~nmpnn_design.cli.exit_codes.EXIT_CODES`, one meaning each; the README's table is
:func:`~nmpnn_design.cli.exit_codes.exit_code_table`; re-exported here).  Every option and path is checked while the arguments are parsed
(:mod:`nmpnn_design.cli.commands._checks`), before any work; a bad one ends the command with
code 2 and one line naming it, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback
from typing import Optional, Sequence

from ..core import interrupt
from ..core.errors import NmpnnError
from ..core.version import __version__
from .exit_codes import EXIT_CODES, EXIT_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_OK, EXIT_WRONG, exit_code_table

__all__ = ["EXIT_CODES", "EXIT_OK", "EXIT_WRONG", "EXIT_INPUT", "EXIT_INTERNAL", "EXIT_INTERRUPTED", "COMMANDS",
           "exit_code_table", "build_parser", "main"]

#: Subcommands in the order shown by ``--help``.
COMMANDS = {
    "example": "run the main job on a built-in example or a spec file",
    "design": "run every design and check of a spec and write a certificate",
    "verify": "re-verify a certificate without trusting it",
    "spr": "exact SPR test and KYP certificate of a transfer function or a design",
    "contraction": "decide the contraction condition (23) on the spec's box",
    "simulate": "simulate the closed loop (Fig. 2 of the paper)",
    "export": "export the controller as .casadi files and C code",
    "tune": "search for the certified design with the largest basin (writes the tuned spec)",
}


class _Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line (exit code 2, no usage dump)."""

    def _get_values(self, action, arg_strings):
        # argparse drops the value of ``--tf=--`` and then skips the option's type check
        if arg_strings == ["--"] and action.nargs is None and action.option_strings:
            self.error(f"argument {'/'.join(action.option_strings)}: expected one argument, got '--'")
        return super()._get_values(action, arg_strings)

    def error(self, message):
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(command: Optional[str] = None) -> argparse.ArgumentParser:
    """The parser of ``nmpnn-design``; only ``command``'s module is imported and its arguments added (every
    command is listed, with its one-line help from :data:`COMMANDS`), so that ``nmpnn-design --help`` and
    ``nmpnn-design COMMAND --help`` load only what that command's arguments need."""
    parser = _Parser(
        prog="nmpnn-design",
        description="Design and verify adaptive NN output-feedback controllers for uncertain "
                    "non-minimum-phase nonlinear systems.")
    parser.add_argument("--version", action="version", version=f"nmpnn-design {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in COMMANDS.items():
        if name != command:
            sub.add_parser(name, help=help_text)
            continue
        module = importlib.import_module(f"nmpnn_design.cli.commands.{name}")
        p = sub.add_parser(name, help=help_text, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(handler=module.run)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point; returns the exit code (``sys.exit(main())`` in the script): 0 also after
    ``--help`` / ``--version``, 2 for a usage error (printed by the parser)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(next((arg for arg in argv if not arg.startswith("-")), None))
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:                       # --help, --version, or a usage error
        return EXIT_OK if exc.code is None else int(exc.code)
    if not getattr(args, "handler", None):
        parser.print_help()
        return EXIT_INPUT
    try:
        with interrupt.catching():
            code = int(args.handler(args))
            interrupt.check()               # a SIGINT a native library swallowed still interrupts the command
            return code
    except KeyboardInterrupt:
        return _interrupted(args)
    except Exception as exc:
        if interrupt.interrupted():                # a SIGINT a library turned into an error of its own
            return _interrupted(args)
        return _failed(args, exc)


def _interrupted(args) -> int:
    print(f"\nnmpnn-design {args.command}: interrupted", file=sys.stderr)     # (a progress bar may hold the line)
    return EXIT_INTERRUPTED


def _failed(args, exc: Exception) -> int:
    """The exit code and one message of a command that raised ``exc``."""
    if isinstance(exc, NmpnnError):
        print(f"nmpnn-design {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    if isinstance(exc, OSError):                   # a full disk, a folder removed meanwhile: the path, no traceback
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"nmpnn-design {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_INPUT
    where = traceback.extract_tb(exc.__traceback__)[-1]      # a bug: say so, with where, and a distinct code
    print(f"nmpnn-design {args.command}: internal error: {type(exc).__name__}: {exc} "
          f"({where.filename}:{where.lineno}); please report it", file=sys.stderr)
    return EXIT_INTERNAL
