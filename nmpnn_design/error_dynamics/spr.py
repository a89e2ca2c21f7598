"""Strict positive realness: exact test, KYP certificate (33)-(34), synthesis, plots.

Definitions used (Ioannou & Tao 1987; Khalil, *Nonlinear Systems*, Lemma 6.1)
----------------------------------------------------------------------------
For a proper real rational G = N/D (common factors cancelled), with
p(x) = Re[N(j w) D(-j w)] (x = w^2), so that Re G(j w) = p(w^2) / |D(j w)|^2:

* **SPR**: D Hurwitz, Re G(j w) > 0 for every real w, and at infinity
  G(inf) > 0 (relative degree 0) or lim_{w->inf} w^2 Re G(j w) > 0
  (relative degree 1).  Relative degree >= 2 is never SPR.  Equivalently
  G(s - eps) is positive real for some eps > 0.
* **weak SPR**: D Hurwitz and Re G(j w) > 0 for every finite w (no condition at
  infinity).  (s + 3)/((s + 1)(s + 2)) is weak SPR but not SPR: p(x) = 6, so
  Re G(j w) = 6/|D(j w)|^2 > 0 while w^2 Re G(j w) -> 0.
* **PR**: poles in the closed left half-plane, poles on the imaginary axis
  simple with real positive residues, and Re G(j w) >= 0 wherever defined.

Every condition is decided exactly: Routh-Hurwitz in rationals, real roots of
p on [0, inf) by certified root isolation (:func:`nmpnn_design.error_dynamics.linear.halfline_roots`),
leading coefficients for the limits.  A frequency grid only draws the plots.
Faster routes give the same verdicts as proofs, never estimates: a KYP certificate proved
in floating point with rigorous error bounds (or ball arithmetic), or a frequency witness
Re G(jw*) < 0 proved by a verified solve (:func:`spr_test_ss`, :func:`spr_test`; the
``route`` of the result says which decided).

SPR margin
----------
``margin = inf_{w >= 0} (1 + w^2/w_ref^2)^k Re G(j w)`` with k = 1 for relative
degree >= 1 and k = 0 for relative degree 0 (w_ref = 1 rad/s by default).  For
relative degree 1 it is the largest m with Re G(j w) >= m Re[w_ref/(j w + w_ref)]
for all w, i.e. G(s) - m w_ref/(s + w_ref) is still PR; for relative degree 0 it
is the largest m with G - m PR.  It is
finite, includes the limit at infinity, and is > 0 iff (for Hurwitz D and relative
degree <= 1) G is SPR; for a non-Hurwitz denominator or an unstable hidden mode it
is clipped to <= 0.  It is computed from the rigorously isolated critical
points (no grid), in floating point at the end; the verdict never depends on it.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import numbers
import time
import warnings
from dataclasses import dataclass
from fractions import Fraction
from typing import Optional

import flint
import numpy as np
import scipy.linalg as sla

from ..core.errors import InputError, SolverError
from ..core.figure import Plot
from ..core.jsonable import dataclass_to_dict
from ..core.validate import positive_number, relative_degree
from ..core.verdict import Verdict
from ..proofs.exact import (
    EXACT_LDL_MAX_ORDER,
    _inflate,
    enclose_product,
    enclosure,
    fraction_of_decimal,
    prove_lyapunov_pair,
    prove_positive_definite,
    prove_spd_float,
    verified_solve,
)
from ..proofs.exact import float_matrix as _fmat
from ..proofs.exact import fmpq_matrix as _qmat
from ..proofs.exact import fraction_of_fmpq as _fr
from ..proofs.exact import rational_of_ball as _rational
from .linear import (
    RationalTF,
    Realization,
    _exact_real,
    _ss_exact,
    _ss_transfer_function,
    _unpack_statespace,
    as_poly,
    as_rational,
    companion_realization,
    degree,
    evaluate,
    even_odd_parts,
    fmpq_of,
    from_fmpq,
    halfline_roots,
    hurwitz_test,
    imag_part_numerator,
    integer_poly,
    is_statespace,
    leading,
    magnitude_squared,
    nonnegative_on_halfline,
    poly_floats,
    poly_str,
    positive_on_halfline,
    ratio_minimum,
    real_part_numerator,
    to_fmpq,
)

__all__ = ["SPRResult", "KYPResult", "SynthesisResult", "spr_test", "spr_test_ss",
           "TF_SPAN_WARNING", "kyp_certificate",
           "synthesize_spr", "plot_real_part", "plot_nyquist"]


# ----------------------------------------------------------------------------------------
# exact frequency-domain test
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, repr=False)
class SPRResult(Verdict):
    """Exact SPR verdict of a proper rational G = N/D (module docstring: definitions).

    Attributes
    ----------
    holds : bool
        G is SPR; ``method`` is ``"exact"``.
    is_weak_spr, is_pr : bool
        The weaker verdicts (SPR => weak SPR => PR).
    hurwitz : bool
        The *given* denominator is Hurwitz (hidden modes included).
    reason : str
        Why it is or is not SPR.
    failed_condition : str or None
        ``"hidden_mode"``, ``"hurwitz"``, ``"relative_degree"``, ``"re_positive"``
        (Re G(j w) <= 0 at some finite w) or ``"infinity"``.
    witness_omega, re_at_witness : float or None
        Where the failing condition is seen: the frequency of the most negative
        Re G(j w) (or where it touches 0) and Re G(j w*) there (<= 0).  None when
        the failure is a pole (``witness_root``) or only at infinity.
    witness_root : complex or None
        The root of D with the largest real part when D is not Hurwitz.
    witness : dict or None
        ``{"omega": witness_omega, "re_G": re_at_witness}`` or ``{"root": witness_root}``.
    limit_at_infinity : float
        G(inf) for relative degree 0, lim w^2 Re G(j w) otherwise.
    margin, margin_omega : float
        SPR margin (module docstring) and where it is attained (inf = only in the limit).
    violation_bands : tuple of (w_lo, w_hi)
        Frequency intervals where Re G(j w) < 0 (exact endpoints: roots of p).
    touching_omegas : tuple
        Frequencies where Re G(j w) = 0 without a sign change.
    reduced : RationalTF
        G after exact cancellation of common factors; ``cancelled`` the factor.
    route : str
        What decided the verdict: ``"sturm"`` (the full exact test on the exact TF),
        ``"kyp-certificate"`` (a KYP certificate proved), ``"witness"`` (Re G(jw*) < 0
        proved) or ``"relative-degree"`` (cᵀb = 0 exactly).  For state-space input
        (:func:`spr_test_ss`) the last three leave ``G``, ``reduced``, ``margin``,
        ``margin_omega`` None, ``p_x`` and the bands empty, ``hurwitz`` and
        ``hidden_modes_stable`` None when not needed; for TF input (:func:`spr_test`)
        ``G``, ``reduced``, ``p_x`` are set and ``margin`` unless ``margin=False``.
    realization : str or None
        For state-space input: which realization was decided.
    """

    holds: bool
    is_weak_spr: bool
    is_pr: bool
    hurwitz: Optional[bool]
    reason: str
    failed_condition: Optional[str]
    witness_omega: Optional[float]
    re_at_witness: Optional[float]
    witness_root: Optional[complex]
    relative_degree: int
    limit_at_infinity: float
    margin: Optional[float]
    margin_omega: Optional[float]
    omega_ref: float
    violation_bands: tuple
    touching_omegas: tuple
    G: Optional[RationalTF]
    reduced: Optional[RationalTF]
    cancelled: tuple
    hidden_modes_stable: Optional[bool]
    p_x: tuple  # p(x), highest power first (exact)
    route: str = "sturm"
    realization: Optional[str] = None

    _key_numbers = ("margin", "margin_omega")

    @property
    def method(self) -> str:
        return "exact"

    @property
    def witness(self) -> Optional[dict]:
        if self.witness_omega is not None:
            return {"omega": self.witness_omega, "re_G": self.re_at_witness}
        if self.witness_root is not None:
            return {"root": self.witness_root}
        return None

    def summary(self) -> str:
        lines = [f"G(s) = {self.G}" if self.G is not None else f"G: {self.realization}",
                 f"SPR: {self.holds}  (weak SPR: {self.is_weak_spr}, PR: {self.is_pr}, "
                 f"denominator Hurwitz: {self.hurwitz})",
                 f"reason: {self.reason}  [route: {self.route}]"]
        if self.margin is not None:
            lines.append(f"SPR margin inf (1 + w^2/{self.omega_ref:g}^2)^k Re G(jw) = "
                         f"{self.margin:.6g} at w = {self.margin_omega:.6g}")
        if self.witness_omega is not None:
            lines.append(f"witness: w* = {self.witness_omega:.6g} rad/s, "
                         f"Re G(jw*) = {self.re_at_witness:.6g}")
        if self.violation_bands:
            lines.append("Re G(jw) < 0 on: " + ", ".join(f"({a:.6g}, {b:.6g})"
                                                        for a, b in self.violation_bands))
        return "\n".join(lines)

    def to_dict(self) -> dict:
        d = dataclass_to_dict(self, exclude=("p_x", "cancelled"))
        d["p_x"] = [str(c) for c in self.p_x]
        d["cancelled"] = [float(c) for c in self.cancelled]
        return d | self.protocol_dict()

    def plot(self, kind: str = "real_part", **kwargs):
        """Re G(jω) (``kind="real_part"``, :func:`plot_real_part`) or the Nyquist plot (``"nyquist"``,
        :func:`plot_nyquist`) of the tested G, with this verdict's bands and witness; keywords ``ax``,
        ``omega``.  Returns the :class:`~nmpnn_design.core.figure.Plot`."""
        draw = {"real_part": plot_real_part, "nyquist": plot_nyquist}.get(kind)
        if draw is None:
            raise InputError(f"must be 'real_part' or 'nyquist', got {kind!r}", "kind")
        if self.G is None:
            raise InputError(f"no transfer function to plot: the verdict came from a state-space route "
                             f"({self.route}) without G", "result")
        return draw(self.G, result=self, **kwargs)


def _re_at(p: flint.fmpq_poly, q: flint.fmpq_poly, x: float) -> float:
    qx = evaluate(q, x)
    return evaluate(p, x) / qx if qx != 0 else math.nan


def _sign_bands(p: flint.fmpq_poly) -> tuple:
    """(intervals of w where p(w^2) < 0, w where p touches 0 without sign change)."""
    rts = [r for r in halfline_roots(p)] if not p.is_zero() else []
    xs = [0.0] + [r.x for r in rts if not r.exact_zero] + [math.inf]
    bands = []
    for a, b in zip(xs[:-1], xs[1:]):
        mid = (a + b) / 2 if math.isfinite(b) else (a + 1) * 2
        if evaluate(p, mid) < 0:
            bands.append((math.sqrt(a), math.sqrt(b) if math.isfinite(b) else math.inf))
    touching = tuple(r.omega for r in rts if r.multiplicity % 2 == 0 or r.exact_zero)
    merged = []
    for lo, hi in bands:
        if merged and merged[-1][1] == lo:
            merged[-1] = (merged[-1][0], hi)
        else:
            merged.append((lo, hi))
    return tuple(merged), touching


def _axis_pole_data(den: tuple):
    """Exact data on the imaginary-axis roots of D: the x-polynomial
    g = gcd(E(-x), O(-x)) (D(s) = E(s^2) + s O(s^2)) whose roots x0 > 0 are the
    poles +-j sqrt(x0), and the multiplicity of the root s = 0."""
    c = to_fmpq(den).coeffs()
    k = 0
    while c[k] == 0:
        k += 1
    e_part, o_part = even_odd_parts(to_fmpq(den))
    return e_part.gcd(o_part), k


def _pr_poles(red: RationalTF) -> tuple:
    """Exact check of the pole conditions of PR for a reduced G.

    Returns (ok, reason).  No pole with Re > 0 (rigorous enclosures, refined
    until every root not on the imaginary axis is separated from it, the axis
    roots being counted exactly), and every axis pole simple with a real positive residue.
    """
    g, k0 = _axis_pole_data(red.den)
    axis_x = [r for r in halfline_roots(g) if not r.exact_zero] if g.degree() > 0 else []
    if any(r.multiplicity > 1 for r in axis_x) or k0 > 1:
        return False, "repeated pole on the imaginary axis"
    n_axis = (1 if k0 else 0) + 2 * len(axis_x)
    dz = integer_poly(to_fmpq(red.den))
    prec = 53
    while True:  # terminates: roots off the axis have Re != 0 and separate from it
        with flint.ctx.workprec(prec):
            rts = dz.complex_roots()
            if any(z.real > 0 for z, _ in rts):
                return False, "pole in the open right half-plane"
            unsure = sum(m for z, m in rts if not (z.real < 0))
        if unsure == n_axis:
            break
        prec *= 2
    num, dd = red.num, from_fmpq(to_fmpq(red.den).derivative())
    if k0:
        res0 = red.num[-1] / dd[-1]
        if res0 <= 0:
            return False, f"pole at s = 0 with residue {float(res0):.6g} <= 0"
    if axis_x:
        re_n = real_part_numerator(num, dd)   # Re[N(jw) D'(-jw)] at x = w^2
        im_n = imag_part_numerator(num, dd)   # Im[...] = w h(x)
        gz = integer_poly(g)
        for h, _ in gz.factor()[1]:  # exact: h irreducible, so h | im_n or no common root
            hq = flint.fmpq_poly([int(c) for c in h.coeffs()])
            if halfline_roots(hq) and not (im_n % hq).is_zero():
                return False, "a pole on the imaginary axis has a non-real residue"
        for r in axis_x:
            if evaluate(re_n, r.x) <= 0:
                return False, (f"pole at s = +-j{r.omega:.6g} has a residue with "
                               f"non-positive real part")
    return True, "poles in the closed left half-plane; axis poles simple with positive residue"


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


def _margin(p: flint.fmpq_poly, q: flint.fmpq_poly, rel: int, omega_ref) -> tuple:
    """(margin, margin_omega) of the module docstring from the rigorously isolated critical
    points of (1 + x/omega_ref^2)^k p(x)/q(x) (:func:`nmpnn_design.error_dynamics.linear.ratio_minimum`)."""
    k = 0 if rel == 0 else 1
    weight = flint.fmpq_poly([1, fmpq_of(1 / fraction_of_decimal(omega_ref) ** 2)]) ** k
    ext = ratio_minimum(weight * p, q)
    return float(ext.value), (math.sqrt(ext.x) if math.isfinite(ext.x) else math.inf)


def spr_test(num, den=None, *, omega_ref: float = 1.0, margin: bool = True) -> SPRResult:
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


def _at_infinity(red: RationalTF, p: flint.fmpq_poly, q: flint.fmpq_poly, rel: int) -> tuple:
    """(limit, ok) of the condition at infinity: G(inf) > 0 for relative degree 0,
    lim w^2 Re G(jw) > 0 for relative degree 1 (never ok for relative degree >= 2)."""
    if rel == 0:
        lim = float(red.num[0] / red.den[0])
        return lim, lim > 0
    n = degree(red.den)  # w^2 Re G(jw) = x p(x)/q(x) with deg q = n
    lim = float(leading(p) / leading(q)) if p.degree() == n - 1 else 0.0
    return lim, rel == 1 and p.degree() == n - 1 and leading(p) > 0


def _is_pr(red: RationalTF, reduced_hurwitz: bool, finite_nonneg: bool, rel: int,
           hidden_ok: bool) -> bool:
    """The PR verdict: Re G(jw) >= 0, relative degree <= 1, stable hidden modes, and
    (for a non-Hurwitz reduced D) the pole conditions of :func:`_pr_poles`."""
    if reduced_hurwitz:
        return finite_nonneg and rel <= 1 and hidden_ok
    pole_ok, _ = _pr_poles(red)
    return pole_ok and finite_nonneg and rel <= 1 and hidden_ok


def _hidden_mode_failure(red: RationalTF, cancelled) -> tuple:
    """(reason, witness_root) of an unstable pole-zero cancellation."""
    reason = (f"unstable pole-zero cancellation {poly_str(cancelled)}: the reduced "
              f"{red} is tested, but N/D as given has an unstable hidden mode")
    return reason, complex(hurwitz_test(cancelled).witness_root)


def _relative_degree_failure(rel: int, p: flint.fmpq_poly, q: flint.fmpq_poly) -> tuple:
    """(reason, witness_omega, re_at_witness) of relative degree >= 2; the witness is the
    most negative Re G(jw) when there is one (else None, None)."""
    reason = f"relative degree {rel} >= 2 (SPR needs 0 or 1)"
    lowest = ratio_minimum(p, q)
    if lowest.value < 0 and math.isfinite(lowest.x):
        w_omega, w_re = math.sqrt(lowest.x), lowest.value
        return reason + f"; Re G(jw) = {w_re:.6g} at w = {w_omega:.6g} rad/s", w_omega, w_re
    return reason, None, None


def _re_positive_failure(red: RationalTF, p: flint.fmpq_poly, q: flint.fmpq_poly,
                         bands: tuple, touching: tuple) -> tuple:
    """(reason, witness_omega, re_at_witness) of Re G(jw) <= 0 at some finite w: the most
    negative point, else a touching point (or the start of a band)."""
    lowest = ratio_minimum(p, q)
    if lowest.value < 0 and math.isfinite(lowest.x):
        w_omega = math.sqrt(lowest.x)
    else:  # Re G >= 0 touching 0 (or 0 only at w = 0)
        w_omega = touching[0] if touching else bands[0][0]
    w_re = _re_at(p, q, w_omega ** 2)
    reason = (f"Re G(jw) = {w_re:.6g} <= 0 at w = {w_omega:.6g} rad/s"
              + (" (a zero of G at s = 0)" if red.num[-1] == 0 and w_omega == 0 else ""))
    return reason, w_omega, w_re


def _spr_exact(G: RationalTF, red: RationalTF, cancelled, coprime: bool, hz, hidden_ok: bool,
               omega_ref: float) -> SPRResult:
    """The full exact test of :func:`spr_test` (route ``"sturm"``) of a non-zero G.

    Routh-Hurwitz, certified root isolation of p on [0, inf) and leading coefficients
    (the definitions of the module docstring); the first failed condition (hidden mode,
    Hurwitz, relative degree, Re G > 0, infinity) gives the reason and the witness.
    """
    rel = red.relative_degree
    p = real_part_numerator(red.num, red.den)
    q = magnitude_squared(red.den)
    lim, at_inf_ok = _at_infinity(red, p, q, rel)
    red_hz = hz if coprime else hurwitz_test(red.den, "reduced D")   # same roots if coprime
    margin, margin_omega = _margin(p, q, rel, omega_ref)
    finite_pos = positive_on_halfline(p)
    finite_nonneg = nonnegative_on_halfline(p)
    bands, touching = _sign_bands(p)
    weak = red_hz.holds and hidden_ok and finite_pos
    is_pr = _is_pr(red, red_hz.holds, finite_nonneg, rel, hidden_ok)
    spr = weak and rel <= 1 and at_inf_ok
    w_omega = w_re = w_root = None
    failed = None
    if not hidden_ok:
        failed = "hidden_mode"
        reason, w_root = _hidden_mode_failure(red, cancelled)
    elif not red_hz.holds:
        failed, reason, w_root = "hurwitz", f"denominator {red_hz.reason}", red_hz.witness_root
    elif rel >= 2:
        failed = "relative_degree"
        reason, w_omega, w_re = _relative_degree_failure(rel, p, q)
    elif not finite_pos:
        failed = "re_positive"
        reason, w_omega, w_re = _re_positive_failure(red, p, q, bands, touching)
    elif not at_inf_ok:
        failed = "infinity"
        reason = (f"Re G(jw) > 0 at every finite w (weak SPR) but lim w^2 Re G(jw) = "
                  f"{lim:.6g} <= 0" if rel == 1 else f"G(inf) = {lim:.6g} <= 0")
    else:
        reason = ("SPR: denominator Hurwitz, Re G(jw) > 0 for all w (no root of p(x) in "
                  "[0, inf)), " + (f"lim w^2 Re G(jw) = {lim:.6g} > 0" if rel == 1
                                   else f"G(inf) = {lim:.6g} > 0"))
    if failed in ("hurwitz", "hidden_mode"):
        margin = min(margin, 0.0)
    return SPRResult(holds=spr, is_weak_spr=weak, is_pr=is_pr, hurwitz=hz.holds, reason=reason,
                     failed_condition=failed, witness_omega=w_omega, re_at_witness=w_re,
                     witness_root=w_root, relative_degree=rel, limit_at_infinity=lim, margin=margin,
                     margin_omega=margin_omega, omega_ref=float(omega_ref), violation_bands=bands,
                     touching_omegas=touching, G=G, reduced=red, cancelled=cancelled,
                     hidden_modes_stable=hidden_ok, p_x=from_fmpq(p))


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


# ----------------------------------------------------------------------------------------
# state-space input: float candidate first, exact confirmation always
# ----------------------------------------------------------------------------------------

#: Coefficient span max|c| / min|c| (non-zero coefficients) above which a TF input warns.
TF_SPAN_WARNING = 1e15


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


def _limit_ss(enc: _Enclosed) -> float:
    """lim w^2 Re G(jw) = -cᵀA b (relative degree 1), rounded from a rigorous enclosure."""
    Ab, Abr = enclose_product(enc.A, enc.Ar, enc.b[:, None], enc.br[:, None])
    val = sum((flint.arb(float(cv), float(ce)) * flint.arb(float(x), float(e))
               for cv, ce, x, e in zip(enc.c, enc.cr, Ab.ravel(), Abr.ravel())), flint.arb(0))
    return -float(val.mid())


def _full_ss(Aq, bq, cq, dq, omega_ref, realization, route) -> SPRResult:
    """The full exact test on the exact TF of the realization."""
    res = spr_test(_ss_transfer_function(Aq, bq, cq, dq), omega_ref=omega_ref)
    return dataclasses.replace(res, route=route, realization=realization)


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


def kyp_certificate(num, den=None, *, kappas=(1e2, 1e4, 1e6), tol: float = 1e-9,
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
        on its realization (:func:`nmpnn_design.error_dynamics.linear.statespace_tf`; hidden modes kept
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


# ----------------------------------------------------------------------------------------
# SPR synthesis (item 4 of issue 5)
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, repr=False)
class SynthesisResult(Verdict):
    """Best N_ad (and T = prod(tau_i s + 1)) making Gbar SPR, certified exactly.

    ``holds`` is the exact verdict on the returned design
    (``spr``, ``method`` "exact"; ``witness`` its frequency-domain witness when not SPR);
    ``sos_margin`` the SOS optimum, ``margin`` the exact test's margin of the
    rounded design.  When infeasible for every choice, ``reason`` says why and
    ``remedy`` proposes the standard fix with numbers.
    """

    holds: bool
    reason: str
    N_ad: Optional[tuple]
    D_ad: tuple
    T: Optional[tuple]
    N_L: tuple
    D_L: tuple
    r: int
    margin: Optional[float]
    sos_margin: Optional[float]
    spr: Optional[SPRResult]
    tried: tuple
    remedy: Optional[dict]

    _key_numbers = ("margin", "sos_margin", "N_ad", "T")

    @property
    def method(self) -> str:
        return "exact"

    @property
    def witness(self) -> Optional[dict]:
        return None if self.holds or self.spr is None else self.spr.witness

    def summary(self) -> str:
        if self.N_ad is None:
            text = f"synthesis: no SPR design exists -- {self.reason}"
        else:
            text = (f"synthesis: N_ad = {poly_str(tuple(Fraction(v) for v in self.N_ad))}, "
                    f"T = {poly_str(tuple(Fraction(v) for v in self.T))}, exact margin "
                    f"{self.margin:.6g} (SOS {self.sos_margin:.6g}); SPR certified: "
                    f"{self.holds}")
        if self.remedy:
            text += f"\n  remedy: {self.remedy['text']}"
            if self.remedy.get("design") is not None:
                text += "\n  " + self.remedy["design"].summary().replace("\n", "\n  ")
        return text

    def to_dict(self) -> dict:
        d = dataclass_to_dict(self, exclude=("remedy",))
        if self.remedy is not None:
            d["remedy"] = {k: (v.to_dict() if hasattr(v, "to_dict") else v)
                           for k, v in self.remedy.items()}
        else:
            d["remedy"] = None
        return d | {"feasible": self.holds} | self.protocol_dict()


def _poly_x_coeffs(p: flint.fmpq_poly, n: int, sigma: Fraction) -> np.ndarray:
    """Float coefficients (lowest power first, length n+1) of p(sigma y)."""
    c = p.coeffs()
    out = np.zeros(n + 1)
    for k, v in enumerate(c):
        out[k] = float(_fr(v) * sigma ** k)
    return out


def _sos_design(D_L, N_L, D_ad, r, T, dc_gain, omega_ref):
    """maximize m s.t. (1 + x/w_ref^2) p(x) - m q(x) = s1(x) + x s2(x), s1, s2 SOS,
    over N_ad with N_ad(0) = dc_gain D_ad(0).  Returns (N_ad floats, m) or None."""
    import cvxpy as cp

    fD_L, fT = to_fmpq(D_L), to_fmpq(T)
    cl = flint.fmpq_poly([0] * r + [1]) * fD_L + to_fmpq(N_L)
    Dbar = from_fmpq(to_fmpq(D_ad) * cl)
    n = degree(Dbar)
    d_nad = degree(D_L) + r - 1 - degree(T)
    q = magnitude_squared(Dbar)
    w = flint.fmpq_poly([1, fmpq_of(1 / fraction_of_decimal(omega_ref) ** 2)])
    basis = [w * real_part_numerator(from_fmpq(fD_L * fT * flint.fmpq_poly([0] * k + [1])), Dbar)
             for k in range(d_nad + 1)]  # coefficient k multiplies s^k
    q0, qn = float(_fr(q.coeffs()[0])), float(leading(q))
    sigma = fraction_of_decimal((q0 / qn) ** (1.0 / n)) if q0 > 0 else Fraction(1)
    Qc = _poly_x_coeffs(q, n, sigma)
    scale = np.max(np.abs(Qc))
    Qc = Qc / scale
    Bc = np.array([_poly_x_coeffs(bk, n, sigma) for bk in basis]) / scale  # (d_nad+1, n+1)
    nad = cp.Variable(d_nad + 1)  # nad[k] = coefficient of s^k
    m = cp.Variable()
    d1, d2 = n // 2, (n - 1) // 2
    S1 = cp.Variable((d1 + 1, d1 + 1), PSD=True)
    S2 = cp.Variable((d2 + 1, d2 + 1), PSD=True) if n >= 1 else None
    cons = [nad[0] == dc_gain * float(D_ad[-1])]
    target = Bc.T @ nad - m * Qc
    for k in range(n + 1):
        expr = sum(S1[i, k - i] for i in range(max(0, k - d1), min(k, d1) + 1))
        if S2 is not None and k >= 1:
            kk = k - 1
            expr = expr + sum(S2[i, kk - i] for i in range(max(0, kk - d2), min(kk, d2) + 1))
        cons.append(target[k] == expr)
    prob = cp.Problem(cp.Maximize(m), cons)  # bounded: m <= p(0)/q(0), fixed by N_ad(0)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError:
        return None
    # an inaccurate optimum is still a usable candidate: every design is certified
    # (or rejected) by the exact test afterwards, never by this SDP
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or nad.value is None:
        return None
    return np.array(nad.value[::-1]), float(m.value)


def _impossibility(D_L, N_L, D_ad, r) -> Optional[str]:
    """Reasons why no N_ad, T can make Gbar SPR (exact)."""
    cl = from_fmpq(flint.fmpq_poly([0] * r + [1]) * to_fmpq(D_L) + to_fmpq(N_L))
    h = hurwitz_test(cl, "s^r D_L + N_L")
    if not h.holds:
        return f"the closed loop s^r D_L + N_L is not Hurwitz ({h.reason}): Gbar is unstable"
    h = hurwitz_test(D_ad, "D_ad")
    if not h.holds:
        return f"D_ad is not Hurwitz ({h.reason})"
    if degree(D_L) >= 1:
        h = hurwitz_test(D_L, "D_L")
        if not h.holds:
            at0 = D_L[-1] == 0
            return (("D_L(0) = 0 (pure integrator): G(0) = 0, so Re Gbar(j0) = 0 for every "
                     "N_ad, T" if at0 else
                     f"D_L has a root in the closed right half-plane ({h.reason}); it is a "
                     "zero of G(s), and an SPR function has all zeros in the open left "
                     "half-plane"))
    return None


def synthesize_spr(r: int, L, D_ad, *, dc_gain: float = 1.0, T_degree: Optional[int] = None,
                   tau_grid=None, omega_ref: float = 1.0, remedy: bool = True,
                   round_digits: int = 6) -> SynthesisResult:
    """SPR synthesis: choose N_ad and T to make Gbar = G T SPR with the largest margin.

    For fixed D_L, N_L, D_ad and r, p(x) = Re[Gbar num (j w) Dbar(-j w)] is linear
    in the coefficients of N_ad; with T = prod_i (tau_i s + 1) fixed on a grid
    (real negative roots, T(0) = 1, so ||T^{-1}||_inf = 1 and a monotone step
    response), the problem

        maximize m  s.t.  (1 + x/w_ref^2) p(x) - m |Dbar(j w)|^2 = s1(x) + x s2(x),
                          s1, s2 SOS (Gram matrices PSD),  N_ad(0) = dc_gain D_ad(0),

    is an SDP (cvxpy + Clarabel) whose optimum is the SPR margin of
    :func:`spr_test`; the normalisation N_ad(0) = dc_gain D_ad(0) fixes
    G_ad(0) = dc_gain (the margin scales with N_ad).  The best grid point is
    rounded to ``round_digits`` significant digits and certified by the exact test.
When several grid points reach the same best margin (typically when it is set by
Re Gbar(j0) = Gbar(0), which N_ad(0) and T(0) = 1 fix), the middle one of the
tied range is returned -- the choice farthest from the grid points that lose SPR.

    Parameters
    ----------
    r : int
    L : (N_L, D_L) pair or TransferFunction
    D_ad : coefficient list
    dc_gain : float
        G_ad(0) of the designed filter (must be non-zero, eq. 25).
    T_degree : int, optional
        deg T (default r - 1, the least allowed by eq. (29) with deg N_ad <= deg D_L).
    tau_grid : sequence of float, optional
        Candidate time constants (default 13 log-spaced values in [0.01, 10]).
    omega_ref : float
        Reference frequency of the SPR margin's weight (rad/s), as in :func:`spr_test`.
    round_digits : int
        Significant digits the designed coefficients are rounded to before the exact test certifies them.
    remedy : bool
        When impossible because D_L(0) = 0, propose a leaky integrator
        s -> (s + eps) and synthesise it.
    """
    r = relative_degree(r, "r")
    Ltf = as_rational(L, name="L")
    N_L, D_L = Ltf.num, Ltf.den
    D_ad = as_poly(D_ad, "D_ad")
    if not (isinstance(dc_gain, (int, float)) and math.isfinite(dc_gain) and dc_gain != 0):
        raise InputError(f"must be a non-zero finite number, got {dc_gain!r}", "dc_gain")
    T_degree = r - 1 if T_degree is None else T_degree
    d_nad = degree(D_L) + r - 1 - T_degree
    if T_degree < 0 or d_nad < 0 or d_nad > degree(D_L):
        raise InputError(f"deg T = {T_degree} gives deg N_ad = {d_nad}, outside "
                         f"[0, deg D_L = {degree(D_L)}] (eq. 29)", "T_degree")
    grid = [float(v) for v in (np.logspace(-2, 1, 13) if tau_grid is None else tau_grid)]
    if any(not (math.isfinite(v) and v > 0) for v in grid):
        raise InputError("time constants must be positive and finite", "tau_grid")
    why = _impossibility(D_L, N_L, D_ad, r)
    if why is not None:
        fix = _leaky_remedy(r, N_L, D_L, D_ad, dc_gain, T_degree, grid, omega_ref) \
            if remedy and D_L[-1] == 0 and degree(D_L) >= 1 else None
        return SynthesisResult(holds=False, reason=why, N_ad=None, D_ad=D_ad, T=None, N_L=N_L,
                               D_L=D_L, r=r, margin=None, sos_margin=None, spr=None, tried=(),
                               remedy=fix)
    tried, candidates, best = [], [], None
    combos = (itertools.combinations_with_replacement(grid, T_degree) if T_degree <= 2 else
              ((t,) * T_degree for t in grid))
    for taus in combos:
        Tp = flint.fmpq_poly([1])
        for t in taus:
            Tp *= flint.fmpq_poly([1, fmpq_of(fraction_of_decimal(t))])
        T = from_fmpq(Tp)
        sol = _sos_design(D_L, N_L, D_ad, r, T, dc_gain, omega_ref)
        if sol is None:
            tried.append((taus, None))
            continue
        nad, m = sol
        nad = tuple(float(f"{v:.{round_digits}g}") for v in nad)
        if nad[-1] == 0:
            tried.append((taus, None))
            continue
        res = spr_test(from_fmpq(to_fmpq(D_L) * Tp * to_fmpq(as_poly(nad, "N_ad"))),
                       from_fmpq(to_fmpq(D_ad) * (flint.fmpq_poly([0] * r + [1]) * to_fmpq(D_L)
                                                  + to_fmpq(N_L))), omega_ref=omega_ref)
        tried.append((taus, res.margin))
        candidates.append((nad, T, res, m))
    if candidates:
        top = max((c[2].holds, c[2].margin) for c in candidates)
        ties = [c for c in candidates if c[2].holds == top[0]
                and c[2].margin >= top[1] - 1e-9 * abs(top[1])]
        best = ties[len(ties) // 2]
    if best is None:
        return SynthesisResult(holds=False, reason="the SOS programme failed for every T on the grid",
                               N_ad=None, D_ad=D_ad, T=None, N_L=N_L, D_L=D_L, r=r, margin=None,
                               sos_margin=None, spr=None, tried=tuple(tried), remedy=None)
    nad, T, res, m = best
    reason = ("certified SPR by the exact test" if res.holds else
              f"best design is not SPR: {res.reason}")
    return SynthesisResult(holds=res.holds, reason=reason, N_ad=nad, D_ad=D_ad,
                           T=tuple(float(c) for c in T), N_L=N_L, D_L=D_L, r=r, margin=res.margin,
                           sos_margin=m, spr=res, tried=tuple(tried), remedy=None)


def _leaky_remedy(r, N_L, D_L, D_ad, dc_gain, T_degree, grid, omega_ref) -> dict:
    """Replace the integrator factor s of D_L by (s + eps); pick the smallest eps on
    a ladder for which the closed loop stays Hurwitz and synthesis certifies SPR."""
    k = 0
    while D_L[-1 - k] == 0:
        k += 1
    rest = from_fmpq(to_fmpq(D_L) / flint.fmpq_poly([0] * k + [1]))
    ladder, chosen = [], None
    for eps in (0.01, 0.05, 0.1, 0.2, 0.5, 1.0):
        new = from_fmpq(to_fmpq(rest) * flint.fmpq_poly([fmpq_of(fraction_of_decimal(eps)), 1]) ** k)
        if _impossibility(new, N_L, D_ad, r) is not None:
            ladder.append({"epsilon": eps, "feasible": False, "margin": None})
            continue
        design = synthesize_spr(r, (N_L, new), D_ad, dc_gain=dc_gain, T_degree=T_degree,
                                tau_grid=grid, omega_ref=omega_ref, remedy=False)
        ladder.append({"epsilon": eps, "feasible": design.holds, "margin": design.margin})
        if design.holds and chosen is None:
            chosen = (eps, new, design)
    if chosen is None:
        return {"text": "replacing the integrator by a leaky one (s -> s + eps, eps <= 1) did "
                        "not yield a certified SPR design", "epsilon": None, "D_L": None,
                "design": None, "ladder": ladder}
    eps, new, design = chosen
    return {"text": (f"leaky integrator: D_L = {poly_str(D_L)} -> {poly_str(new)} "
                     f"(s -> s + {eps:g}, the smallest eps tried that works); the closed loop "
                     f"stays Hurwitz and synthesis certifies SPR with margin "
                     f"{design.margin:.4g}; the margin grows with eps (ladder). Cost: "
                     f"constant disturbances now leave a steady-state error (no pure "
                     f"integral action)."),
            "epsilon": eps, "D_L": [float(c) for c in new], "design": design, "ladder": ladder}


# ----------------------------------------------------------------------------------------
# plots (item 5); a grid draws, never decides
# ----------------------------------------------------------------------------------------


def _frequencies(G: RationalTF, result: SPRResult, omega):
    if omega is not None:
        return np.asarray(omega, dtype=float)
    mags = [abs(z) for z in np.concatenate([np.roots(poly_floats(G.den)),
                                            np.roots(poly_floats(G.num)) if degree(G.num) > 0
                                            else np.array([])]) if abs(z) > 0]
    lo = min(mags + [1.0]) / 100
    hi = max(mags + [1.0]) * 100
    pts = [w for band in result.violation_bands for w in band if 0 < w < math.inf]
    if result.witness_omega:
        pts.append(result.witness_omega)
    lo, hi = min([lo] + [w / 10 for w in pts]), max([hi] + [w * 10 for w in pts])
    return np.logspace(math.log10(lo), math.log10(hi), 2000)


def plot_real_part(num, den=None, *, result: Optional[SPRResult] = None, omega=None, ax=None):
    """Re G(j w) on a log frequency axis, violation bands shaded, witness marked.

    Returns a :class:`~nmpnn_design.core.figure.Plot`: artists ``"lines"`` (the curve, the zero line),
    ``"bands"`` (shaded Re G < 0), ``"points"`` (the witness), ``"legends"``.
    """
    import matplotlib.pyplot as plt

    G = as_rational(num, den, "G")
    res = result if result is not None else spr_test(G)
    w = _frequencies(G, res, omega)
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 4))
    else:
        fig = ax.figure
    re = np.real(G(1j * w))
    lines = (ax.semilogx(w, re, color="C0", label="Re G(jω)")[0], ax.axhline(0.0, color="k", lw=0.8))
    bands = tuple(ax.axvspan(max(a, w[0]), min(b, w[-1]), color="C3", alpha=0.2,
                             label="Re G(jω) < 0" if i == 0 else None)
                  for i, (a, b) in enumerate(res.violation_bands))
    points = ()
    if res.witness_omega is not None and res.witness_omega > 0:
        points = tuple(ax.plot([res.witness_omega], [res.re_at_witness], "o", color="C3",
                               label=f"witness ω* = {res.witness_omega:.3g}, Re = {res.re_at_witness:.3g}"))
    elif res.witness_omega == 0:
        ax.annotate(f"witness ω* = 0, Re G(j0) = {res.re_at_witness:.3g}", (w[0], re[0]),
                    xytext=(10, 20), textcoords="offset points", arrowprops={"arrowstyle": "->"})
    low, high = float(np.min(re)), float(np.max(np.abs(re)))
    if low < 0 and -low < 0.05 * high:  # make a small dip below zero visible
        ax.set_yscale("symlog", linthresh=-low / 10)
    ax.set_xlabel("ω [rad/s]")
    ax.set_ylabel("Re G(jω)")
    ax.set_title(f"SPR: {res.holds}" + ("" if res.margin is None else f" — margin {res.margin:.3g}"))
    ax.grid(True, which="both", alpha=0.3)
    legend = ax.legend(loc="best", fontsize=8)
    return Plot(figure=fig, axes=(ax,), artists={"lines": lines, "bands": bands, "points": points,
                                                 "legends": (legend,)})


def plot_nyquist(num, den=None, *, result: Optional[SPRResult] = None, omega=None, ax=None):
    """Nyquist plot of G (both branches), witness marked; a :class:`~nmpnn_design.core.figure.Plot` (artists
    ``"lines"``: both branches, ``"points"``: the witness, ``"legends"``)."""
    import matplotlib.pyplot as plt

    G = as_rational(num, den, "G")
    res = result if result is not None else spr_test(G)
    w = _frequencies(G, res, omega)
    if ax is None:
        fig, ax = plt.subplots(figsize=(5, 5))
    else:
        fig = ax.figure
    g = G(1j * w)
    lines = (ax.plot(g.real, g.imag, color="C0", label="G(jω), ω > 0")[0],
             ax.plot(g.real, -g.imag, color="C0", ls="--", alpha=0.6, label="ω < 0")[0])
    ax.axvline(0.0, color="k", lw=0.8)
    ax.axhline(0.0, color="k", lw=0.8)
    points = ()
    if res.witness_omega is not None:
        gw = G(1j * res.witness_omega)
        points = tuple(ax.plot([gw.real], [gw.imag], "o", color="C3", label=f"witness ω* = {res.witness_omega:.3g}"))
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.set_title(f"Nyquist — SPR: {res.holds}")
    ax.grid(True, alpha=0.3)
    legend = ax.legend(loc="best", fontsize=8)
    return Plot(figure=fig, axes=(ax,), artists={"lines": lines, "points": points, "legends": (legend,)})
