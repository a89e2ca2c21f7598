"""Exact arithmetic shared by the analysis modules (one home).

* conversions float / Fraction / flint ``fmpq`` (a float is read either *exactly*, as
  the binary number it is, or as the shortest decimal that round-trips, as typed);
* the one positive-definiteness proof: symmetric Gaussian elimination (LDLᵀ without
  pivoting) of a rational matrix, exact in ``fmpq`` for n ≤ 12 and in ball arithmetic
  on the exact entries above (rigorous either way), returning the verdict and the
  smallest pivot (Sylvester: M ≻ 0 iff all n pivots are > 0); above n = 12 a faster
  congruence + Gershgorin proof in ball arithmetic is tried first;
* the KYP pair proof P ≻ 0, -(AᵀP + PA) ≻ 0 by one congruence (:func:`prove_lyapunov_pair`).

Used by :mod:`nmpnn_design.section3.reference` (P1, Q1 of eq. (7)) and :mod:`nmpnn_design.error_dynamics.spr`
(the KYP certificate (33)–(34)).
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Optional

import flint
import numpy as np

__all__ = ["EXACT_LDL_MAX_ORDER", "fraction_of_float", "fraction_of_decimal", "fmpq_of",
           "fraction_of_fmpq", "fmpq_matrix", "float_matrix", "rational_of_ball", "ldl_pivots",
           "prove_positive_definite", "prove_lyapunov_pair", "is_symmetric",
           "exactly_positive_definite", "enclosure", "enclose_product", "prove_spd_float",
           "verified_solve"]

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


# -- floating point with rigorous a-priori error bounds --------------------------------------
# The O(n^3) work of a proof is done in IEEE binary64 (round to nearest, numpy/OpenBLAS with
# the classical O(n^3) product; FMA allowed); every rounding error is bounded a priori
# (Higham, *Accuracy and Stability of Numerical Algorithms*, 2nd ed., 2002: eq. (3.13) for
# products, Theorem 10.3 for Cholesky; gamma_k = k u/(1 - k u), u = 2^-53), and the bounds are
# turned into upper bounds by exact rational arithmetic on a few scalars (no directed rounding
# needed).  An *enclosure* (mid, rad) of an exact matrix M is a pair of float arrays with
# |M - mid| <= rad entrywise.

_U = Fraction(1, 2 ** 53)
#: Slack added to every radius: covers underflow (each product or quotient that underflows
#: errs by at most 2^-1075 absolutely), k * 2^-1000 for sums of k terms.
_TINY = 2.0 ** -1000


def _up(q: Fraction) -> float:
    """The smallest float >= the rational q."""
    f = float(q)
    return f if Fraction(f) >= q else float(np.nextafter(f, math.inf))


def _gamma(k: int) -> Fraction:
    """gamma_k = k u / (1 - k u) (Higham, Sec. 3.1)."""
    return k * _U / (1 - k * _U)


def _inflate(x: np.ndarray, k: int) -> np.ndarray:
    """An upper bound of the exact quantity X >= 0 of which ``x`` was computed with at most
    three roundings to nearest (x >= X (1 - u)^3 - 3k 2^-1075) in sums of k terms:
    fl(fl(x (1 + 2^-49)) + k 2^-1000) >= X, since (1 - u)^4 (1 + 2^-49) >= 1 + 2^-50 and the
    last addition loses at most half of the added slack."""
    return x * (1 + 2.0 ** -49) + k * _TINY


def enclosure(values) -> tuple:
    """(mid, rad) float arrays enclosing exact rationals (Fractions, ints, floats, fmpq).

    mid is the correctly rounded float (``float(Fraction)`` rounds correctly), rad = 0 where
    it is exact, else the spacing of floats at mid (>= the rounding error; 2^-1074 at 0 covers
    underflow).  Floats are taken exactly (rad = 0).  Infinite mid (overflow) is returned as
    is: callers must check ``np.isfinite``.
    """
    arr = np.asarray(values, dtype=object)
    mid = np.empty(arr.shape)
    rad = np.zeros(arr.shape)
    for idx, v in np.ndenumerate(arr):
        if isinstance(v, flint.fmpq):
            v = fraction_of_fmpq(v)
        if isinstance(v, float):
            mid[idx] = v
            continue
        q = Fraction(v)
        m = float(q) if abs(q) < Fraction(2) ** 1024 else math.copysign(math.inf, q)
        mid[idx] = m
        if math.isfinite(m) and Fraction(m) != q:
            rad[idx] = float(np.spacing(abs(m)))
    return mid, rad


def enclose_product(Am, Ar, Bm, Br) -> tuple:
    """Enclosure (C, R) of every product A B with |A - Am| <= Ar, |B - Bm| <= Br.

    C = fl(Am Bm); |A B - C| <= |Am| Br + Ar (|Bm| + Br) + gamma_k |Am||Bm| (+ underflow),
    k = inner dimension (Higham eq. (3.13), any summation order, FMA allowed).  The two
    non-negative products are computed in floating point (each >= its exact value times
    (1 - gamma_{k+2}), minus underflow), the factors are rounded up in exact rationals.
    O(n^3) floating point, no ball arithmetic.
    """
    Am, Bm = np.asarray(Am, float), np.asarray(Bm, float)
    k = Am.shape[1]
    C = Am @ Bm
    aA, aB = np.abs(Am), np.abs(Bm)
    g1 = _up(_gamma(k) / (1 - _gamma(k + 2)))
    R = g1 * (aA @ aB)
    if np.any(Ar) or np.any(Br):
        R = R + _up(1 / (1 - _gamma(k + 2))) * (aA @ Br + Ar @ (aB + Br))
    return C, _inflate(R, 4 * k + 4)


def _sum_up(X: np.ndarray, axis: int) -> np.ndarray:
    """Upper bounds of the exact sums of the non-negative floats X along ``axis``."""
    k = X.shape[axis]
    return _inflate(_up(1 / (1 - _gamma(k))) * X.sum(axis=axis), k)


def _cholesky_completes(M: np.ndarray) -> bool:
    """Outer-product Cholesky of the symmetric float matrix M runs to completion in floating
    point with every computed pivot > 0 and no underflow (every non-zero |r_ij| >= 2^-500, so
    no product underflows, and no quotient underflows to 0).  Then Higham's Theorem 10.3
    (any ordering of the inner products) gives R^T R = M + dM, |dM| <= gamma_{n+1}|R^T||R|."""
    a = np.array(M, dtype=float)
    n = a.shape[0]
    for k in range(n):
        piv = a[k, k]
        if not piv > 0 or not math.isfinite(piv):
            return False
        rkk = math.sqrt(piv)
        num = a[k, k + 1:]
        row = num / rkk
        if rkk < 2.0 ** -500 or np.any((np.abs(row) < 2.0 ** -500) & (num != 0)):
            return False   # (0 / r = 0 exactly; any other quotient below 2^-500 may underflow)
        a[k + 1:, k + 1:] -= np.outer(row, row)
    return True


def prove_spd_float(mid: np.ndarray, rad: np.ndarray) -> tuple:
    """Rigorous proof that every symmetric M with |M - mid| <= rad is positive definite, in
    floating point (Rump's ``isspd``: S. M. Rump, "Verification of positive definiteness",
    BIT 46 (2006) 433-452, with the shift bound below).

    Argument.  An exact power-of-two diagonal congruence D M D (definiteness invariant;
    exact unless it would underflow, then skipped) scales the diagonal to ~1.  With
    s >= ||rad||_2 (<= max(||rad||_1, ||rad||_inf)), M >= mid - s I.  Let
    A~ = mid with the diagonal replaced by floats d_i <= mid_ii - c (rounded down),
    c >= s + alpha tr+(mid), alpha = gamma_{n+1}/(1 - gamma_{n+1}).  If the float Cholesky of
    A~ runs to completion, R^T R = A~ + dA with ||dA||_2 <= gamma_{n+1} ||R||_F^2
    <= alpha tr(A~) (Higham Thm 10.3 and ||R||_F^2 = tr(A~ + dA)), so
    A~ + alpha tr(A~) I >= R^T R > 0 (R triangular with positive diagonal) and
    M >= mid - s I >= A~ + (c - s) I > 0.  O(n^3) floating point, O(n) exact scalars.

    Returns
    -------
    (proved, shift) : (bool, float)
        The verdict and the shift c (the rounding and enclosure cost, relative to the
        scaled unit diagonal).
    """
    mid, rad = np.asarray(mid, float), np.asarray(rad, float)
    n = mid.shape[0]
    if not (np.array_equal(mid, mid.T) and np.all(np.isfinite(mid)) and np.all(np.isfinite(rad))):
        return False, math.inf
    diag = np.diag(mid)
    if not np.all(diag > 0):
        return False, math.inf
    e = -np.round(np.log2(diag) / 2)
    dscale = np.ldexp(1.0, e.astype(int))
    big = max(float(np.abs(mid).max()), float(rad.max()))
    nonzero = np.concatenate([np.abs(mid[mid != 0]), rad[rad != 0]])
    if nonzero.size and float(nonzero.min()) * float(dscale.min()) ** 2 >= 2.0 ** -1000 and \
            big * float(dscale.max()) ** 2 < 2.0 ** 1000:
        mid, rad = mid * np.outer(dscale, dscale), rad * np.outer(dscale, dscale)
    s = float(max(_sum_up(rad, 0).max(), _sum_up(rad, 1).max())) if n else 0.0
    trace = float(_sum_up(np.maximum(np.diag(mid), 0.0)[None, :], 1)[0])
    alpha = _gamma(n + 1) / (1 - _gamma(n + 1))
    c = _up(Fraction(s) + alpha * Fraction(trace))
    At = mid.copy()
    # fl(mid_ii - c) is correctly rounded, so the next float below it is <= mid_ii - c
    At[np.diag_indices(n)] = np.nextafter(np.diag(mid) - c, -math.inf)
    return _cholesky_completes(At), c


def verified_solve(Mm, Mr, bm, br) -> Optional[tuple]:
    """(x, rad): |x_exact - x| <= rad entrywise for every M x_exact = b with |M - Mm| <= Mr,
    |b - bm| <= br (M then proved nonsingular), or None when the proof fails.  b may be a
    vector or an n x m matrix (then column by column).

    Krawczyk-type bound (Rump, "Verification methods", Acta Numerica 19 (2010), Thm 10.2):
    R ~ Mm^-1 (float), x = R bm, r = b - M x; if alpha >= ||I - R M||_inf with alpha < 1,
    M is nonsingular and delta_j = ||R r_j||_inf / (1 - alpha) bounds column j of the
    error e = x_exact - x; then entrywise, from e = R r + (I - R M) e,
    |e| <= |R| |r| + alpha delta_j.  Products enclosed by :func:`enclose_product`;
    O(n^3) floating point.
    """
    Mm, Mr = np.asarray(Mm, float), np.asarray(Mr, float)
    vector = np.ndim(bm) == 1
    bm, br = np.asarray(bm, float), np.asarray(br, float)
    if vector:
        bm, br = bm[:, None], br[:, None]
    n = Mm.shape[0]
    try:
        R = np.linalg.inv(Mm)
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(R)):
        return None
    x = R @ bm
    y, yr = enclose_product(Mm, Mr, x, np.zeros_like(x))
    res = bm - y                      # |fl(bm - y) - (bm - y)| <= u |fl(..)|
    res_r = _inflate(br + yr + 2.0 ** -52 * np.abs(res), 3)
    C, Cr = enclose_product(R, np.zeros_like(R), Mm, Mr)
    E = np.eye(n) - C                 # |fl(1 - C_ii) - (1 - C_ii)| <= u |fl(..)|
    alpha = float(_sum_up(_inflate(np.abs(E) * (1 + 2.0 ** -51) + Cr, 2), 1).max())
    if not alpha < 1:
        return None
    w = _inflate(_up(1 / (1 - _gamma(n + 1))) * (np.abs(R) @ _inflate(np.abs(res) + res_r, 1)),
                 n)
    delta = np.array([_up(Fraction(float(v)) / (1 - Fraction(alpha))) for v in w.max(axis=0)])
    rad = _inflate(w + alpha * delta[None, :], 2)
    if not np.all(np.isfinite(rad)):
        return None
    return (x.ravel(), rad.ravel()) if vector else (x, rad)
