"""Shared input checks at the API boundary (one home).

Each check returns the cleaned value or raises :class:`~nmpnn_design.errors.InputError`
naming the offending parameter, before any solver runs (DESIGN.md, Errors).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError

__all__ = ["finite_number", "positive_number", "nonnegative_number", "integer", "positive_integer",
           "relative_degree", "finite_square_matrix"]

_REAL = (int, float, np.integer, np.floating)


def _real(value, parameter: str, kind: str) -> float:
    """``value`` as a float, or :class:`InputError` "must be {kind}" when it is no real number
    (bools are not numbers)."""
    if isinstance(value, bool) or not isinstance(value, _REAL):
        raise InputError(f"must be {kind}, got {value!r}", parameter)
    return float(value)


def finite_number(value, parameter: str) -> float:
    """A finite real number (bools are not numbers)."""
    value = _real(value, parameter, "a number")
    if not math.isfinite(value):
        raise InputError(f"must be finite, got {value}", parameter)
    return value


def positive_number(value, parameter: str) -> float:
    """A finite number > 0."""
    value = _real(value, parameter, "a positive number")
    if not math.isfinite(value) or value <= 0:
        raise InputError(f"must be a positive finite number, got {value}", parameter)
    return value


def nonnegative_number(value, parameter: str) -> float:
    """A finite number ≥ 0."""
    value = _real(value, parameter, "a non-negative number")
    if not math.isfinite(value) or value < 0:
        raise InputError(f"must be a non-negative finite number, got {value}", parameter)
    return value


def integer(value, parameter: str, minimum: int) -> int:
    """An integer ≥ ``minimum`` (bools are not integers)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"must be an integer ≥ {minimum}, got {value!r}", parameter)
    return int(value)


def positive_integer(value, parameter: str) -> int:
    """An integer ≥ 1, with the message "must be a positive integer"."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"must be a positive integer, got {value!r}", parameter)
    return int(value)


def relative_degree(value, parameter: str = "r") -> int:
    """The relative degree r of eq. (1): an integer ≥ 1."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"relative degree must be an integer >= 1, got {value!r}", parameter)
    return int(value)


def finite_square_matrix(value, n: int, parameter: str, *, what: str = "") -> np.ndarray:
    """A finite n×n float matrix (``what`` is appended to the shape message)."""
    M = np.atleast_2d(np.asarray(value, dtype=float))
    if M.shape != (n, n) or not np.all(np.isfinite(M)):
        raise InputError(f"must be a finite {n}×{n} matrix{what}, got shape {M.shape}", parameter)
    return M
