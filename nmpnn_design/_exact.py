"""Exact arithmetic shared by the analysis modules (one home).

* conversions float / Fraction / flint ``fmpq`` (a float is read either *exactly*, as
  the binary number it is, or as the shortest decimal that round-trips, as typed);
* the one positive-definiteness proof: symmetric Gaussian elimination (LDLᵀ without
  pivoting) of a rational matrix, exact in ``fmpq`` for n ≤ 12 and in ball arithmetic
  on the exact entries above (rigorous either way), returning the verdict and the
  smallest pivot (Sylvester: M ≻ 0 iff all n pivots are > 0); above n = 12 a faster
  congruence + Gershgorin proof in ball arithmetic is tried first;
* the KYP pair proof P ≻ 0, -(AᵀP + PA) ≻ 0 by one congruence (:func:`prove_lyapunov_pair`).

Used by :mod:`nmpnn_design.internal` (P1, Q1 of eq. (7)) and :mod:`nmpnn_design.spr`
(the KYP certificate (33)–(34)).
"""

from __future__ import annotations

import math
from fractions import Fraction

import flint
import numpy as np

__all__ = ["EXACT_LDL_MAX_ORDER", "fraction_of_float", "fraction_of_decimal", "fmpq_of",
           "fraction_of_fmpq", "fmpq_matrix", "float_matrix", "rational_of_ball", "ldl_pivots",
           "prove_positive_definite", "prove_lyapunov_pair", "is_symmetric",
           "exactly_positive_definite"]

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
    if isinstance(M, np.ndarray) and M.dtype.kind == "f":
        rows, cols = M.shape
        return flint.fmpq_mat(rows, cols, [flint.fmpq(*v.as_integer_ratio()) for v in M.ravel().tolist()])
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

    Exact rational LDLᵀ (:func:`ldl_pivots`) for n ≤ 12.  For larger n first a congruence
    XᵀMX with X = L⁻ᵀ from the float Cholesky factor, enclosed in 128-bit ball arithmetic
    and shown strictly diagonally dominant (Gershgorin; positive definiteness of XᵀMX
    forces X nonsingular), then, if that is inconclusive, the LDLᵀ elimination in ball
    arithmetic (arb at 128, 256 and 512 bits) on the exact entries -- rigorous either
    way, since every ball contains the exact value.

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
    Mf = float_matrix(M)
    try:
        X = np.linalg.inv(np.linalg.cholesky((Mf + Mf.T) / 2)).T
    except np.linalg.LinAlgError:
        X = None
    if X is not None and np.all(np.isfinite(X)):
        with flint.ctx.workprec(128):
            Xa = _arb_matrix(X)
            margin = _dominance_margin(Xa.transpose() * flint.arb_mat(M) * Xa)
        if margin > 0:
            return True, float(np.min(np.diag(np.linalg.cholesky((Mf + Mf.T) / 2))) ** 2), \
                "congruence X^T M X diagonally dominant in 128-bit ball arithmetic"
    low = float("nan")
    for prec in (128, 256, 512):
        with flint.ctx.workprec(prec):
            piv = _ldl([[flint.arb(M[i, j]) for j in range(n)] for i in range(n)])
            low = min(float(v.mid()) for v in piv)
            if len(piv) == n and all(v > 0 for v in piv):
                return True, low, f"LDL^T in {prec}-bit ball arithmetic"
    return False, low, "ball-arithmetic LDL^T inconclusive"


def _arb_matrix(X: np.ndarray) -> flint.arb_mat:
    """A float matrix as exact balls (floats are exact binary numbers)."""
    return flint.arb_mat(X.shape[0], X.shape[1], [float(v) for v in X.ravel()])


def _dominance_margin(N: flint.arb_mat) -> float:
    """A rigorous lower bound on min_i (N_ii - sum_{j != i} |N_ij|) of the exact matrix whose
    ball enclosure is N (-inf when a row is not provably dominant).  When it is > 0 the
    symmetric exact matrix is positive definite (Gershgorin)."""
    n = N.nrows()
    e = N.entries()
    low = math.inf
    for i in range(n):
        row = e[i * n:(i + 1) * n]
        g = 2 * row[i] - sum(abs(v) for v in row)
        if not g > 0:
            return -math.inf
        low = min(low, float(g.lower()))
    return low


def prove_lyapunov_pair(A, P, W=None, prec: int = 128) -> tuple:
    """Rigorous proof that P ≻ 0 and Q = -(AᵀP + PA) ≻ 0 for exact rational A, P (n × n).

    In ``prec``-bit ball arithmetic from the exact entries: P_w = WᵀPW and
    Q_w = WᵀQW = -(KᵀK'...) with K = (AW)ᵀ(PW) (W rational, e.g. the basis of a
    well-conditioned realization; identity when omitted) are enclosed; X = generalized
    eigenvectors of the float (Q_w, P_w) (so XᵀP_wX ≈ I, XᵀQ_wX ≈ diag); XᵀP_wX and XᵀQ_wX
    are enclosed and shown strictly diagonally dominant with a positive diagonal.  Then
    both are positive definite (Gershgorin, symmetric), which forces WX nonsingular, so
    P ≻ 0 and Q ≻ 0 (Sylvester's law of inertia).  n³ work in C (matrix products).

    Returns
    -------
    (P_proved, Q_proved, margin_P, margin_Q, P_w, Q_w) : the margins are the rigorous lower
        bounds of the diagonal dominance, P_w, Q_w floats (midpoints) of WᵀPW and WᵀQW.
    """
    import scipy.linalg as sla

    with flint.ctx.workprec(prec):
        Pa, Aa = flint.arb_mat(fmpq_matrix(P)), flint.arb_mat(fmpq_matrix(A))
        if W is not None:
            Wa = flint.arb_mat(fmpq_matrix(W))
            PW, AW = Pa * Wa, Aa * Wa
            Pw = Wa.transpose() * PW
        else:
            PW, AW, Pw = Pa, Aa, Pa
        K = AW.transpose() * PW
        Qw = -(K + K.transpose())
        Pf, Qf = _mid(Pw), _mid(Qw)
        try:
            X = sla.eigh((Qf + Qf.T) / 2, (Pf + Pf.T) / 2)[1]
        except (np.linalg.LinAlgError, ValueError):
            return False, False, -math.inf, -math.inf, Pf, Qf
        Xa = _arb_matrix(X)
        mp = _dominance_margin(Xa.transpose() * Pw * Xa)
        mq = _dominance_margin(Xa.transpose() * Qw * Xa)
    return mp > 0, mq > 0, mp, mq, Pf, Qf


def _mid(M: flint.arb_mat) -> np.ndarray:
    """Float midpoints of a ball matrix."""
    return np.array([float(v.mid()) for v in M.entries()]).reshape(M.nrows(), M.ncols())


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
