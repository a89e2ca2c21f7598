"""SPR synthesis (issue 5 item 4): a filter T and compensator making Ḡ SPR, by a sum-of-squares design, or the
exact reason none exists."""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass
from fractions import Fraction
from typing import TYPE_CHECKING, Optional, Sequence

import flint
import numpy as np

from ...core.errors import InputError
from ...core.jsonable import dataclass_to_dict
from ...core.validate import relative_degree
from ...core.verdict import Verdict
from ...proofs.exact import (
    fraction_of_decimal,
)
from ...proofs.exact import fraction_of_fmpq as _fr
from ..linear import fmpq_of
from ..polynomials import (
    as_poly,
    degree,
    from_fmpq,
    hurwitz_test,
    leading,
    magnitude_squared,
    poly_str,
    real_part_numerator,
    to_fmpq,
)
from ..transfer import as_rational
from .decision import spr_test
from .result import SPRResult

if TYPE_CHECKING:
    from ...core.types import Coefficients

__all__ = ["SynthesisResult", "synthesize_spr"]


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


def synthesize_spr(r: int, L: Sequence[Coefficients], D_ad: Coefficients, *, dc_gain: float = 1.0, T_degree: Optional[int] = None,
                   tau_grid: Optional[Sequence[float]] = None, omega_ref: float = 1.0, remedy: bool = True,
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
