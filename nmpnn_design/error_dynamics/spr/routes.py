"""The fast routes of the SPR test: a realization enclosed in ball arithmetic (of a state-space model, or a
well-conditioned modal basis of a transfer function), decided by a KYP certificate proved in floating point with
rigorous error bounds or by a frequency witness proved by a verified solve; undecided hands over to the exact test."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from fractions import Fraction
from typing import Optional

import flint
import numpy as np
import scipy.linalg as sla

from ...proofs.exact import (
    _inflate,
    enclose_product,
    enclosure,
    prove_spd_float,
    verified_solve,
)
from ...proofs.exact import fmpq_matrix as _qmat
from ..linear import companion_realization, fmpq_of
from ..transfer import RationalTF, _exact_real, _ss_exact, _unpack_statespace
from .candidates import _certify_kyp, _pencil_zeros, _pr_riccati, _re_g_ball
from .result import SPRResult

__all__ = []


@dataclass(frozen=True, eq=False)
class _Enclosed:
    """A realization x' = A x + b u, y = cᵀx of exact rational entries, known through float
    enclosures (|A_exact - A| <= Ar, ...) and, on demand (``exact()``), exactly."""

    A: np.ndarray
    Ar: np.ndarray
    b: np.ndarray
    br: np.ndarray
    c: np.ndarray
    cr: np.ndarray
    exact: object   # () -> (Aq, bq, cq) fmpq matrices of the same realization, or None


def _float_array(v) -> Optional[np.ndarray]:
    """``v`` as a float64 array when each entry is exactly a float64 (float dtypes up to 64
    bits, integers below 2^53) and finite, else None."""
    arr = np.asarray(v) if v is not None else np.array([])
    if arr.dtype.kind == "f" and arr.dtype.itemsize <= 8:
        out = arr.astype(float)
    elif arr.dtype.kind in "iu" and (arr.size == 0 or int(np.abs(arr).max()) < 2 ** 53):
        out = arr.astype(float)
    else:
        return None
    return out if np.all(np.isfinite(out)) else None


def _once(fn):
    """``fn()`` computed on the first call only."""
    cache = []
    return lambda: cache[0] if cache else cache.append(fn()) or cache[0]


def _ss_enclosed(A, b, c, d) -> tuple:
    """(realization as :class:`_Enclosed`, d, cᵀb) of a state-space input, exact.  Float
    inputs are used as they are (rad = 0, exact rationals built only when needed); other
    inputs are rationalised by :func:`_ss_exact` and enclosed entrywise."""
    A, b, c, d = _unpack_statespace(A, b, c, d)
    Af, bf, cf = _float_array(A), _float_array(b), _float_array(c)
    ok = (Af is not None and bf is not None and cf is not None and Af.ndim == 2
          and Af.shape[0] == Af.shape[1] > 0 and bf.size == cf.size == Af.shape[0]
          and np.ndim(d) == 0 and isinstance(d, (numbers.Real, Fraction))
          and not isinstance(d, (bool, np.bool_)))
    if ok:
        bf, cf = bf.ravel(), cf.ravel()
        exact = _once(lambda: _ss_exact(Af, bf, cf, 0)[:3])
        dq = _exact_real(d, "d")
        cb = (_qmat(cf[None, :]) * _qmat(bf[:, None]))[0, 0]
        z = np.zeros_like
        return _Enclosed(Af, z(Af), bf, z(bf), cf, z(cf), exact), dq, cb
    Aq, bq, cq, dq = _ss_exact(A, b, c, d)
    (Am, Ar), (bm, br), (cm, cr) = (enclosure([[M[i, j] for j in range(M.ncols())]
                                               for i in range(M.nrows())]) for M in (Aq, bq, cq))
    return (_Enclosed(Am, Ar, bm.ravel(), br.ravel(), cm.ravel(), cr.ravel(),
                      lambda: (Aq, bq, cq)), dq, (cq.transpose() * bq)[0, 0])


def _ball_floats(M: flint.arb_mat) -> tuple:
    """(mid, rad) float arrays enclosing every entry of the ball matrix M (the float of a
    midpoint is within 2 spacings of it; the radius is rounded up)."""
    e = M.entries()
    shape = (M.nrows(), M.ncols())
    mid = np.array([float(v.mid()) for v in e]).reshape(shape)
    rad = np.array([float(v.rad()) for v in e]).reshape(shape)
    return mid, _inflate(rad * (1 + 2.0 ** -40) + 2 * np.spacing(np.abs(mid)), 2)


def _tf_modal_basis(red: RationalTF) -> Optional[tuple]:
    """(a, bn, cq, sd, W, d) for the controllable canonical form (32) (A, b, c) of the
    reduced G, balanced by LAPACK's power-of-two diagonal D: A_s = D⁻¹AD has the
    superdiagonal ``sd`` = s_(i+1)/s_i (powers of two: exact floats) and the last row ``a``
    (exact rationals), b_s = bn e_n, c_s
    = ``cq`` (exact); W is a float real modal basis of A_s (columns Re v, Im v of LAPACK's
    eigenvectors) and d per-mode powers of two (|b_f| ~ |c_f| in the basis W diag(d)).
    None when no basis is found (defective A)."""
    comp = companion_realization(red)
    n = comp.A.shape[0]
    _, (scale, _) = sla.matrix_balance(comp.A, permute=False, separate=True)
    sq = [Fraction(float(v)) for v in scale]
    a = [comp.A_exact[n - 1][j] * sq[j] / sq[n - 1] for j in range(n)]
    cq = [comp.c_exact[j] * sq[j] for j in range(n)]
    sd = scale[1:] / scale[:-1]
    As = np.zeros((n, n))
    As[np.arange(n - 1), np.arange(1, n)] = sd
    As[n - 1] = [float(v) for v in a]
    bn = 1.0 / float(scale[n - 1])
    lam, V = np.linalg.eig(As)
    cols, blocks = [], []
    for k in range(n):
        if lam[k].imag > 0:
            cols += [V[:, k].real, V[:, k].imag]
            blocks.append(2)
        elif lam[k].imag == 0:
            cols.append(V[:, k].real)
            blocks.append(1)
    W = np.array(cols).T
    if W.shape != (n, n) or not np.all(np.isfinite(W)):
        return None
    try:
        bf, cf = np.linalg.solve(W, bn * np.eye(n)[:, -1]), W.T @ np.array([float(v) for v in cq])
    except np.linalg.LinAlgError:
        return None
    d = np.ones(n)
    j = 0
    for size in blocks:
        nb, nc = np.linalg.norm(bf[j:j + size]), np.linalg.norm(cf[j:j + size])
        if nb > 0 and nc > 0:
            d[j:j + size] = 2.0 ** round(0.5 * math.log2(nb / nc))
        j += size
    return a, bn, cq, sd, W, d


def _tf_modal_enclosed(basis: tuple, prec: Optional[int]) -> Optional[_Enclosed]:
    """The exact realization (T⁻¹A_sT, T⁻¹b_s, Tᵀc_s), T = W diag(d), of the balanced
    companion form of :func:`_tf_modal_basis` (``basis``), enclosed; None when W is not
    proved nonsingular.

    W is an exact rational matrix (floats), so the realization is exactly similar to the
    companion form (32) whatever the accuracy of the eigenvectors (at order 40 its poles
    are ill-conditioned, cond(W) ~ 1e10); it is nearly block diagonal, hence
    well-conditioned for the float candidate.  X = W⁻¹[A_sW, b_s] is enclosed by
    :func:`nmpnn_design.proofs.exact.verified_solve` (Krawczyk, R ~ W⁻¹): ``prec`` None in
    floating point only (width ~ u cond(W)); else with one step of residual correction
    whose residuals res₁ = [A_sW, b_s] - W X₁ and res₂ = res₁ - W C (C = fl(W⁻¹ res₁)) are
    computed in ``prec``-bit ball arithmetic from the exact entries, X = X₁ + C + W⁻¹res₂
    (width ~ u |X| + u² cond(W)², entrywise), and c_f = Wᵀc_s in ball arithmetic too.  The power-of-two scaling by d is applied to that
    enclosure (exact unless it leaves the normal range: then d = 1).
    """
    a, bn, cq, sd, W, d = basis
    n = W.shape[0]
    z = np.zeros_like
    Am, Ar = np.zeros((n, n)), np.zeros((n, n))
    Am[np.arange(n - 1), np.arange(1, n)] = sd
    Am[n - 1], Ar[n - 1] = enclosure(a)
    AW, AWr = enclose_product(Am, Ar, W, z(W))
    rhs = np.column_stack([AW, bn * np.eye(n)[:, -1]])
    if prec is None:
        sol = verified_solve(W, z(W), rhs, np.column_stack([AWr, np.zeros(n)]))
        if sol is None:
            return None
        X, rad = sol
        cm, cr = enclosure(cq)
        cfm, cfr = enclose_product(W.T, z(W), cm[:, None], cr[:, None])
    else:                  # c_f = W^T c_s suffers cancellation: also in ball arithmetic
        try:
            X = np.linalg.solve(W, rhs)   # X_1 (any float approximation)
        except np.linalg.LinAlgError:
            return None
        top = sd[:, None] * W[1:, :]   # rows 1..n-1 of A_s W: powers of two times floats
        if not np.all((top == 0) | (np.abs(top) >= 2.0 ** -1021)):
            return None                  # (exact unless subnormal)
        with flint.ctx.workprec(prec):
            Wa = _arb_of(W)
            last = (flint.arb_mat(1, n, [flint.arb(fmpq_of(v)) for v in a]) * Wa).entries()
            Ba = flint.arb_mat(n, n + 1, [float(v) for v in np.column_stack(
                [top, np.zeros(n - 1)]).ravel()] + last + [bn])
            res1 = Ba - Wa * _arb_of(X)
            C = np.linalg.solve(W, _ball_floats(res1)[0])
            res2m, res2r = _ball_floats(res1 - Wa * _arb_of(C))
            cfm, cfr = _ball_floats(Wa.transpose() * flint.arb_mat(n, 1, [
                flint.arb(fmpq_of(v)) for v in cq]))
        sol = verified_solve(W, z(W), res2m, res2r)
        if sol is None:
            return None
        E, Er = sol
        X = X + C                       # |fl(X + C) - (X + C)| <= u |fl(X + C)|
        rad = _inflate(np.abs(E) + Er + 2.0 ** -52 * np.abs(X), 3)
    enc = _Enclosed(X[:, :n], rad[:, :n], X[:, n], rad[:, n], cfm.ravel(), cfr.ravel(), None)
    if not all(np.all(np.isfinite(v)) for v in (enc.A, enc.Ar, enc.b, enc.br, enc.c, enc.cr)):
        return None
    return _scaled(enc, d) or enc


def _arb_of(M: np.ndarray) -> flint.arb_mat:
    """A float matrix as exact balls."""
    return flint.arb_mat(M.shape[0], M.shape[1], [float(v) for v in M.ravel()])


def _decide_tf(red: RationalTF, witness: bool) -> tuple:
    """:func:`_decide_enclosed` on :func:`_tf_modal_enclosed`: the precision ladder chosen
    from cond(W): 53-bit floating point when cond(W) < 1e8, then residuals in ball
    arithmetic at 128 + 2 log2(cond W) bits, then 64 bits more, each tried only when the
    previous proof is inconclusive."""
    basis = _tf_modal_basis(red)
    if basis is None:
        return (None,)
    cond = max(float(np.linalg.cond(basis[4])), 2.0)
    bits = int(128 + 2 * math.log2(cond)) if math.isfinite(cond) else 0
    for prec in ((None,) if cond < 1e8 else ()) + ((bits, bits + 64) if bits else ()):
        enc = _tf_modal_enclosed(basis, prec)
        if enc is not None:
            decision = _decide_enclosed(enc, witness)
            if decision[0] is not None:
                return decision
    return (None,)


def _scaled(enc: _Enclosed, scale: np.ndarray) -> Optional[_Enclosed]:
    """The enclosure of the realization similar by the power-of-two diagonal
    D = diag(scale) (A_s = D⁻¹AD, b_s = D⁻¹b, c_s = D c; ``exact`` dropped), or None when
    the scaling would leave the normal range (scaling a float by a power of two is exact
    otherwise)."""
    out = [enc.A / scale[:, None] * scale[None, :], enc.Ar / scale[:, None] * scale[None, :],
           enc.b / scale, enc.br / scale, enc.c * scale, enc.cr * scale]
    normal = all(np.all(np.isfinite(x)) and np.all((x == 0) | (np.abs(x) >= 2.0 ** -1021))
                 for x in out)
    return _Enclosed(*out, None) if normal else None


def _balanced(enc: _Enclosed) -> tuple:
    """(scale, A_s, A_sr, b_s, b_sr, c_s, c_sr): :func:`_scaled` by LAPACK's power-of-two
    balancing of A (scale = 1 when that scaling would not be exact)."""
    _, (scale, _) = sla.matrix_balance(enc.A, permute=False, separate=True)
    s = _scaled(enc, scale)
    if s is None:
        scale, s = np.ones(enc.b.size), enc
    return (scale, s.A, s.Ar, s.b, s.br, s.c, s.cr)


def _upper(x: flint.arb) -> float:
    """A float >= every point of the ball x."""
    return float(np.nextafter(float(x.upper()), math.inf))


def _certify_float(A, Ar, b, br, c, cr, P: np.ndarray) -> bool:
    """Rigorous proof, in floating point with a-priori error bounds, of the KYP certificate
    for every realization in the enclosure (A ± Ar, b ± br, c ± cr), from the float P.

    What is proved.  For the exact (A, b, c) let r = c - P b, beta = bᵀb, gamma = bᵀr and
    P' = P + (r bᵀ + b rᵀ)/beta - gamma b bᵀ/beta² (the exact projection onto P'b = c:
    P'b = P b + r + b gamma/beta - gamma b/beta = c, identically).  P' is enclosed as
    P ± R_P (r, beta, gamma enclosed by :func:`enclose_product` and arb scalars), then
    Q' = -(AᵀP' + P'A) by :func:`enclose_product`; P' ≻ 0 and Q' ≻ 0 are proved by
    :func:`prove_spd_float` (Rump's isspd).  Rigorous because every enclosure contains the
    exact value; nothing is assumed about the float P.  O(n³) floating point, O(n) arb.
    """
    n = b.size
    P = (P + P.T) / 2
    y, yr = enclose_product(P, np.zeros_like(P), b[:, None], br[:, None])
    r = c - y.ravel()
    rr = _inflate(cr + yr.ravel() + 2.0 ** -52 * np.abs(r), 3)
    bb = [flint.arb(float(v), float(e)) for v, e in zip(b, br)]
    beta = sum((v * v for v in bb), flint.arb(0))
    gamma = sum((v * flint.arb(float(x), float(e)) for v, x, e in zip(bb, r, rr)), flint.arb(0))
    if not beta > 0:
        return False
    a = np.array([_upper((abs(flint.arb(float(x))) + float(e)) / beta) for x, e in zip(r, rr)])
    g = _upper(abs(gamma) / (beta * beta))
    mu = _inflate(np.abs(b) + br, 1)
    T = np.outer(a, mu)
    Rp = _inflate(T + T.T + g * np.outer(mu, mu), 3)
    K, Kr = enclose_product(A.T, Ar.T, P, Rp)
    Qm = -(K + K.T)
    Qr = _inflate(Kr + Kr.T + 2.0 ** -52 * np.abs(Qm), 3)
    return bool(n and prove_spd_float(P, Rp)[0] and prove_spd_float(Qm, Qr)[0])


def _re_g_float(A, Ar, b, br, c, cr, omega: float) -> Optional[flint.arb]:
    """Rigorous enclosure of Re G(j omega) = Re cᵀ(j omega I - A)⁻¹b for every realization
    in the enclosure (float omega, taken exactly), by :func:`verified_solve` of the real
    form [[-A, -omega I], [omega I, -A]] [x_r; x_i] = [b; 0] (so Re G = cᵀx_r; for omega = 0
    only -A x = b); None when the verification fails."""
    n = b.size
    if omega == 0:
        M, Mr, rhs, rhs_r = -A, Ar, b, br
    else:
        W = omega * np.eye(n)
        M = np.block([[-A, -W], [W, -A]])
        Z = np.zeros((n, n))
        Mr = np.block([[Ar, Z], [Z, Ar]])
        rhs, rhs_r = np.concatenate([b, np.zeros(n)]), np.concatenate([br, np.zeros(n)])
    sol = verified_solve(M, Mr, rhs, rhs_r)
    if sol is None:
        return None
    x, xr = sol
    return sum((flint.arb(float(cv), float(ce)) * flint.arb(float(xv), float(xe))
                for cv, ce, xv, xe in zip(c, cr, x[:n], xr[:n])), flint.arb(0))


def _decide_enclosed(enc: _Enclosed, witness: bool = True) -> tuple:
    """Float-first decision for a realization with cᵀb != 0 (relative degree 1).

    Returns ``("kyp-certificate", method)`` (SPR proved), ``("witness", w, re)`` (not SPR:
    Re G(jw) = re < 0 proved; only sought when ``witness``) or ``(None,)`` (undecided: the
    caller runs the exact test).
    The certificate: float candidate P (:func:`_pr_riccati`) on the balanced realization,
    proved by :func:`_certify_float` (53-bit floating point with rigorous error bounds);
    if that is inconclusive, retried by :func:`_certify_kyp` (128-bit ball arithmetic on
    the exact entries).  The witness: candidates from the Rosenbrock pencil, Re G(jw*) < 0
    proved by :func:`_re_g_float`, retried in 64-bit acb (:func:`_re_g_ball`).
    """
    scale, As, Asr, bs, bsr, cs, csr = _balanced(enc)
    Pc = _pr_riccati(As, bs, cs)
    if Pc is not None:
        if _certify_float(As, Asr, bs, bsr, cs, csr, Pc):
            return ("kyp-certificate", "floating point with rigorous error bounds "
                    "(Rump's isspd for P > 0 and Q > 0)")
        if enc.exact is not None:
            Aq, bq, cq = enc.exact()
            cert = _certify_kyp(Aq, bq, cq, Pc, _qmat(np.diag(1.0 / scale)),
                                _qmat(np.diag(scale)), prec=128)
            if cert["ok"]:
                return "kyp-certificate", cert["method"]
    if not witness:
        return (None,)
    n = bs.size
    zeros = _pencil_zeros(As, bs, cs)
    top = float(zeros[-1]) if zeros.size and zeros[-1] > 0 else 1.0
    pts = np.concatenate([[0.0], zeros, [2 * top]])
    vals = []
    for w in [0.0] + list((pts[:-1] + pts[1:]) / 2):
        try:
            vals.append((float(np.real(cs @ np.linalg.solve(1j * w * np.eye(n) - As, bs))), w))
        except np.linalg.LinAlgError:
            continue
    for val, w in sorted(vals)[:3]:   # the three most negative candidates
        if not val < 0:
            break
        w = float(f"{w:.8g}")
        ball = _re_g_float(As, Asr, bs, bsr, cs, csr, w)
        if (ball is None or not ball < 0) and enc.exact is not None:
            try:
                ball = _re_g_ball(*enc.exact(), Fraction(w))
            except ZeroDivisionError:
                continue
        if ball is not None and ball < 0:
            return "witness", w, float(ball.mid())
    return (None,)


def _relative_degree_ss(Aq, bq, cq) -> int:
    """Smallest k >= 1 with cᵀA^{k-1}b != 0 (exact); n + 1 when G = 0."""
    v = bq
    for k in range(1, Aq.nrows() + 1):
        if (cq.transpose() * v)[0, 0] != 0:
            return k
        v = Aq * v
    return Aq.nrows() + 1


def _fast_result(decision: tuple, lim: float, **fields) -> SPRResult:
    """The SPRResult of a decided ``_decide_enclosed`` (fields not computed: None/empty)."""
    base = dict(relative_degree=1, limit_at_infinity=lim, omega_ref=1.0, violation_bands=(),
                touching_omegas=(), G=None, reduced=None, cancelled=(), p_x=(), margin=None,
                margin_omega=None, witness_root=None) | fields
    if decision[0] == "kyp-certificate":
        return SPRResult(holds=True, is_weak_spr=True, is_pr=True, hurwitz=True,
                         reason=("SPR: KYP certificate P = P^T > 0, A^T P + P A < 0, P b = c "
                                 f"proved ({decision[1]}); lim w^2 Re G(jw) = -c^T A b = "
                                 f"{lim:.6g}"),
                         failed_condition=None, witness_omega=None, re_at_witness=None,
                         hidden_modes_stable=True, route="kyp-certificate", **base)
    _, w, re = decision
    return SPRResult(holds=False, is_weak_spr=False, is_pr=False,
                     reason=(f"Re G(jw) = {re:.6g} < 0 at w = {w:.6g} rad/s (proved rigorously "
                             "on the exact realization)"),
                     failed_condition="re_positive", witness_omega=w, re_at_witness=re,
                     route="witness", **(dict(hurwitz=None, hidden_modes_stable=None) | base))


def _limit_ss(enc: _Enclosed) -> float:
    """lim w^2 Re G(jw) = -cᵀA b (relative degree 1), rounded from a rigorous enclosure."""
    Ab, Abr = enclose_product(enc.A, enc.Ar, enc.b[:, None], enc.br[:, None])
    val = sum((flint.arb(float(cv), float(ce)) * flint.arb(float(x), float(e))
               for cv, ce, x, e in zip(enc.c, enc.cr, Ab.ravel(), Abr.ravel())), flint.arb(0))
    return -float(val.mid())
