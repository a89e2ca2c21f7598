"""Ctrl-C that no library can swallow.

A SIGINT normally raises ``KeyboardInterrupt`` where the main thread runs Python next.  When it arrives inside a
native call that checks for signals itself (CasADi's interrupt handling turns it into a ``RuntimeError``), a handler
of that error may take it for a solver failure and carry on: the design finishes and writes its certificate as if
Ctrl-C had not been pressed (``tests/test_cli_paths.py``: the SIGINT was lost now and then in the Assumption 3
stage).  :func:`catching` (the command line's) records every SIGINT before raising ``KeyboardInterrupt``;
:func:`check` raises it again where it matters — before an output file is renamed into place
(:func:`nmpnn_design.core.files.atomic_path`) and when the command returns — so an interrupt that was swallowed
still ends the command with exit 130 and no file written after it.  A computation that handles Ctrl-C on purpose
(``tune`` keeps the best design found) says so with :func:`acknowledge`.
"""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["acknowledge", "catching", "check", "interrupted"]

_EVENT = threading.Event()


def interrupted() -> bool:
    """Whether a SIGINT arrived inside :func:`catching`."""
    return _EVENT.is_set()


def check() -> None:
    """Raise ``KeyboardInterrupt`` if a SIGINT arrived inside :func:`catching` (swallowed or not)."""
    if _EVENT.is_set():
        raise KeyboardInterrupt


def acknowledge() -> None:
    """The SIGINT was handled on purpose (``tune`` stops its search and keeps the best design): the command goes on
    and may write its files."""
    _EVENT.clear()


@contextlib.contextmanager
def catching():
    """Record every SIGINT while the block runs (then raise ``KeyboardInterrupt`` as Python's own handler does);
    the previous handler is restored after it.  Outside the main thread: nothing is installed."""
    _EVENT.clear()
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def record(signum, frame):
        _EVENT.set()
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, record)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
