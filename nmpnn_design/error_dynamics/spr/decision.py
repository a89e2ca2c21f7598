"""The SPR test (:func:`spr_test` of a transfer function, :func:`spr_test_ss` of a state-space model): the fast
routes of :mod:`.routes` first, the exact test of :mod:`.exact` whenever they do not decide; the ``route`` of the
result says which decided."""

from __future__ import annotations

import dataclasses
import warnings
from fractions import Fraction
from typing import TYPE_CHECKING, Optional

from ...core.validate import positive_number
from ..polynomials import degree, from_fmpq, hurwitz_test, leading, magnitude_squared, real_part_numerator
from ..transfer import RationalTF, _ss_transfer_function, as_rational, is_statespace
from .exact import _margin, _spr_exact
from .result import SPRResult
from .routes import _decide_enclosed, _decide_tf, _fast_result, _limit_ss, _relative_degree_ss, _ss_enclosed

if TYPE_CHECKING:
    from ...core.types import Coefficients

__all__ = ["spr_test", "spr_test_ss", "TF_SPAN_WARNING"]


def _warn_span(G: RationalTF) -> None:
    """Warn when the non-zero coefficients of N or D span more than TF_SPAN_WARNING."""
    span = max((max(abs(c) for c in poly if c) / min(abs(c) for c in poly if c)
                for poly in (G.num, G.den) if any(poly)), default=Fraction(1))
    if span > TF_SPAN_WARNING:
        warnings.warn(f"transfer-function coefficients span {float(span):.3g} (> "
                      f"{TF_SPAN_WARNING:.0e}): the TF is decided exactly as given, but "
                      "rounded coefficients of a converted state-space model may describe "
                      "another system; pass the realization to spr_test_ss", UserWarning,
                      stacklevel=3)


def spr_test(num: Coefficients, den: Optional[Coefficients] = None, *, omega_ref: float = 1.0, margin: bool = True) -> SPRResult:
    """Decide exactly whether G = N/D is strictly positive real.

    Float first, exact always: for coprime N/D of relative degree 1 the verdict is first
    sought on a realization exactly similar to the controllable canonical form (32) by a
    float modal basis (:func:`_tf_modal_enclosed`), by the routes of :func:`spr_test_ss`
    (``"kyp-certificate"``: SPR proved by a KYP certificate; ``"witness"``: Re G(jw*) < 0
    proved).  A certified SPR result carries every field of the exact test (SPR fixes
    them: weak SPR, PR, Hurwitz, no violation band) and, with ``margin=True``, the margin
    computed by the exact critical-point code (the same number as on the Sturm route).
    A witness ends the test only with ``margin=False``; otherwise, and whenever the fast
    routes are inconclusive (near the boundary), the full exact test runs (route
    ``"sturm"``: Routh-Hurwitz and certified root isolation, the definitions of the
    module docstring), which also yields the violation bands and the most negative point.

    Parameters
    ----------
    num, den : coefficient lists (highest power first), or ``num`` a
        python-control ``TransferFunction`` / :class:`RationalTF` / ``(num, den)`` pair.
    omega_ref : float
        Reference frequency of the margin's weight (rad/s).
    margin : bool
        Compute the SPR margin (default).  ``False``: the verdict only (``margin``,
        ``margin_omega`` None on the fast routes; the witness route then leaves
        ``violation_bands`` empty and ``hurwitz`` None).

    Returns
    -------
    SPRResult
        Verdicts, reason, witness, margin, ``route``.  Common factors are cancelled
        exactly; an unstable cancelled factor (hidden mode) makes the verdict
        "not SPR" since no realization of N/D as given is internally stable.

    Raises
    ------
    InputError
        Improper G, zero denominator, non-numeric coefficients.

    Warns
    -----
    UserWarning
        When the non-zero coefficients of N or of D span more than
        :data:`TF_SPAN_WARNING` (1e15): the TF is still decided exactly as given, but if
        it came from a state-space model (``control.ss2tf``) its rounded coefficients
        may describe another system; give the realization to :func:`spr_test_ss`.

    Notes
    -----
    A python-control ``StateSpace`` given as ``num`` is decided by :func:`spr_test_ss`
    on its realization (not through TF coefficients).
    """
    if den is None and is_statespace(num):
        return spr_test_ss(num, omega_ref=omega_ref)
    omega_ref = positive_number(omega_ref, "omega_ref")
    G = as_rational(num, den, "G")
    _warn_span(G)
    red = G.reduced()
    cancelled = G.common_factor()
    coprime = degree(cancelled) < 1
    if coprime and red.num and red.relative_degree == 1:
        fast = _spr_fast(G, red, cancelled, omega_ref, margin)
        if fast is not None:
            return fast
    hz = hurwitz_test(G.den, "D")
    hidden_ok = coprime or hurwitz_test(cancelled).holds
    if not red.num:
        return SPRResult(holds=False, is_weak_spr=False, is_pr=True, hurwitz=hz.holds,
                         reason="G = 0: PR but not SPR", failed_condition="re_positive",
                         witness_omega=0.0, re_at_witness=0.0, witness_root=None,
                         relative_degree=0, limit_at_infinity=0.0, margin=0.0, margin_omega=0.0,
                         omega_ref=omega_ref, violation_bands=(), touching_omegas=(), G=G,
                         reduced=red, cancelled=cancelled, hidden_modes_stable=hidden_ok, p_x=())
    return _spr_exact(G, red, cancelled, coprime, hz, hidden_ok, omega_ref)


def _spr_fast(G: RationalTF, red: RationalTF, cancelled, omega_ref: float,
              margin: bool) -> Optional[SPRResult]:
    """The fast routes of :func:`spr_test` for a coprime G of relative degree 1, or None.

    The verdict sought on a realization exactly similar to the controllable canonical
    form (32) (:func:`_decide_tf`: a KYP certificate, or with ``margin=False`` a
    witness); None when inconclusive (the exact test then decides).
    """
    decision = _decide_tf(red, witness=not margin)
    if decision[0] is None:
        return None
    p, q = real_part_numerator(red.num, red.den), magnitude_squared(red.den)
    m, m_omega = _margin(p, q, 1, omega_ref) if margin else (None, None)
    return _fast_result(decision, float(leading(p) / leading(q))
                        if p.degree() == degree(red.den) - 1 else 0.0,
                        omega_ref=float(omega_ref), G=G, reduced=red,
                        cancelled=cancelled, p_x=from_fmpq(p), margin=m,
                        margin_omega=m_omega,
                        realization="controllable canonical form (32) of the reduced "
                                    "G, exact similarity by a float modal basis")


# ----------------------------------------------------------------------------------------
# state-space input: float candidate first, exact confirmation always
# ----------------------------------------------------------------------------------------

#: Coefficient span max|c| / min|c| (non-zero coefficients) above which a TF input warns.
TF_SPAN_WARNING = 1e15


def spr_test_ss(A, b=None, c=None, d=0, *, omega_ref: float = 1.0) -> SPRResult:
    """Decide exactly whether G(s) = cᵀ(sI - A)⁻¹b + d is SPR, on the realization itself.

    The entries are taken exactly (a float is the binary number it is) and the verdict is
    about *that* realization, never about rounded TF coefficients (at order 100 those
    reach 1e98 and describe another system).  Routes, cheapest first (the result's
    ``route``):

    * ``"kyp-certificate"`` (SPR): a float candidate P from the reduced positive-real
      Riccati equation (:func:`_pr_riccati`) on the realization scaled by an exact
      diagonal power-of-two balancing, then proved: P' = the exact projection of P onto
      P'b = c, and P' ≻ 0, Q' = -(AᵀP' + P'A) ≻ 0 for the exact A, b, c
      (:func:`_certify_float`: floating point with rigorous a-priori error bounds and
      Rump's isspd; if inconclusive, 128-bit ball arithmetic, :func:`_certify_kyp`).  By
      the KYP lemma (Khalil, *Nonlinear Systems*, 3rd ed., Lemma 6.3 with D = 0, W = 0,
      L Lᵀ = Q - eps P for eps = lambda_min(P⁻¹Q)) G(s - eps/2) is then PR, so G is SPR
      in the sense of the module docstring, including the condition at infinity; Q ≻ 0
      with P ≻ 0 also proves A Hurwitz (Lyapunov), so every mode, hidden ones included,
      is stable, and cᵀb = bᵀPb > 0 gives relative degree 1.
    * ``"relative-degree"`` (not SPR): cᵀA^{k-1}b = 0 exactly for k = 1.
    * ``"witness"`` (not SPR): the Rosenbrock pencil of G(s) + G(-s) locates the
      frequencies where Re G(jw) = 0 (float); at the most negative of the band
      midpoints a float w* (taken exactly) is chosen and Re G(jw*) < 0 is proved by a
      verified linear solve (:func:`nmpnn_design.proofs.exact.verified_solve`; if inconclusive,
      64-bit acb ball arithmetic).
    * ``"sturm"``: otherwise (near the boundary, d != 0, hidden modes, non-Hurwitz
      A without a frequency witness): the full exact test of :func:`spr_test` on the
      exact TF of the rationalised realization (exact characteristic polynomials).

    Fields that only the full test computes (``margin``, ``margin_omega``,
    ``violation_bands``, ``p_x``, ``G``, ``reduced``) are None / empty on the first
    three routes; ``hurwitz`` is None on the witness routes (not needed there).

    Parameters
    ----------
    A : (n, n) array, or a python-control SISO ``StateSpace`` (then b, c, d omitted)
    b, c : length-n arrays (column / row shapes accepted)
    d : number
    omega_ref : float
        Reference frequency of the margin (full test only).

    Returns
    -------
    SPRResult
        ``method`` "exact" on every route; ``route`` and ``realization`` say how.
    """
    omega_ref = positive_number(omega_ref, "omega_ref")
    enc, dq, cb = _ss_enclosed(A, b, c, d)
    n = enc.b.size
    realization = f"the given state-space realization (order {n}), rationalised exactly"
    fields = dict(omega_ref=float(omega_ref), realization=realization)
    if dq == 0 and cb == 0:
        rel = _relative_degree_ss(*enc.exact())
        if rel <= n:
            return SPRResult(holds=False, is_weak_spr=False, is_pr=False, hurwitz=None,
                             reason=f"relative degree {rel} >= 2 (c^T A^k b = 0 exactly for "
                                    f"k < {rel - 1}; SPR needs 0 or 1)",
                             failed_condition="relative_degree", witness_omega=None,
                             re_at_witness=None, witness_root=None, relative_degree=rel,
                             limit_at_infinity=0.0, hidden_modes_stable=None,
                             route="relative-degree", violation_bands=(), touching_omegas=(),
                             G=None, reduced=None, cancelled=(), p_x=(), margin=None,
                             margin_omega=None, **fields)
    if dq == 0 and cb != 0:
        decision = _decide_enclosed(enc)
        if decision[0] is not None:
            return _fast_result(decision, _limit_ss(enc), **fields)
    Aq, bq, cq = enc.exact()
    return _full_ss(Aq, bq, cq, dq, omega_ref, realization, "sturm")


def _full_ss(Aq, bq, cq, dq, omega_ref, realization, route) -> SPRResult:
    """The full exact test on the exact TF of the realization."""
    res = spr_test(_ss_transfer_function(Aq, bq, cq, dq), omega_ref=omega_ref)
    return dataclasses.replace(res, route=route, realization=realization)
