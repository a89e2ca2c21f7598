"""Float candidates and their exact confirmation: a KYP solution from a Riccati equation, the zeros of the
Rosenbrock pencil (frequency witnesses), confirmed in rationals or ball arithmetic; never a verdict by themselves."""

from __future__ import annotations

from fractions import Fraction
from typing import Optional

import flint
import numpy as np
import scipy.linalg as sla

from ...proofs.exact import (
    EXACT_LDL_MAX_ORDER,
    prove_lyapunov_pair,
    prove_positive_definite,
)
from ...proofs.exact import float_matrix as _fmat
from ...proofs.exact import fmpq_matrix as _qmat
from ..linear import fmpq_of

__all__ = []


# ----------------------------------------------------------------------------------------
# float candidates (Riccati, Rosenbrock pencil) and their exact confirmation
# ----------------------------------------------------------------------------------------

#: Relative sizes of E in the reduced positive-real Riccati equation, tried in turn.
_RICCATI_ETAS = (1e-2, 1e-5)


def _care(A, B, Q, R, S) -> Optional[np.ndarray]:
    """Symmetric X with AᵀX + XA - (XB + S)R⁻¹(BᵀX + Sᵀ) + Q = 0 (float), from the stable
    invariant subspace [U1; U2] of the Hamiltonian [[Ã, -BR⁻¹Bᵀ], [-(Q - SR⁻¹Sᵀ), -Ãᵀ]],
    Ã = A - BR⁻¹Sᵀ (ordered real Schur form, X = U2 U1⁻¹).  None when the Hamiltonian
    has eigenvalues on (or numerically near) the imaginary axis or U1 is singular."""
    n = A.shape[0]
    Ri = np.linalg.inv(R)
    At = A - B @ Ri @ S.T
    H = np.block([[At, -B @ Ri @ B.T], [-(Q - S @ Ri @ S.T), -At.T]])
    try:
        _, U, k = sla.schur(H, sort="lhp")
        if k != n:
            return None
        X = np.linalg.solve(U[:n, :n].T, U[n:, :n].T).T
    except (np.linalg.LinAlgError, ValueError):
        return None
    return (X + X.T) / 2 if np.all(np.isfinite(X)) else None


def _pr_riccati(A: np.ndarray, b: np.ndarray, c: np.ndarray) -> Optional[np.ndarray]:
    """Float candidate of the KYP certificate (33)-(34): P = Pᵀ with P b = c to rounding
    and AᵀP + PA ≺ 0, from a reduced positive-real Riccati equation; None if none found.

    Derivation.  With k = argmax |b_k| and the exact change of basis T = I - (b - e_k)e_kᵀ/b_k
    (T b = e_k, T⁻¹ = I + (b - e_k)e_kᵀ), P = Tᵀ P̂ T satisfies P b = c iff column k of P̂
    is ĉ = T⁻ᵀc, so only the block P₁₁ (rows/columns ≠ k) is free.  Writing
    Â = T A T⁻¹ in the same blocks, M = ÂᵀP̂ + P̂Â has the constant corner
    m₂₂ = 2 cᵀA b and is affine in P₁₁; for m₂₂ < 0 (SPR implies
    lim ω² Re G(jω) = -cᵀAb > 0) the Schur complement makes M ≺ 0 equivalent to the
    Riccati inequality A₁₁ᵀP₁₁ + P₁₁A₁₁ + Q₀ + (P₁₁a₁₂ + v)(P₁₁a₁₂ + v)ᵀ/|m₂₂| ≺ 0,
    Q₀ = a₂₁ᵀĉ₁ᵀ + ĉ₁a₂₁, v = A₁₁ᵀĉ₁ + ĉ_k a₂₁ᵀ + a₂₂ĉ₁.  Its equality version with
    "+ E" (E = η I ≻ 0) is a standard continuous algebraic Riccati equation (solved by
    :func:`_care` with X = -P₁₁); any solution gives M = ... ≺ 0 with the Schur
    complement -E, i.e. AᵀP + PA ≺ 0, and P ≻ 0 follows (Lyapunov) when A is Hurwitz.
    This is the positive-real lemma (Anderson & Vongpanitlerd, *Network Analysis and
    Synthesis*, 1973, Sec. 5.2; Khalil, *Nonlinear Systems*, 3rd ed., Lemmas 6.2-6.3)
    with the equality P b = c built in instead of regularised.  η runs through
    ``_RICCATI_ETAS``; the first candidate whose P and Q pass a float eigenvalue check
    is returned (the proof is done afterwards, exactly).
    """
    n = b.size
    k = int(np.argmax(np.abs(b)))
    if b[k] == 0:
        return None
    ek = np.eye(n)[k]
    T = np.eye(n) - np.outer(b - ek, ek) / b[k]
    Ti = np.eye(n) + np.outer(b - ek, ek)
    Ah, ch = T @ A @ Ti, Ti.T @ c
    idx = [i for i in range(n) if i != k]
    m22 = 2 * float(c @ A @ b)
    if not m22 < 0:
        return None
    if n == 1:
        return np.array([[c[0] / b[0]]])
    A11, a12, a21, a22 = Ah[np.ix_(idx, idx)], Ah[idx, k], Ah[k, idx], Ah[k, k]
    c1, ck = ch[idx], ch[k]
    v = A11.T @ c1 + ck * a21 + a22 * c1
    Q0 = np.outer(a21, c1) + np.outer(c1, a21)
    scale = np.linalg.norm(Q0 + np.outer(v, v) / -m22) or 1.0
    for eta in _RICCATI_ETAS:
        X = _care(A11, a12[:, None], -(Q0 + eta * scale * np.eye(n - 1)), np.array([[-m22]]),
                  -v[:, None])
        if X is None:
            continue
        Ph = np.empty((n, n))
        Ph[np.ix_(idx, idx)] = -X
        Ph[idx, k] = Ph[k, idx] = c1
        Ph[k, k] = ck
        P = T.T @ Ph @ T
        P = (P + P.T) / 2
        Q = -(A.T @ P + P @ A)
        if np.linalg.eigvalsh(P)[0] > 0 and np.linalg.eigvalsh((Q + Q.T) / 2)[0] > \
                1e-12 * np.abs(Q).max():
            return P
    return None


def _certify_kyp(Aq, bq, cq, Pf: np.ndarray, Sq, Wq, prec: Optional[int] = None) -> dict:
    """Exact confirmation of a float KYP candidate ``Pf`` given in the coordinates
    x_f = S x of the exact realization (Aq, bq, cq) (``Wq`` ~ S⁻¹, x = W x_f; S, W
    rational, approximate inverses: the proof never uses S W = I).  P = SᵀP_fS is
    projected exactly onto P b = c (S-weighted, :func:`_project_weighted`); then P ≻ 0
    and Q = -(AᵀP + PA) ≻ 0 are proved on WᵀPW and WᵀQW (congruence by any W preserves
    definiteness, and WᵀMW ≻ 0 forces W nonsingular): exact LDLᵀ for n ≤ 12, else
    :func:`prove_lyapunov_pair` in ball arithmetic of ``prec`` bits (default 128 + 8n:
    W may be the ill-conditioned modal basis of a companion form).

    Returns a dict with ``ok``, ``method`` and the fields of :class:`KYPResult`
    (P, Q in the exact realization; P_f, Q_f = WᵀPW, WᵀQW; pivots or margins; decay rate).
    """
    n = Pf.shape[0]
    Pr = _qmat((Pf + Pf.T) / 2)
    Pq = _project_weighted(Sq.transpose() * Pr * Sq, bq, cq, Sq)
    if n <= EXACT_LDL_MAX_ORDER:
        Qq = -(Aq.transpose() * Pq + Pq * Aq)
        Pw, Qw = Wq.transpose() * Pq * Wq, Wq.transpose() * Qq * Wq
        ok_p, piv_p, method = prove_positive_definite(Pw)
        ok_q, piv_q, _ = prove_positive_definite(Qw)
        P_f, Q_f, P, Q = _fmat(Pw), _fmat(Qw), _fmat(Pq), _fmat(Qq)
    else:
        prec = prec or 128 + 8 * n
        ok_p, ok_q, piv_p, piv_q, P_f, Q_f = prove_lyapunov_pair(Aq, Pq, Wq, prec)
        P, A = _fmat(Pq), _fmat(Aq)
        Q = -(A.T @ P + P @ A)
        method = f"congruence + Gershgorin in {prec}-bit ball arithmetic"
    try:
        decay = float(sla.eigh(Q_f, P_f, eigvals_only=True)[0])
    except (np.linalg.LinAlgError, ValueError):
        decay = None
    return dict(ok=bool(ok_p and ok_q), method=method, P=P, Q=Q, P_f=P_f, Q_f=Q_f,
                ldl_min_pivot_P=piv_p, ldl_min_pivot_Q=piv_q, decay_rate=decay)


def _pencil_zeros(A: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Frequencies w >= 0 (floats, ascending) where Re G(jw) = 0 for G = cᵀ(sI - A)⁻¹b:
    the finite imaginary-axis eigenvalues of the Rosenbrock pencil of G(s) + G(-s),
    M = [[A, 0, b], [0, -Aᵀ, -c], [cᵀ, bᵀ, 0]], N = diag(I, I, 0) (float candidate only)."""
    n = b.size
    M = np.zeros((2 * n + 1, 2 * n + 1))
    M[:n, :n], M[n:2 * n, n:2 * n] = A, -A.T
    M[:n, -1], M[n:2 * n, -1], M[-1, :n], M[-1, n:2 * n] = b, -c, c, b
    N = np.diag([1.0] * (2 * n) + [0.0])
    ev = sla.eig(M, N, right=False)
    ev = ev[np.isfinite(ev)]
    scale = max(1.0, float(np.abs(ev).max())) if ev.size else 1.0
    axis = ev[np.abs(ev.real) <= 1e-7 * scale]
    return np.unique(np.round(np.abs(axis.imag), 12))


def _re_g_ball(Aq, bq, cq, omega: Fraction) -> flint.arb:
    """Rigorous enclosure of Re G(j omega) = Re cᵀ(j omega I - A)⁻¹ b (64-bit acb ball
    arithmetic from the exact entries; omega rational)."""
    n = Aq.nrows()
    w = flint.acb(flint.arb(fmpq_of(omega))) * flint.acb(0, 1)
    with flint.ctx.workprec(64):
        M = flint.acb_mat(n, n, [(w if i == j else 0) - flint.acb(flint.arb(Aq[i, j]))
                                 for i in range(n) for j in range(n)])
        x = M.solve(flint.acb_mat(n, 1, [flint.acb(flint.arb(bq[i, 0])) for i in range(n)]))
        g = sum((flint.acb(flint.arb(cq[i, 0])) * x[i, 0] for i in range(n)), flint.acb(0))
    return g.real


def _same_block(W: np.ndarray, j: int) -> bool:
    """Columns j, j+1 of the modal basis are Re v, Im v of one complex pole
    (the Im column starts with 0 since v_0 = 1)."""
    return W[0, j + 1] == 0.0 and W[0, j] == 1.0


def _project_weighted(P: flint.fmpq_mat, b: flint.fmpq_mat, c: flint.fmpq_mat,
                      S: flint.fmpq_mat) -> flint.fmpq_mat:
    """Exact symmetric P' with P' b = c, nearest to P in the S-weighted Frobenius norm
    (the Frobenius norm of the well-conditioned coordinates x_f = S x):
    P' = P + (r u^T + u r^T)/beta - (b^T r) u u^T / beta^2,  r = c - P b,
    u = S^T S b, beta = b^T S^T S b."""
    r = c - P * b
    u = S.transpose() * (S * b)
    beta = (b.transpose() * u)[0, 0]
    gamma = (b.transpose() * r)[0, 0]
    return P + (r * u.transpose() + u * r.transpose()) * (1 / beta) \
        - u * u.transpose() * (gamma / (beta * beta))
