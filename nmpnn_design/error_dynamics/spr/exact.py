"""The exact frequency-domain SPR test of a rational G = N/D: every condition decided in rationals (Routh-Hurwitz,
certified real roots of p(x) = Re[N(jω)D(−jω)], x = ω², leading coefficients for the limits), and the SPR margin
from the isolated critical points."""

from __future__ import annotations

import math

import flint

from ...proofs.exact import (
    fraction_of_decimal,
)
from ..linear import fmpq_of
from ..polynomials import (
    degree,
    evaluate,
    even_odd_parts,
    from_fmpq,
    halfline_roots,
    hurwitz_test,
    imag_part_numerator,
    integer_poly,
    leading,
    magnitude_squared,
    nonnegative_on_halfline,
    poly_str,
    positive_on_halfline,
    ratio_minimum,
    real_part_numerator,
    to_fmpq,
)
from ..transfer import RationalTF
from .result import SPRResult

__all__ = []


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


def _margin(p: flint.fmpq_poly, q: flint.fmpq_poly, rel: int, omega_ref) -> tuple:
    """(margin, margin_omega) of the module docstring from the rigorously isolated critical
    points of (1 + x/omega_ref^2)^k p(x)/q(x) (:func:`nmpnn_design.error_dynamics.polynomials.ratio_minimum`)."""
    k = 0 if rel == 0 else 1
    weight = flint.fmpq_poly([1, fmpq_of(1 / fraction_of_decimal(omega_ref) ** 2)]) ** k
    ext = ratio_minimum(weight * p, q)
    return float(ext.value), (math.sqrt(ext.x) if math.isfinite(ext.x) else math.inf)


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
