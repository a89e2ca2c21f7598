"""The KYP certificate (33)-(34) of an SPR Ḡ: P = Pᵀ ≻ 0, Q ≻ 0 with AᵀP + PA = −Q, Pb = cᵀ, found by a Riccati
candidate or an LMI (cvxpy + Clarabel) in well-conditioned coordinates and proved in exact rationals."""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from fractions import Fraction
from typing import TYPE_CHECKING, Optional, Sequence

import flint
import numpy as np
import scipy.linalg as sla

from ...core.errors import InputError, SolverError
from ...core.jsonable import dataclass_to_dict
from ...core.verdict import Verdict
from ...proofs.exact import float_matrix as _fmat
from ...proofs.exact import fmpq_matrix as _qmat
from ...proofs.exact import rational_of_ball as _rational
from ..linear import Realization, companion_realization
from ..polynomials import degree, hurwitz_test, integer_poly, to_fmpq
from ..transfer import _unpack_statespace, as_rational, is_statespace
from .candidates import _certify_kyp, _pr_riccati, _same_block
from .decision import spr_test, spr_test_ss
from .result import SPRResult
from .routes import _float_array

if TYPE_CHECKING:
    from ...core.types import Coefficients

__all__ = ["KYPResult", "kyp_certificate"]


# ----------------------------------------------------------------------------------------
# KYP certificate, eqs. (33)-(34)
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, repr=False)
class KYPResult(Verdict):
    """KYP certificate of eqs. (33)-(34): P = P^T > 0, A^T P + P A = -Q, Q > 0, P b = c.

    Attributes
    ----------
    holds : bool or None
        True: certified; False: no such P (``infeasible``); None: undecided or not
        applicable.  ``method``: ``"exact"`` (exact LDL^T, or an exact impossibility
        argument), ``"proved"`` (ball-arithmetic LDL^T for n > 12) or ``"numeric"``
        (Clarabel's LMI optimum, when that alone decided it).
    status : str
        Derived from ``holds`` (read-only, the old spelling):
        ``"certified"`` (P > 0 and Q > 0 proved rigorously, P b = c exactly: see
        :func:`kyp_certificate`), ``"infeasible"`` (no such P: proved by an exact
        argument when ``infeasible_proved``, else Clarabel's optimum of the LMI with
        cond(P_f) <= kappa is tau* < 0 or the LMI is certified infeasible),
        ``"undecided"`` (solver inaccurate, tau* ~ 0, or the rounding broke the
        proof) or ``"not_applicable"`` (relative degree 0: (33)-(34) are for D = 0).
    A, b, c : ndarray
        The realization of the certificate: for a python-control ``StateSpace`` the given
        realization when a certificate is proved in its own coordinates (``realization``
        says so), else the controllable canonical form of the reduced G (exact; floats
        shown), as in ``ErrorDynamics.realization``.
    P, Q : ndarray or None
        Floats of the exact rational certified matrices, in those coordinates.
    decay_rate : float or None
        lambda_min(P^{-1} Q) (coordinate free): V = x^T P x decays at least like
        exp(-decay_rate t) for the unforced system.
    tau, kappa : float
        Scale-free LMI optimum tau*/kappa (lower bound on lambda_min(Q)/lambda_max(P)
        in the well-conditioned coordinates, over cond(P_f) <= kappa) and that kappa.
    residual_Pb_c, min_eig_P, min_eig_Q : float
        Floating-point re-check of the solver's P_f (relative residual of P b = c,
        smallest eigenvalues).
    ldl_min_pivot_P, ldl_min_pivot_Q : float or None
        Smallest pivots of the LDL^T that proves W^T P W > 0 and W^T Q W > 0.
    frequency : SPRResult
        The exact frequency-domain verdict; ``agrees`` compares.  When SPR fails
        ``witness_omega`` / ``re_at_witness`` carry its witness.
    route : str or None
        ``"riccati"`` (the float candidate of the reduced positive-real Riccati
        equation, :func:`_pr_riccati`, proved exactly) or ``"sdp"`` (the LMI fallback).
    realization, T, P_f, Q_f : str, ndarray
        The well-conditioned realization x = T x_f in which the certificate is
        delivered (``realization`` names it: real modal form with |b_f| = |c_f| per
        mode, or balanced), and P_f = TᵀPT, Q_f = TᵀQT there (floats of the matrices
        proved positive definite; they pass a float eigenvalue check, unlike P in the
        companion form at high order).  (A, b, c, P, Q) stay the companion form (32)
        of the paper, which Theorem 3's bound (49) uses.
    """

    holds: Optional[bool]
    method: str
    reason: str
    solver_status: Optional[str]
    A: Optional[np.ndarray]
    b: Optional[np.ndarray]
    c: Optional[np.ndarray]
    P: Optional[np.ndarray]
    Q: Optional[np.ndarray]
    decay_rate: Optional[float]
    tau: Optional[float]
    kappa: float
    residual_Pb_c: Optional[float]
    min_eig_P: Optional[float]
    min_eig_Q: Optional[float]
    ldl_min_pivot_P: Optional[float]
    ldl_min_pivot_Q: Optional[float]
    infeasible_proved: bool
    frequency: SPRResult
    agrees: Optional[bool]
    witness_omega: Optional[float]
    re_at_witness: Optional[float]
    solve_time: float
    route: Optional[str] = None
    realization: Optional[str] = None
    T: Optional[np.ndarray] = None
    P_f: Optional[np.ndarray] = None
    Q_f: Optional[np.ndarray] = None

    _key_numbers = ("decay_rate", "tau", "ldl_min_pivot_P", "ldl_min_pivot_Q")

    @property
    def status(self) -> str:
        """``"certified"``, ``"infeasible"``, ``"undecided"`` or ``"not_applicable"``."""
        if self.holds is not None:
            return "certified" if self.holds else "infeasible"
        return "not_applicable" if self.frequency.relative_degree == 0 else "undecided"

    @property
    def witness(self) -> Optional[dict]:
        if self.holds or self.witness_omega is None:
            return None
        return {"omega": self.witness_omega, "re_G": self.re_at_witness}

    def summary(self) -> str:
        lines = [f"KYP (33)-(34): {self.status} -- {self.reason}"]
        if self.P is not None:
            lines.append(f"  decay rate lambda_min(P^-1 Q) = {self.decay_rate:.4g}, "
                         f"min LDL pivot P = {self.ldl_min_pivot_P:.3g}, "
                         f"Q = {self.ldl_min_pivot_Q:.3g}")
        if self.agrees is False:
            lines.append("  DISAGREEMENT with the exact frequency test: "
                         f"{self.frequency.reason}")
        return "\n".join(lines)

    def to_control(self):
        """The realization (A, b, cᵀ, 0) the certificate is about, as a python-control
        ``StateSpace`` (None when no realization was built)."""
        if self.A is None:
            return None
        import control

        return control.ss(self.A, self.b[:, None], self.c[None, :], [[0.0]])

    def to_dict(self) -> dict:
        return dataclass_to_dict(self) | {"status": self.status} | self.protocol_dict()


def _modal_transform(den: tuple) -> Optional[tuple]:
    """(S, W) floats-of-rationals, W ~ V = [Re v_i, Im v_i] (v_i = [1, l_i, ..,
    l_i^(n-1)], l_i the certified poles), S ~ V^{-1}, from high-precision ball
    arithmetic.  None when a pole is repeated or the inversion fails."""
    n = degree(den)
    dz = integer_poly(to_fmpq(den))
    prec = 64 + 8 * n
    with flint.ctx.workprec(prec):
        rts = dz.complex_roots()
        if any(m > 1 for _, m in rts):
            return None
        cols = []
        for z, _ in rts:
            if z.imag == 0 or z.imag > 0:
                powers = [z ** k for k in range(n)]
                cols.append([p.real for p in powers])
                if z.imag != 0:
                    cols.append([p.imag for p in powers])
        V = flint.arb_mat([[cols[j][i] for j in range(n)] for i in range(n)])
        try:
            Vi = V.inv()
        except ZeroDivisionError:
            return None
        bits = 64 + 4 * n
        W = [[_rational(V[i, j], bits) for j in range(n)] for i in range(n)]
        S = [[_rational(Vi[i, j], bits) for j in range(n)] for i in range(n)]
    return S, W


def _balancing(A: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple:
    """(S, W = S^{-1}) floats: balanced realization (square-root method), or a
    diagonal power-of-2 scaling when the Gramians are numerically singular."""
    try:
        Wc = sla.solve_continuous_lyapunov(A, -np.outer(b, b))
        Wo = sla.solve_continuous_lyapunov(A.T, -np.outer(c, c))
        Lc = np.linalg.cholesky((Wc + Wc.T) / 2)
        Lo = np.linalg.cholesky((Wo + Wo.T) / 2)
        U, sig, Vt = np.linalg.svd(Lo.T @ Lc)
        if sig[-1] > 1e-13 * sig[0]:
            S = np.diag(sig ** -0.5) @ U.T @ Lo.T
            W = Lc @ Vt.T @ np.diag(sig ** -0.5)
            if np.all(np.isfinite(S)) and np.linalg.cond(S) < 1e12:
                return S, W
    except (np.linalg.LinAlgError, ValueError):
        pass
    _, (scale, _) = sla.matrix_balance(A, permute=False, separate=True)
    return np.diag(1.0 / scale), np.diag(scale)


def _coordinates(comp) -> tuple:
    """Rational (S, W, name) with W ~ S^{-1} making x_f = S x_c a well-conditioned state.

    S ~ real modal transform with |b_f| = |c_f| per mode (power-of-2 scaling);
    balanced realization when a pole is repeated.  S and W are only *approximately*
    inverse: they serve the numerics; the proof never relies on S W = I.
    """
    n = comp.A.shape[0]
    modal = _modal_transform(tuple(Fraction(1) for _ in range(1)) + tuple(
        -comp.A_exact[n - 1][n - 1 - j] for j in range(n))) if n > 1 else None
    if modal is None:
        S, W = _balancing(comp.A, comp.b, comp.c)
        return _qmat([[Fraction(float(v)) for v in r] for r in S]), \
            _qmat([[Fraction(float(v)) for v in r] for r in W]), \
            "balanced realization (square-root method; diagonal scaling if singular)"
    S, W = modal
    Sf = np.array([[float(v) for v in r] for r in S])
    Wf = np.array([[float(v) for v in r] for r in W])
    bf, cf = Sf @ comp.b, Wf.T @ comp.c
    scale = []
    j = 0
    while j < n:  # a complex pair occupies two consecutive columns with equal scaling
        size = 2 if j + 1 < n and _same_block(Wf, j) else 1
        nb, nc = np.linalg.norm(bf[j:j + size]), np.linalg.norm(cf[j:j + size])
        d = Fraction(2) ** round(0.5 * math.log2(nb / nc)) if nb > 0 and nc > 0 else Fraction(1)
        scale += [d] * size
        j += size
    S = [[S[i][k] / scale[i] for k in range(n)] for i in range(n)]
    W = [[W[i][k] * scale[k] for k in range(n)] for i in range(n)]
    return _qmat(S), _qmat(W), "real modal form of the certified poles (|b_f| = |c_f| per mode)"


def _solve_kyp_lmi(A, b, c, kappa):
    """maximize tau s.t. X >= I, tr X <= kappa, -(A^T X + X A) >= tau I, X b = s c, s >= 0.

    Returns (status, tau*/kappa, P = X/s or None).  tau*/kappa is scale free: a
    lower bound on lambda_min(Q)/lambda_max(P) over P with cond(P) <= kappa; it is
    -inf when Clarabel proves the constraints without the Lyapunov one infeasible
    (b and c too far from parallel for X b = s c with cond(X) <= kappa).
    """
    import cvxpy as cp

    n = A.shape[0]
    Xv = cp.Variable((n, n), symmetric=True)
    s = cp.Variable()
    tau = cp.Variable()
    I = np.eye(n)
    L = A.T @ Xv + Xv @ A
    cons = [Xv >> I, cp.trace(Xv) <= kappa, -(L + L.T) / 2 >> tau * I, Xv @ b == s * c,
            s >= 0]
    prob = cp.Problem(cp.Maximize(tau), cons)
    try:
        with warnings.catch_warnings():  # an inaccurate status is handled below
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as exc:
        raise SolverError(f"Clarabel failed on the KYP LMI: {exc}") from exc
    if prob.status == cp.INFEASIBLE:  # certified by Clarabel: no X at all for this kappa
        return prob.status, -math.inf, None
    if prob.status != cp.OPTIMAL or tau.value is None:
        return prob.status, None, None
    P = None
    if s.value is not None and s.value > 0:
        P = Xv.value / float(s.value)
        P = (P + P.T) / 2
    return prob.status, float(tau.value) / kappa, P


def _given_coordinates(num, den, frequency: Optional[SPRResult], t0: float) -> Optional[KYPResult]:
    """The KYP certificate of a python-control ``StateSpace`` in the user's own coordinates, or None.

    The float candidate of the positive-real Riccati equation (:func:`_pr_riccati`) on the given (A, b, c),
    proved exactly for the given entries taken exactly (:func:`_certify_kyp` with S = W = I); the frequency
    verdict is :func:`spr_test_ss` of the same realization.  None when the input is not a state-space model
    (or has D ≠ 0) or no candidate is proved there: :func:`kyp_certificate` then takes its other routes.
    """
    if den is not None or not is_statespace(num):
        return None
    A, b, c, d = _unpack_statespace(num, None, None, None)
    Af, bf, cf = _float_array(A), _float_array(b), _float_array(c)
    if Af is None or bf is None or cf is None or d != 0 or Af.ndim != 2 or bf.size != Af.shape[0]:
        return None
    bf, cf = bf.ravel(), cf.ravel()
    P = _pr_riccati(Af, bf, cf)
    if P is None:
        return None
    n = bf.size
    Aq, bq, cq = _qmat(Af), _qmat(bf[:, None]), _qmat(cf[:, None])
    identity = _qmat(np.eye(n))
    cert = _certify_kyp(Aq, bq, cq, P, identity, identity)
    if not cert["ok"]:
        return None
    freq = frequency if frequency is not None else spr_test_ss(Af, bf, cf, 0)
    Q = -(Af.T @ P + P @ Af)
    agrees = freq.holds is True
    reason = (f"P = P^T > 0 and Q > 0 proved by {cert['method']} in the given coordinates (candidate: "
              "positive-real Riccati equation); P b = c holds exactly")
    if not agrees:
        reason += f" -- DISAGREES with the exact test ({freq.reason})"
    return KYPResult(holds=True, method="exact" if cert["method"].startswith("exact") else "proved", reason=reason,
                     solver_status=None, A=Af, b=bf, c=cf, P=cert["P"], Q=cert["Q"], P_f=cert["P_f"],
                     Q_f=cert["Q_f"], decay_rate=cert["decay_rate"], tau=None, kappa=1.0,
                     residual_Pb_c=float(np.linalg.norm(P @ bf - cf) / np.linalg.norm(cf)),
                     min_eig_P=float(np.linalg.eigvalsh(P)[0]), min_eig_Q=float(np.linalg.eigvalsh((Q + Q.T) / 2)[0]),
                     ldl_min_pivot_P=cert["ldl_min_pivot_P"], ldl_min_pivot_Q=cert["ldl_min_pivot_Q"],
                     infeasible_proved=False, frequency=freq, agrees=agrees, witness_omega=freq.witness_omega,
                     re_at_witness=freq.re_at_witness, solve_time=time.perf_counter() - t0, route="riccati",
                     realization="the given state-space realization", T=np.eye(n))


def kyp_certificate(num: Coefficients, den: Optional[Coefficients] = None, *,
                    kappas: Sequence[float] = (1e2, 1e4, 1e6), tol: float = 1e-9,
                    frequency: Optional[SPRResult] = None) -> KYPResult:
    """Find and rigorously verify the KYP certificate (33)-(34) for G = N/D.

    Realization: (A, b, c) = controllable canonical form of the reduced G, exact
    (the realization (32) of :func:`nmpnn_design.error_dynamics.linear.error_dynamics`).  The LMI
    is solved in well-conditioned coordinates x_f = S x (S ~ real modal
    transform, rational): with cvxpy + Clarabel, ``maximize tau`` subject to
    ``X >= I``, ``tr X <= kappa``, ``-(A_f^T X + X A_f) >= tau I``, ``X b_f = s c_f``,
    ``s >= 0``; P_f = X/s has cond <= kappa and tau/kappa is a lower bound on
    lambda_min(Q)/lambda_max(P) (the margin maximised).  P b = c is kept as an
    *equality* (D = 0: the block LMI form would be infeasible by construction).
    kappa runs through ``kappas`` (best conditioned first) until a proof succeeds.

    Proof: P = S^T P_f S in exact rationals, projected exactly onto
    {P = P^T : P b = c}; Q = -(A^T P + P A) exact; W^T P W and W^T Q W (W ~ S^{-1},
    rational; congruence by any W preserves definiteness, and positive
    definiteness of W^T M W forces W nonsingular) are proved positive definite by
    exact LDL^T (n <= 12) or ball-arithmetic LDL^T.  Every solver status is
    checked and the float P_f re-checked (residual, eigenvalues).

    Parameters
    ----------
    num, den : see :func:`spr_test`; a python-control ``StateSpace`` is converted exactly
        on its realization (:func:`nmpnn_design.error_dynamics.transfer.statespace_tf`; hidden modes kept
        as common factors) and the certificate is built on the controllable canonical
        form of the reduced exact TF (``to_control()`` gives that realization back).
    kappas : sequence of float > 1
        Condition-number bounds tried in turn.
    tol : float
        tau*/kappa <= -tol (at the largest kappa) is reported ``"infeasible"``
        (no P with cond(P_f) <= kappa), |tau*/kappa| < tol ``"undecided"``.
    frequency : SPRResult, optional
        Precomputed exact test of the same G (computed when omitted).

    Returns
    -------
    KYPResult
        P, Q in the coordinates of (A, b, c); compared with the exact frequency
        test (``agrees``); when SPR fails it carries the frequency-domain witness.
    """
    kappas = _checked_kappas(kappas)
    t0 = time.perf_counter()
    given = _given_coordinates(num, den, frequency, t0)
    if given is not None:
        return given
    G = as_rational(num, den, "G")
    freq = frequency if frequency is not None else spr_test(G)
    result = _KYPAssembly(freq, t0, kappas[-1])
    ruled_out = _ruled_out(result, freq)
    if ruled_out is not None:
        return ruled_out
    red = freq.reduced
    comp = companion_realization(red)
    cb = float(red.num[0] / red.den[0])  # c^T b = lim s G(s)
    if cb <= 0:
        return result("infeasible", f"c^T b = {cb:.6g} <= 0: P b = c gives b^T P b = c^T b, "
                      "impossible for P > 0", True, A=comp.A, b=comp.b, c=comp.c)
    k = _kyp_coordinates(comp)
    riccati = _riccati_route(result, k)
    if riccati is not None:
        return riccati
    tried = []
    for kappa in kappas:
        try:
            status, that, Pf = _solve_kyp_lmi(k.Af, k.bf, k.cf, kappa)
        except SolverError as exc:            # a failed solve decides nothing: the next kappa, else undecided
            status, that, Pf = f"solver error ({exc})", None, None
        tried.append((kappa, status, that))
        if that is None or that < tol or Pf is None:
            continue
        return _sdp_route(result, k, Pf, status, that, kappa)
    return _lmi_verdict(result, tried, tol, k.base)


def _checked_kappas(kappas) -> tuple:
    """``kappas`` of :func:`kyp_certificate` as a tuple of finite numbers > 1 (InputError otherwise)."""
    kappas = tuple(kappas)
    if not kappas or not all(isinstance(k, (int, float)) and math.isfinite(k) and k > 1
                             for k in kappas):
        raise InputError(f"must be finite numbers > 1, got {kappas!r}", "kappas")
    return kappas


@dataclass(frozen=True)
class _KYPAssembly:
    """Builds the :class:`KYPResult` of :func:`kyp_certificate` against the exact frequency
    verdict ``frequency`` (``agrees``, the witness, a DISAGREES note in the reason), timed
    from ``t0``; ``kappa`` is the default condition bound (the largest tried)."""

    frequency: SPRResult
    t0: float
    kappa: float

    def __call__(self, status, reason, proved=False, kappa=None, method="numeric", **kw) -> KYPResult:
        """The result of ``status`` (``"certified"``, ``"infeasible"``, ``"undecided"`` or
        ``"not_applicable"``); ``proved``: decided by an exact argument; ``kw``: KYPResult fields."""
        freq = self.frequency
        agrees = {"certified": freq.holds, "infeasible": not freq.holds}.get(status)
        if proved or status == "not_applicable":
            method = "exact"
        vals = dict(solver_status=None, A=None, b=None, c=None, P=None, Q=None,
                    decay_rate=None, tau=None, residual_Pb_c=None, min_eig_P=None,
                    min_eig_Q=None, ldl_min_pivot_P=None, ldl_min_pivot_Q=None)
        vals.update(kw)
        if agrees is False:
            reason += f" -- DISAGREES with the exact test ({freq.reason})"
        return KYPResult(holds={"certified": True, "infeasible": False}.get(status), method=method,
                         reason=reason,
                         kappa=float(self.kappa if kappa is None else kappa), infeasible_proved=proved,
                         frequency=freq, agrees=agrees, witness_omega=freq.witness_omega,
                         re_at_witness=freq.re_at_witness,
                         solve_time=time.perf_counter() - self.t0, **vals)


def _ruled_out(result: _KYPAssembly, freq: SPRResult) -> Optional[KYPResult]:
    """The verdicts of :func:`kyp_certificate` decided without a realization (G = 0, relative
    degree 0 or >= 2, non-Hurwitz D, unstable hidden mode), or None."""
    red = freq.reduced
    if not red.num:
        return result("infeasible", "G = 0: P b = c = 0 contradicts P > 0", True)
    if freq.relative_degree == 0:
        return result("not_applicable", "relative degree 0: (33)-(34) assume D = 0; use the "
                      "exact frequency test (or the KYP block LMI with D != 0)")
    if not hurwitz_test(red.den).holds:
        return result("infeasible", "A_cl is not Hurwitz, so A^T P + P A = -Q < 0 has no "
                      "P > 0 (Lyapunov)", True)
    if freq.relative_degree >= 2:
        return result("infeasible", f"relative degree {freq.relative_degree}: c^T b = 0, so "
                      "P b = c would give b^T P b = 0, impossible for P > 0", True)
    if not freq.hidden_modes_stable:
        return result("infeasible", "unstable hidden mode: no internally stable realization",
                      True)
    return None


@dataclass(frozen=True)
class _KYPCoordinates:
    """The realization of :func:`kyp_certificate`: the companion form (32) ``comp``, exact
    (Aq, bq, cq), the rational well-conditioned coordinates x_f = S x (Sq, Wq ~ S^{-1},
    named ``name``) and the floats (Af, bf, cf) and W there."""

    comp: Realization
    Aq: flint.fmpq_mat
    bq: flint.fmpq_mat
    cq: flint.fmpq_mat
    Sq: flint.fmpq_mat
    Wq: flint.fmpq_mat
    name: str
    Wf: np.ndarray
    Af: np.ndarray
    bf: np.ndarray
    cf: np.ndarray

    @property
    def base(self) -> dict:
        """The KYPResult fields of the realization (A, b, c, realization, T)."""
        return dict(A=self.comp.A, b=self.comp.b, c=self.comp.c, realization=self.name, T=self.Wf)


def _kyp_coordinates(comp: Realization) -> _KYPCoordinates:
    """The exact companion form (32) and its well-conditioned coordinates (:func:`_coordinates`)."""
    Sq, Wq, name = _coordinates(comp)
    Sf, Wf = _fmat(Sq), _fmat(Wq)
    return _KYPCoordinates(comp=comp, Aq=_qmat(comp.A_exact), bq=_qmat([[v] for v in comp.b_exact]),
                           cq=_qmat([[v] for v in comp.c_exact]), Sq=Sq, Wq=Wq, name=name, Wf=Wf,
                           Af=Sf @ comp.A @ Wf, bf=Sf @ comp.b, cf=Wf.T @ comp.c)


def _float_rechecks(k: _KYPCoordinates, P: np.ndarray) -> dict:
    """The floating-point re-checks of a candidate P_f: relative residual of P b = c and the
    smallest eigenvalues of P_f and of Q_f = -(A_f^T P_f + P_f A_f)."""
    Q = -(k.Af.T @ P + P @ k.Af)
    return dict(residual_Pb_c=float(np.linalg.norm(P @ k.bf - k.cf) / np.linalg.norm(k.cf)),
                min_eig_P=float(np.linalg.eigvalsh(P)[0]),
                min_eig_Q=float(np.linalg.eigvalsh((Q + Q.T) / 2)[0]))


def _proof_fields(cert: dict) -> dict:
    """The KYPResult fields of a :func:`_certify_kyp` proof attempt."""
    return {k: cert[k] for k in ("P", "Q", "P_f", "Q_f", "ldl_min_pivot_P", "ldl_min_pivot_Q",
                                 "decay_rate")}


def _proof_method(cert: dict) -> str:
    """``"exact"`` for an exact LDL^T proof, else ``"proved"`` (ball arithmetic)."""
    return "exact" if cert["method"].startswith("exact") else "proved"


def _riccati_route(result: _KYPAssembly, k: _KYPCoordinates) -> Optional[KYPResult]:
    """The certificate from the float candidate of the positive-real Riccati equation
    (:func:`_pr_riccati`) proved exactly (:func:`_certify_kyp`), or None."""
    Pr = _pr_riccati(k.Af, k.bf, k.cf)
    if Pr is None:
        return None
    cert = _certify_kyp(k.Aq, k.bq, k.cq, Pr, k.Sq, k.Wq)
    if not cert["ok"]:
        return None
    return result("certified", f"P = P^T > 0 and Q > 0 proved by {cert['method']} "
                  "(candidate: positive-real Riccati equation); P b = c holds exactly",
                  method=_proof_method(cert), route="riccati", **_float_rechecks(k, Pr),
                  **k.base, **_proof_fields(cert))


def _sdp_route(result: _KYPAssembly, k: _KYPCoordinates, Pf: np.ndarray, status: str,
               that: float, kappa: float) -> KYPResult:
    """Certified or undecided: the exact proof (:func:`_certify_kyp`) of the LMI's P_f
    (optimum tau*/kappa = ``that`` >= tol at this ``kappa``), with its float re-checks."""
    cert = _certify_kyp(k.Aq, k.bq, k.cq, Pf, k.Sq, k.Wq)
    fields = dict(k.base, solver_status=status, tau=that, kappa=kappa, route="sdp",
                  **_float_rechecks(k, Pf), **_proof_fields(cert))
    if cert["ok"]:
        return result("certified", f"P = P^T > 0 and Q > 0 proved by {cert['method']} "
                      f"(cond(P_f) <= {kappa:g}); P b = c holds exactly",
                      method=_proof_method(cert), **fields)
    return result("undecided", "the LDL^T proof of P > 0 and Q > 0 failed after "
                  f"rounding (tau*/kappa = {that:.3g}, close to the boundary)", **fields)


def _lmi_verdict(result: _KYPAssembly, tried: list, tol: float, base: dict) -> KYPResult:
    """Infeasible or undecided from the LMI optima ``tried`` ((kappa, status, tau*/kappa) for
    each kappa) when none gave a candidate to prove."""
    optimal = [(k, t) for k, st, t in tried if t is not None]
    if not optimal:
        return result("undecided", "solver status not optimal: "
                      + ", ".join(f"kappa={k:g}: {st}" for k, st, _ in tried),
                      solver_status=tried[-1][1], **base)
    kappa, that = optimal[-1]
    status = next(st for k, st, t in tried if k == kappa)
    if all(t <= -tol for _, t in optimal):
        return result("infeasible", f"LMI optimum tau*/kappa = {that:.3g} < 0 (solver: "
                      f"{status}): no P with cond(P_f) <= {kappa:g} makes Q > 0",
                      solver_status=status, tau=that, kappa=kappa, **base)
    return result("undecided", f"LMI optimum tau*/kappa = {that:.3g} ~ 0 (boundary case)",
                  solver_status=status, tau=that, kappa=kappa, **base)
