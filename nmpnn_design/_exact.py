"""Exact arithmetic shared by the analysis modules (one home).

* conversions float / Fraction / flint ``fmpq`` (a float is read either *exactly*, as
  the binary number it is, or as the shortest decimal that round-trips, as typed);
* the one positive-definiteness proof: symmetric Gaussian elimination (LDLᵀ without
  pivoting) of a rational matrix, exact in ``fmpq`` for n ≤ 12 and in ball arithmetic
  on the exact entries above (rigorous either way), returning the verdict and the
  smallest pivot (Sylvester: M ≻ 0 iff all n pivots are > 0).

Used by :mod:`nmpnn_design.internal` (P1, Q1 of eq. (7)) and :mod:`nmpnn_design.spr`
(the KYP certificate (33)–(34)).
"""

from __future__ import annotations

from fractions import Fraction

import flint
import numpy as np

__all__ = ["EXACT_LDL_MAX_ORDER", "fraction_of_float", "fraction_of_decimal", "fmpq_of",
           "fraction_of_fmpq", "fmpq_matrix", "float_matrix", "rational_of_ball", "ldl_pivots",
           "prove_positive_definite", "is_symmetric", "exactly_positive_definite"]

#: Largest order decided by exact rational elimination; above it ball arithmetic is used.
EXACT_LDL_MAX_ORDER = 12


# -- conversions ---------------------------------------------------------------------------
def fraction_of_float(x) -> Fraction:
    """The float ``x`` exactly (its binary value: 0.1 is 3602879701896397/2**55)."""
    return Fraction(float(x))


def fraction_of_decimal(x) -> Fraction:
    """The float ``x`` as the shortest decimal that round-trips (0.1 is 1/10)."""
    return Fraction(repr(float(x)))


def fmpq_of(x: Fraction) -> flint.fmpq:
    """A Fraction as a flint ``fmpq``."""
    return flint.fmpq(x.numerator, x.denominator)


def fraction_of_fmpq(q: flint.fmpq) -> Fraction:
    """A flint ``fmpq`` as a Fraction."""
    return Fraction(int(q.p), int(q.q))


def fmpq_matrix(M) -> flint.fmpq_mat:
    """An exact rational matrix from floats (read exactly), ints, Fractions or an ``fmpq_mat``."""
    if isinstance(M, flint.fmpq_mat):
        return M
    rows = [[v if isinstance(v, Fraction) else Fraction(v) if isinstance(v, int)
             else fraction_of_float(v) for v in row] for row in
            (M.tolist() if isinstance(M, np.ndarray) else M)]
    return flint.fmpq_mat(len(rows), len(rows[0]), [fmpq_of(v) for row in rows for v in row])


def float_matrix(M: flint.fmpq_mat) -> np.ndarray:
    """The nearest floats of an exact rational matrix."""
    return np.array([[float(flint.arb(M[i, j])) for j in range(M.ncols())]
                     for i in range(M.nrows())])


def rational_of_ball(x: flint.arb, bits: int) -> Fraction:
    """The midpoint of a ball rounded to ``bits`` significant bits, as a Fraction."""
    man, exp = (int(v) for v in x.mid().man_exp())
    shift = man.bit_length() - bits
    if shift > 0:
        man, exp = (man + (1 << (shift - 1))) >> shift, exp + shift
    return Fraction(man) * Fraction(2) ** exp


# -- positive definiteness -----------------------------------------------------------------
def _ldl(a: list) -> list:
    """Pivots of symmetric Gaussian elimination (LDLᵀ without pivoting) of the square
    list-of-lists ``a`` (fmpq or arb entries; modified in place), stopping after the
    first pivot that is not (provably) > 0."""
    n = len(a)
    pivots = []
    for k in range(n):
        d = a[k][k]
        pivots.append(d)
        if not d > 0:
            break
        for i in range(k + 1, n):
            f = a[i][k] / d
            for j in range(k + 1, n):
                a[i][j] -= f * a[k][j]
    return pivots


def ldl_pivots(M) -> list:
    """Exact LDLᵀ pivots of a symmetric rational matrix (stops after the first
    pivot ≤ 0).  M is positive definite iff all n pivots are > 0 (Sylvester)."""
    M = fmpq_matrix(M)
    return _ldl([[M[i, j] for j in range(M.ncols())] for i in range(M.nrows())])


def prove_positive_definite(M) -> tuple:
    """Rigorous proof that a symmetric rational matrix is positive definite.

    Exact rational LDLᵀ (:func:`ldl_pivots`) for n ≤ 12; for larger n the same
    elimination in ball arithmetic (arb at 128, then 256 and 512 bits) on the exact
    entries -- rigorous, since every ball contains the exact pivot.

    Parameters
    ----------
    M : flint.fmpq_mat, or a matrix of floats (read exactly), ints or Fractions
        Only the lower triangle and diagonal are used (symmetry is the caller's).

    Returns
    -------
    (proved, min_pivot, method) : (bool, float, str)
        The verdict, the smallest pivot computed (as a float) and how it was decided.
    """
    M = fmpq_matrix(M)
    n = M.nrows()
    if n <= EXACT_LDL_MAX_ORDER:
        piv = ldl_pivots(M)
        return (len(piv) == n and all(v > 0 for v in piv)), float(flint.arb(min(piv))), \
            "exact rational LDL^T"
    low = float("nan")
    for prec in (128, 256, 512):
        with flint.ctx.workprec(prec):
            piv = _ldl([[flint.arb(M[i, j]) for j in range(n)] for i in range(n)])
            low = min(float(v.mid()) for v in piv)
            if len(piv) == n and all(v > 0 for v in piv):
                return True, low, f"LDL^T in {prec}-bit ball arithmetic"
    return False, low, "ball-arithmetic LDL^T inconclusive"


def is_symmetric(M) -> bool:
    """Exact symmetry of a matrix of floats / Fractions / an ``fmpq_mat``."""
    M = fmpq_matrix(M)
    n = M.nrows()
    return M.ncols() == n and all(M[i, j] == M[j, i] for i in range(n) for j in range(i))


def exactly_positive_definite(M) -> bool:
    """Is the matrix ``M`` (floats taken exactly) symmetric and positive definite?

    Exact symmetry test, then :func:`prove_positive_definite`.
    """
    M = fmpq_matrix(np.asarray(M, float) if not isinstance(M, (flint.fmpq_mat, list)) else M)
    return is_symmetric(M) and prove_positive_definite(M)[0]
