"""Shared input checks at the API boundary (one home).

Each check returns the cleaned value or raises :class:`~nmpnn_design.core.errors.InputError`
naming the offending parameter, before any solver runs (docs/architecture.md, Conventions).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError

__all__ = ["MAX_MAGNITUDE", "MAX_DEGREE", "OVERRIDE_FLAG", "check_degree", "bounded_coefficients", "finite_number", "positive_number",
           "nonnegative_number", "integer", "positive_integer",
           "relative_degree", "finite_square_matrix"]

_REAL = (int, float, np.integer, np.floating)

#: Largest magnitude of a polynomial coefficient (Section 4.2) or of a gain (``k_c``), and
#: the reciprocal of the smallest non-zero one.  The design steps multiply such numbers
#: (products of three polynomials in G T, eq. 31, their squares in Re G(jω), the monic
#: normalisation of the companion form, eq. 32), so values near the float range overflow:
#: ``N_L = [1e308, 5, 1]`` must be rejected when it is read, not fail inside a solver.
MAX_MAGNITUDE = 1e15
#: Highest degree of a polynomial (and order of a realization) accepted.  The exact tests of Section 4.2 work on
#: rationals whose size grows with the degree: the exact SPR test took 0.6 s at degree 50, 5 s at 100 and 23 s at
#: 200 (degree 600: about a minute) on a 2-core machine; the paper's polynomials have degree ≤ 3.
MAX_DEGREE = 100
#: The command-line flag (``allow_large=True`` / ``override=True`` in Python) that lifts the documented size limits
#: of a build (:mod:`nmpnn_design.controller.limits`) and of a verification (:mod:`nmpnn_design.claims.verify`).
OVERRIDE_FLAG = "--allow-large"


def _real(value, parameter: str, kind: str) -> float:
    """``value`` as a float, or :class:`InputError` "must be {kind}" when it is no real number
    (bools are not numbers)."""
    if isinstance(value, bool) or not isinstance(value, _REAL):
        raise InputError(f"must be {kind}, got {value!r}", parameter)
    return float(value)


def check_degree(degree: int, parameter: str, *, error=InputError) -> None:
    """Refuse a polynomial of degree (or a realization of order) above :data:`MAX_DEGREE`, before any work."""
    if degree > MAX_DEGREE:
        raise error(f"degree {degree} is above the limit {MAX_DEGREE} (the exact tests' work grows quickly with "
                    "it: 23 s at degree 200)", parameter)


def bounded_coefficients(values, parameter: str, *, error=InputError) -> list:
    """Finite coefficients whose non-zero magnitudes lie in [1/MAX_MAGNITUDE, MAX_MAGNITUDE]
    (:data:`MAX_MAGNITUDE`), at most :data:`MAX_DEGREE` + 1 of them; ``error`` is the exception class
    (``SpecError`` in the loader)."""
    check_degree(len(values) - 1, parameter, error=error)
    for value in values:                              # floats or exact Fractions
        if isinstance(value, float) and not math.isfinite(value):
            raise error(f"coefficients must be finite, got {value}", parameter)
        if value != 0 and not 1 / MAX_MAGNITUDE <= abs(value) <= MAX_MAGNITUDE:
            shown = f"{float(value):g}" if abs(value) <= np.finfo(float).max else "a number beyond 1e308"
            raise error(f"non-zero coefficients must have magnitude between {1 / MAX_MAGNITUDE:g} "
                        f"and {MAX_MAGNITUDE:g} (the design's products would leave the float "
                        f"range), got {shown}", parameter)
    return list(values)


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
    """The relative degree r of eq. (1): an integer from 1 to :data:`MAX_DEGREE` (r symbols, polynomials of degree
    r and more are built from it: a larger one is refused before any of them)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= MAX_DEGREE:
        raise InputError(f"relative degree must be an integer from 1 to {MAX_DEGREE}, got {value!r:.40}", parameter)
    return int(value)


def finite_square_matrix(value, n: int, parameter: str, *, what: str = "") -> np.ndarray:
    """A finite n×n float matrix (``what`` is appended to the shape message)."""
    M = np.atleast_2d(np.asarray(value, dtype=float))
    if M.shape != (n, n) or not np.all(np.isfinite(M)):
        raise InputError(f"must be a finite {n}×{n} matrix{what}, got shape {M.shape}", parameter)
    return M
