"""Argument checks of the CLI, run by ``argparse`` while it parses (so before any work).

Each function is an ``argparse`` ``type=``: it returns the cleaned value or raises
:class:`argparse.ArgumentTypeError` with a message that the parser prints on one line
after the option's name (exit code 2, :data:`nmpnn_design.cli.exit_codes.EXIT_INPUT`).

Output paths: missing parent directories are created (``mkdir -p``) just before the
command writes (:func:`make_parents`); what is checked here is that they *can* be: the
nearest existing ancestor must be a directory in which a file can be created (probed with
an anonymous temporary file, so that the check also holds for root and for pseudo file
systems such as ``/proc``), the path itself must not be a directory (for a file) or a
file (for a directory), nor a dangling or looping symbolic link.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import tempfile
from fractions import Fraction
from pathlib import Path

from ...core.errors import InputError
from ...core.validate import MAX_MAGNITUDE, OVERRIDE_FLAG, bounded_coefficients

__all__ = ["positive_float", "nonnegative_float", "positive_int", "nonnegative_int", "grid_points", "coefficients",
           "gain", "spec_source", "input_file", "output_file", "output_prefix", "output_directory",
           "plot_file", "plot_formats", "make_parents", "allow_large", "quiet"]


def _fail(message: str):
    raise argparse.ArgumentTypeError(message)


def _float(text: str, zero: bool) -> float:
    try:
        value = float(text)
    except ValueError:
        _fail(f"not a number: {text!r}")
    if not (math.isfinite(value) and (0 <= value if zero else 0 < value) and value <= MAX_MAGNITUDE):
        _fail(f"must be a {'non-negative' if zero else 'positive'} finite number at most {MAX_MAGNITUDE:g}, "
              f"got {text!r}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0 of magnitude at most :data:`~nmpnn_design.core.validate.MAX_MAGNITUDE`."""
    return _float(text, zero=False)


def nonnegative_float(text: str) -> float:
    """A finite number ≥ 0 of magnitude at most :data:`~nmpnn_design.core.validate.MAX_MAGNITUDE`."""
    return _float(text, zero=True)


def _integer(text: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        _fail(f"not an integer: {text!r}")
    if value < minimum:
        _fail(f"must be an integer ≥ {minimum}, got {value}")
    return value


def positive_int(text: str) -> int:
    """An integer ≥ 1."""
    return _integer(text, 1)


def nonnegative_int(text: str) -> int:
    """An integer ≥ 0."""
    return _integer(text, 0)


def grid_points(text: str) -> int:
    """Points per axis of a grid: an integer ≥ 2."""
    return _integer(text, 2)


def _rational(token: str) -> Fraction:
    """An integer, a decimal (``0.1`` is exactly 1/10) or an exact rational ``p/q``."""
    try:
        return Fraction(token)          # accepts 3, -2.5, 1e-3, 1/3, 7/-2 is rejected
    except ZeroDivisionError:
        _fail(f"{token!r} divides by zero")
    except ValueError:
        _fail(f"{token!r} is not an integer, a decimal or a rational p/q")


def coefficients(text: str) -> list:
    """Polynomial coefficients, highest power first, separated by spaces, commas or
    semicolons; each an integer, a decimal or an exact rational ``p/q`` (kept exact)."""
    tokens = [t for t in re.split(r"[\s,;]+", text.strip()) if t]
    if not tokens:
        _fail("empty coefficient list")
    try:
        return bounded_coefficients([_rational(t) for t in tokens], "coefficients")
    except InputError as exc:
        _fail(exc.message)


def gain(text: str):
    """``'auto'`` or a finite number of magnitude at most ``MAX_MAGNITUDE`` (``--k-c``)."""
    if text == "auto":
        return text
    try:
        value = float(text)
    except ValueError:
        _fail(f"must be a number or 'auto', got {text!r}")
    if not (math.isfinite(value) and abs(value) <= MAX_MAGNITUDE):
        _fail(f"must be a finite number of magnitude at most {MAX_MAGNITUDE:g} or 'auto', got {text!r}")
    return value


# -- paths ------------------------------------------------------------------------------------
def _path(text: str) -> Path:
    if not text or "\0" in text:
        _fail(f"not a usable path: {text!r}")
    return Path(text)


def _link_problem(p: Path):
    """Fail on a dangling or looping symbolic link (``exists()`` is False for both)."""
    if os.path.lexists(p) and not os.path.exists(p):
        _fail(f"{p} is a dangling or looping symbolic link")


def input_file(text: str) -> Path:
    """An existing regular file (its content is checked by the command's reader)."""
    p = _path(text)
    _link_problem(p)
    if p.is_dir():
        _fail(f"{p} is a directory, not a file")
    if not p.is_file():
        _fail(f"{p} does not exist" if not os.path.lexists(p) else f"{p} is not a regular file")
    if not os.access(p, os.R_OK):
        _fail(f"{p} is not readable")
    return p


def spec_source(text: str) -> str:
    """A built-in example name (when no such file exists) or a readable spec file."""
    from ...model.examples import EXAMPLES

    if text in EXAMPLES and not os.path.lexists(text):
        return text
    try:
        input_file(text)
    except argparse.ArgumentTypeError as exc:
        _fail(f"{exc} (and it is not a built-in example: {', '.join(EXAMPLES)})")
    return text


def _writable_directory(directory: Path, target: Path):
    """``directory`` is a directory in which a file can be created, probed with an anonymous
    temporary file (``os.access`` says yes to root, and to ``/proc``)."""
    _link_problem(directory)
    if not directory.is_dir():
        _fail(f"cannot create {target}: {directory} is not a directory")
    try:
        with tempfile.TemporaryFile(dir=directory):
            pass
    except OSError as exc:
        _fail(f"cannot write {target}: no file can be created in {directory} ({exc.strerror})")


def _creatable(p: Path):
    """The nearest existing ancestor of ``p`` is a directory in which a file can be created."""
    parent = p.absolute().parent
    while not os.path.lexists(parent):
        parent = parent.parent
    _writable_directory(parent, p)


def output_file(text: str) -> Path:
    """A file to write: not a directory, and creatable (missing parents are made later)."""
    p = _path(text)
    _link_problem(p)
    if p.is_dir():
        _fail(f"{p} is a directory; give a file name")
    if p.exists() and not p.is_file():
        _fail(f"{p} is not a regular file (a device or FIFO): outputs are written whole under a temporary name "
              "and renamed onto their name")
    if p.exists() and not os.access(p, os.W_OK):
        _fail(f"{p} is not writable")
    _creatable(p)
    return p


def output_prefix(text: str) -> str:
    """A file-name prefix (``PREFIX_<law>.csv``): its directory part must be creatable."""
    _path(text)
    output_file(text + "_x.csv")
    return text


def output_directory(text: str) -> Path:
    """A directory to write into: an existing directory, or one that can be created."""
    p = _path(text)
    _link_problem(p)
    if p.exists() and not p.is_dir():
        _fail(f"{p} exists and is not a directory")
    if p.is_dir():
        _writable_directory(p, p)
    else:
        _creatable(p)
    return p


def plot_formats() -> tuple:
    """The file extensions matplotlib can save (``FigureCanvasBase.get_supported_filetypes``)."""
    from matplotlib.backend_bases import FigureCanvasBase

    return tuple(sorted(FigureCanvasBase.get_supported_filetypes()))


def plot_file(text: str) -> Path:
    """An output file whose extension is a format matplotlib can save (``.png``, ``.pdf``...)."""
    p = output_file(text)
    formats = plot_formats()
    if p.suffix[1:].lower() not in formats:
        _fail(f"{p}: the extension must be one of {', '.join('.' + f for f in formats)}")
    return p


def make_parents(*paths) -> None:
    """Create the missing parent directories of the given output paths (``None`` skipped)."""
    for p in paths:
        if p is not None:
            Path(p).absolute().parent.mkdir(parents=True, exist_ok=True)


def json_target(text: str):
    """The value of ``--json``: ``-`` (standard output) or an output file (:func:`output_file`)."""
    return text if text == "-" else output_file(text)


def json_option(parser, what: str) -> None:
    """``--json PATH|-``, one meaning in every command: also write ``what`` as JSON to PATH, or with ``-`` to standard
    output, the human-readable lines then going to standard error (:func:`text_stream`, :func:`write_json`)."""
    parser.add_argument("--json", type=json_target, metavar="PATH|-",
                        help=f"also write {what} as JSON to PATH (-: standard output, the text then goes to "
                             "standard error)")


def text_stream(args):
    """Where a command prints its human-readable lines: standard error when ``--json -`` owns standard output."""
    return sys.stderr if getattr(args, "json", None) == "-" else sys.stdout


def write_json(target, payload) -> None:
    """Write ``payload`` (made JSON-able losslessly) to ``target`` of :func:`json_option`: standard output for ``-``,
    else the file, atomically, its folder created."""
    from ...core.files import write_text
    from ...core.jsonable import to_jsonable

    text = json.dumps(to_jsonable(payload), indent=1, ensure_ascii=False, allow_nan=False)
    if target == "-":
        print(text)
        return
    make_parents(target)
    write_text(target, text + "\n")


def allow_large(parser) -> None:
    """The ``--allow-large`` flag of the commands that build a controller (:mod:`nmpnn_design.controller.limits`)."""
    parser.add_argument(OVERRIDE_FLAG, action="store_true",
                        help="build even above the size limits (memory/time estimate, nmpnn_design.controller.limits)")


def quiet(parser) -> None:
    """The ``--quiet`` / ``--no-progress`` flag of the commands that report progress on stderr."""
    parser.add_argument("--quiet", "--no-progress", dest="quiet", action="store_true",
                        help="no progress lines or bars on stderr (the results are still printed)")

