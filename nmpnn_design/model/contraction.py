"""Assumption 3: the fixed point (20) for u_ad is a contraction, eqs. (21)–(23).

With the pseudo control v = b̂(y, u) of eq. (15), u = b̂⁻¹(y, v) and
v = y_d^{(r)} + u_L + u_ad − u_R of eq. (18) (so ∂v/∂u_ad = 1), the modelling
error Δ = b̂ − b of eq. (16) depends on u_ad through u, and

.. math::

    \\frac{\\partial\\Delta}{\\partial u_{ad}}
    = (\\hat b_u - b_u)\\,\\frac{\\partial u}{\\partial v}\\,\\frac{\\partial v}{\\partial u_{ad}}
    = \\frac{\\hat b_u - b_u}{\\hat b_u} = 1 - \\frac{b_u}{\\hat b_u},
    \\qquad b_u = \\partial b/\\partial u,\\; \\hat b_u = \\partial\\hat b/\\partial u,

which is eq. (22) (it needs b̂_u ≠ 0, i.e. b̂ invertible in u).  Derivation
of (22) ⇒ (23), checked here: with a = b_u, c = b̂_u ≠ 0,

    |1 − a/c| < 1  ⇔  0 < a/c < 2  ⇔  (sgn a = sgn c, a ≠ 0)  and  |a| < 2|c|
                   ⇔  sgn a = sgn c  and  |c| > |a|/2 > 0,

so the printed conditions (23) are exactly equivalent to (22) (no erratum).
They are decided in the division-free forms

* **sign condition** (first line of (23)): ``b_u · b̂_u > 0`` (same strict sign,
  both non-zero; implies ``|b_u|/2 > 0`` and b̂_u ≠ 0);
* **ratio condition** (second line, scaled by 2): ``2|b̂_u| − |b_u| > 0``;

each with :func:`nmpnn_design.proofs.prover.prove` on the whole box z × η × u (the
paper's "entire input domain"; a bounded u-range is required, erratum 5).
When both are proved, the contraction constant is bounded rigorously by
proving (22) itself, ``|1 − b_u/b̂_u| < 1``: its margin m gives
``|∂Δ/∂u_ad| ≤ L = 1 − m < 1`` on the box (a cross-check of the
equivalence above as well).

Pictures and "where does it hold" analyses use the combined indicator
``min(b_u·b̂_u, 2|b̂_u| − |b_u|) > 0`` (⇔ (23)): :func:`contraction_map` maps it
on a 2-D slice, :func:`find_valid_range` finds by bisection how far one axis
of the box must shrink for (23) to be proved.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Optional, Sequence

import casadi as ca
import numpy as np

from ..core import format as _format
from ..core.errors import InputError
from ..core.figure import Plot
from ..core.jsonable import dataclass_to_dict
from ..core.sets import Box
from ..core.verdict import Verdict
from ..proofs.prover import PROOF_BOXES, ProofResult, prove

__all__ = ["ContractionResult", "ValidRange", "check_contraction", "check_spec_contraction",
           "contraction_functions", "contraction_map", "find_valid_range", "plot_contraction_map",
           "spec_contraction_inputs", "VALID_RANGE_MODES"]

#: How :func:`find_valid_range` shrinks an axis (see :class:`ValidRange`).
VALID_RANGE_MODES = ("lower", "upper", "symmetric")


@dataclass(frozen=True, kw_only=True, repr=False)
class ContractionResult(Verdict):
    """Assumption 3 / eq. (23) decided on a box (``method`` "proved": interval branch
    and bound, a refuting witness confirmed by plain and rigorous evaluation).

    Attributes
    ----------
    holds : bool or None
    verdict : {"proved", "refuted", "undecided"}
        ``holds`` spelled as the prover does (read-only).
    box : dict
        The box (axis name -> [lower, upper]).
    db_du, dbhat_du : str
        ∂b/∂u and ∂b̂/∂u as printed by CasADi.
    sign_condition : ProofResult
        ``b_u · b̂_u > 0`` on the box (first line of (23)).
    ratio_condition : ProofResult
        ``2|b̂_u| − |b_u| > 0`` on the box (second line of (23), times 2).
    factor_condition : ProofResult or None
        The last proved ``|1 − b_u/b̂_u| < t`` (eq. (22) with t = 1, then t bisected
        toward the sampled maximum); run only when both conditions are proved.
    contraction_bound : float or None
        Rigorous L with ``|∂Δ/∂u_ad| ≤ L < 1`` on the box (from ``factor_condition``).
    contraction_observed : float or None
        Largest |∂Δ/∂u_ad| found at sample points (grid, corners, random; plain
        float), a lower estimate: the true supremum lies in
        ``[contraction_observed, contraction_bound]``.
    witness : dict or None
        A point (axis name -> value) where (23) fails.
    witness_values : dict or None
        ``db_du``, ``dbhat_du`` and ``dDelta_du_ad`` = 1 − b_u/b̂_u at the witness (plain float).
    sign_margin, ratio_margin : float or None
        Rigorous lower bounds of ``b_u·b̂_u`` and ``2|b̂_u| − |b_u|`` over the box
        (when proved).
    elapsed_seconds : float
    reason : str
    """

    holds: Optional[bool]
    box: dict
    db_du: str
    dbhat_du: str
    sign_condition: ProofResult
    ratio_condition: ProofResult
    factor_condition: Optional[ProofResult]
    contraction_bound: Optional[float]
    contraction_observed: Optional[float]
    witness: Optional[dict]
    witness_values: Optional[dict]
    sign_margin: Optional[float]
    ratio_margin: Optional[float]
    elapsed_seconds: float
    reason: str

    _key_numbers = ("contraction_bound", "contraction_observed", "sign_margin", "ratio_margin")

    @property
    def method(self) -> str:
        return "proved"

    @property
    def verdict(self) -> str:
        return {True: "proved", False: "refuted", None: "undecided"}[self.holds]

    def to_dict(self) -> dict:
        return dataclass_to_dict(self) | {"verdict": self.verdict} | self.protocol_dict()


class _Conditions:
    """The scalar functions of (22)/(23) over the box axes, built symbolically."""

    def __init__(self, b, bhat, u, box: Box):
        if not isinstance(box, Box):
            raise InputError(f"box must be a nmpnn_design.core.sets.Box, got {type(box).__name__}", "box")
        b = _scalar_sx(b, "b")
        bhat = _scalar_sx(bhat, "bhat")
        if not (isinstance(u, ca.SX) and u.is_symbolic() and u.numel() == 1):
            raise InputError("u must be a scalar symbolic casadi.SX", "u")
        if u.name() not in box.names:
            raise InputError(f"the box has no axis {u.name()!r} for the input; axes are {box.names}"
                             " (a bounded u-range is required)", "box")
        self.box = box
        self.db_du = ca.jacobian(b, u)
        self.dbhat_du = ca.jacobian(bhat, u)
        axes = [ca.SX.sym(name) for name in box.names]
        by_name = dict(zip(box.names, axes))
        old, new = [], []
        for sym in ca.symvar(ca.vertcat(b, bhat, u)):
            if sym.name() not in by_name:
                raise InputError(f"expression uses the symbol {sym.name()!r}, which is not an axis "
                                 f"of the box {box.names}", "box")
            old.append(sym)
            new.append(by_name[sym.name()])
        bu, bhu = ca.substitute([self.db_du, self.dbhat_du], old, new)
        self.bu_x, self.bhu_x = bu, bhu
        self.axes = axes

        def fn(name, expr):
            return ca.Function(name, axes, [expr], list(box.names), [name])

        self.sign = fn("sign23", bu * bhu)
        self.ratio = fn("ratio23", 2 * ca.fabs(bhu) - ca.fabs(bu))
        self.factor = fn("factor22", ca.fabs(1 - bu / bhu))
        self.combined = fn("cond23", ca.fmin(bu * bhu, 2 * ca.fabs(bhu) - ca.fabs(bu)))
        self.values = ca.Function("values23", axes, [bu, bhu, 1 - bu / bhu])

    def observed_factor(self, n_random: int = 4000, seed: int = 0) -> float:
        """Largest plain-float |1 − b_u/b̂_u| on a grid, the corners and random points."""
        box = self.box
        pts = np.vstack([box.grid(5), box.corners(), box.sample(n_random, seed)])
        dd = np.array(self.values.map(len(pts))(*pts.T)[2]).ravel()
        return float(np.max(np.abs(dd)))

    def values_at(self, point: Mapping[str, float]) -> dict:
        x = [float(point[n]) for n in self.box.names]
        bu, bhu, dd = (float(v) for v in self.values(*x))
        return {"db_du": bu, "dbhat_du": bhu, "dDelta_du_ad": dd}


def _scalar_sx(expr, what: str):
    if isinstance(expr, (int, float)):
        expr = ca.SX(float(expr))
    if not isinstance(expr, ca.SX) or expr.numel() != 1:
        raise InputError(f"{what} must be a scalar casadi.SX expression", what)
    return expr


def contraction_functions(b, bhat, u, box: Box) -> dict:
    """The scalar CasADi Functions of (22)/(23) over the axes of ``box``.

    Returns
    -------
    dict
        ``"sign"``: b_u·b̂_u; ``"ratio"``: 2|b̂_u| − |b_u|; ``"factor"``:
        |1 − b_u/b̂_u| (eq. 22); ``"combined"``: min of sign and ratio
        ((23) ⇔ combined > 0); ``"values"``: (b_u, b̂_u, 1 − b_u/b̂_u).  Each takes one
        scalar input per box axis.
    """
    c = _Conditions(b, bhat, u, box)
    return {"sign": c.sign, "ratio": c.ratio, "factor": c.factor, "combined": c.combined,
            "values": c.values}


def check_contraction(b: ca.SX, bhat: ca.SX, u: ca.SX, box: Box, *, max_boxes: int = PROOF_BOXES) -> ContractionResult:
    """Decide Assumption 3 (eqs. (21)–(23)) on ``box``.

    Parameters
    ----------
    b : casadi.SX
        ż_r = b(z, η, u) of eq. (1).
    bhat : casadi.SX
        b̂(y, u) of eq. (15) written in the plant symbols (y = z1).
    u : casadi.SX
        The input symbol; ∂/∂u is taken symbolically.
    box : Box
        Axes named like the symbols (``z1..zr``, ``eta..``, ``u``); every free
        symbol of b and b̂ must be an axis.
    max_boxes : int
        Budget of each of the (up to three) proofs, in box evaluations (a count, not seconds: the verdict is
        the same on every machine, and ``verify`` re-runs this search for a claim stored as undecided).

    Returns
    -------
    ContractionResult
    """
    cond = _Conditions(b, bhat, u, box)
    budget = {"max_boxes": max_boxes}
    sign = prove(cond.sign, box, ">", 0.0, **budget)
    ratio = prove(cond.ratio, box, ">", 0.0, **budget)
    factor, bound, observed = None, None, None
    failed = [(name, p) for name, p in (("sign", sign), ("ratio", ratio)) if p.is_refuted]
    if failed:
        holds = False
        name, p = failed[0]
        witness = p.witness
        values = cond.values_at(witness)
        what = ("sgn(∂b/∂u) = sgn(∂b̂/∂u) ≠ 0 fails" if name == "sign"
                else "|∂b̂/∂u| > |∂b/∂u|/2 fails")
        reason = (f"(23) does not hold on the box: {what} at "
                  + ", ".join(f"{k} = {v:.6g}" for k, v in witness.items())
                  + f" (∂b/∂u = {values['db_du']:.6g}, ∂b̂/∂u = {values['dbhat_du']:.6g}, "
                  f"∂Δ/∂u_ad = {values['dDelta_du_ad']:.6g}); u_ad ↦ Δ is not a contraction there")
    elif sign.is_proved and ratio.is_proved:
        witness, values = None, None
        factor = prove(cond.factor, box, "<", 1.0, **budget)
        observed = cond.observed_factor()
        if factor.is_proved:
            factor, bound = _tighten_factor_bound(cond, box, factor, observed, budget)
        holds = True
        reason = (f"(23) proved on the box: b_u·b̂_u ≥ {sign.min_margin:.6g} > 0 and "
                  f"2|b̂_u| − |b_u| ≥ {ratio.min_margin:.6g} > 0")
        if bound is not None:
            reason += (f"; |∂Δ/∂u_ad| ≤ {bound:.6g} < 1 (eq. 22; largest sampled value "
                       f"{observed:.6g})")
        elif factor.is_refuted:  # cannot happen if (22) ⇔ (23); reported, never hidden
            reason += f"; but (22) is refuted at {factor.witness}: inconsistent, please report"
        else:
            reason += f"; the bound on |∂Δ/∂u_ad| from (22) is undecided after {factor.n_boxes} boxes"
    else:
        holds, witness, values = None, None, None
        reason = ("(23) undecided on the box: sign condition " + sign.verdict
                  + f" ({sign.reason}); ratio condition {ratio.verdict} ({ratio.reason})")
    elapsed = sign.elapsed_seconds + ratio.elapsed_seconds + (factor.elapsed_seconds if factor else 0)
    return ContractionResult(
        holds=holds, box=box.to_dict(), db_du=str(cond.db_du),
        dbhat_du=str(cond.dbhat_du), sign_condition=sign, ratio_condition=ratio,
        factor_condition=factor, contraction_bound=bound, contraction_observed=observed,
        witness=witness, witness_values=values,
        sign_margin=sign.min_margin if sign.is_proved else None,
        ratio_margin=ratio.min_margin if ratio.is_proved else None,
        elapsed_seconds=elapsed, reason=reason)


def _tighten_factor_bound(cond: _Conditions, box: Box, factor: ProofResult, observed: float,
                          budget: dict, steps: int = 8) -> tuple:
    """Rigorous bound L ≥ sup |1 − b_u/b̂_u| from the proof of (22), then bisected toward the
    sampled maximum: each proved ``|1 − b_u/b̂_u| < t`` gives the bound ``t − margin``, each
    refuted one a point whose value raises the lower end."""
    bound = float(np.nextafter(1.0 - factor.min_margin, np.inf))
    for _ in range(steps):
        target = observed + 0.5 * (bound - observed)
        if bound - observed <= 1e-9 * (1.0 + observed):
            break
        trial = prove(cond.factor, box, "<", target, **budget)
        if trial.is_proved:
            factor = trial
            bound = min(bound, float(np.nextafter(target - trial.min_margin, np.inf)))
        elif trial.is_refuted:       # a point with |1 − b_u/b̂_u| >= target: raise the floor
            observed = max(observed, trial.witness_value)
        else:
            break
    return factor, bound


def spec_contraction_inputs(spec, box: Optional[Box] = None) -> tuple:
    """``(b, bhat, u, box)`` of a :class:`~nmpnn_design.model.spec.DesignSpec`: the plant's b, the
    model's b̂ (y = z1), the input symbol and ``box`` (default: the spec's ``sets.full``).
    Unpack it into :func:`check_contraction`, :func:`contraction_map` or
    :func:`find_valid_range`."""
    return spec.plant.b, spec.model.bhat, spec.plant.u, spec.sets.full if box is None else box


def check_spec_contraction(spec, box: Optional[Box] = None, **kwargs) -> ContractionResult:
    """:func:`check_contraction` for a :class:`~nmpnn_design.model.spec.DesignSpec`: the plant's b,
    the model's b̂ (y = z1) and, by default, the spec's box ``sets.full``."""
    return check_contraction(*spec_contraction_inputs(spec, box), **kwargs)


# ---------------------------------------------------------------------------
# where does (23) hold?
# ---------------------------------------------------------------------------
def contraction_map(b, bhat, u, box: Box, axes: Sequence[str] = ("z1", "u"), *,
                    resolution: float = 1.0 / 128, max_boxes: int = 60_000) -> ProofResult:
    """Map where (23) holds on the 2-D slice ``axes`` of ``box``.

    Only the two ``axes`` are subdivided; every other axis keeps its *whole
    range*, so a green (proved) rectangle means (23) holds for all values of
    the other variables in the box, and a red (refuted) one that it fails for
    every value of them.  The search continues after counterexamples
    (``exhaustive``) down to ``resolution`` (fraction of each axis range).
    """
    cond = _Conditions(b, bhat, u, box)
    for a in axes:
        box.index(a)
    return prove(cond.combined, box, ">", 0.0, split_axes=tuple(axes), exhaustive=True,
                 min_width=resolution, max_boxes=max_boxes)


def plot_contraction_map(proof: ProofResult, axes: Sequence[str] = ("z1", "u"), ax=None,
                         title: Optional[str] = None):
    """Shade the proved (green), refuted (red) and undecided (grey) rectangles of a
    :func:`contraction_map` result on the ``axes`` slice; returns a :class:`~nmpnn_design.core.figure.Plot`
    (artists ``"collections"``: the shaded rectangles, ``"points"``: the witness, ``"legends"``)."""
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection
    from matplotlib.patches import Patch

    ix, iy = (proof.names.index(a) for a in axes)
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4.5))
    styles = ((proof.proved_boxes, "#4caf50", "(23) proved"),
              (proof.refuted_boxes, "#e53935", "(23) fails everywhere"),
              (proof.undecided_boxes, "#bdbdbd", "undecided"))
    handles, collections, points = [], [], ()
    for boxes, color, label in styles:
        if len(boxes):
            x0, x1 = boxes[:, 0, ix], boxes[:, 1, ix]
            y0, y1 = boxes[:, 0, iy], boxes[:, 1, iy]
            verts = np.stack([np.stack([x0, y0], 1), np.stack([x1, y0], 1),
                              np.stack([x1, y1], 1), np.stack([x0, y1], 1)], axis=1)
            collections.append(ax.add_collection(PolyCollection(verts, facecolors=color, edgecolors="none")))
        handles.append(Patch(color=color, label=label))
    if proof.witness is not None:
        points = tuple(ax.plot(proof.witness[axes[0]], proof.witness[axes[1]], "kx", label="witness"))
    all_boxes = [b for b, _, _ in styles if len(b)]
    if all_boxes:
        stacked = np.concatenate(all_boxes)
        ax.set_xlim(stacked[:, 0, ix].min(), stacked[:, 1, ix].max())
        ax.set_ylim(stacked[:, 0, iy].min(), stacked[:, 1, iy].max())
    others = [n for n in proof.names if n not in axes]
    ax.set_xlabel(axes[0])
    ax.set_ylabel(axes[1])
    ax.set_title(title or "Contraction condition (23)" +
                 (f" for all {', '.join(others)} in range" if others else ""))
    legend = ax.legend(handles=handles, loc="best", fontsize="small")
    return Plot(figure=ax.figure, axes=(ax,), artists={"collections": tuple(collections), "points": points,
                                                       "legends": (legend,)})


@dataclass(frozen=True, kw_only=True, repr=False)
class ValidRange(Verdict):
    """How far one axis of a box must shrink for (23) to be proved.

    Verdict (``method`` "proved"): ``holds`` is True when (23) is proved on some
    range found (``proved_range``), False when it is refuted even on the smallest
    range tried (a fraction ``tolerance`` of the width), None otherwise.

    ``mode`` says how the axis shrinks: ``"lower"`` raises its lower bound,
    ``"upper"`` lowers its upper bound, ``"symmetric"`` shrinks both ends
    toward the midpoint.  ``proved_range`` is the largest range found on which
    (23) is proved (None if none), ``failing_range`` the smallest one found on
    which it is refuted (with ``witness``); the true boundary lies between them.
    """

    holds: Optional[bool]
    axis: str
    mode: str
    full_range: tuple
    proved_range: Optional[tuple]
    failing_range: Optional[tuple]
    witness: Optional[dict]
    proved_result: Optional[ContractionResult]
    n_checks: int
    reason: str

    _key_numbers = ("proved_range", "failing_range", "n_checks")

    @property
    def method(self) -> str:
        return "proved"

    def to_dict(self) -> dict:
        return dataclass_to_dict(self, exclude=("proved_result",)) | {
            "contraction_bound": None if self.proved_result is None
            else self.proved_result.contraction_bound} | self.protocol_dict()


def _shrunk(lo: float, hi: float, mode: str, t: float) -> tuple:
    w = hi - lo
    if mode == "lower":
        return lo + t * w, hi
    if mode == "upper":
        return lo, hi - t * w
    return lo + 0.5 * t * w, hi - 0.5 * t * w


def find_valid_range(b, bhat, u, box: Box, axis: str = "u", mode: str = "lower", *,
                     tolerance: float = 1e-3, max_boxes: int = 2 * PROOF_BOXES) -> ValidRange:
    """Bisect on how much of ``axis`` must be cut away for (23) to be proved.

    The range of ``axis`` is shrunk by the fraction t ∈ [0, 1] of its width
    (see :class:`ValidRange` for ``mode``); the other axes keep their ranges.
    Since (23) on a box implies it on every sub-box, the set of t for which
    it is proved is an interval [t*, 1) and bisection brackets t* to
    ``tolerance``.  A check that stays undecided counts as "not proved".

    Parameters
    ----------
    max_boxes : int
        Budget of each proof of each (23) decision, in box evaluations.
    """
    if mode not in VALID_RANGE_MODES:
        raise InputError(f"mode must be one of {VALID_RANGE_MODES}, got {mode!r}", "mode")
    if not 0 < tolerance < 1:
        raise InputError(f"tolerance must be in (0, 1), got {tolerance}", "tolerance")
    i = box.index(axis)
    lo, hi = box.range_of(axis)
    if hi <= lo:
        raise InputError(f"the range of {axis} is a single point; nothing to shrink", "axis")

    def check(t):
        a, c = _shrunk(lo, hi, mode, t)
        low, up = box.lower.copy(), box.upper.copy()
        low[i], up[i] = a, c
        return (a, c), check_contraction(b, bhat, u, Box(box.names, low, up), max_boxes=max_boxes)

    n = 0
    proved = failing = witness = proved_result = None
    smallest_refuted = False
    rng, res = check(0.0)
    n += 1
    if res.verdict == "proved":
        proved, proved_result = rng, res
        t_lo, t_hi = 0.0, 0.0
    else:
        if res.verdict == "refuted":
            failing, witness = rng, res.witness
        t_lo, t_hi = 0.0, 1.0
        # the last usable t keeps a non-degenerate range
        t_max = 1.0 - tolerance
        rng, res = check(t_max)
        n += 1
        if res.verdict == "proved":
            proved, proved_result = rng, res
            t_hi = t_max
            while t_hi - t_lo > tolerance:
                t = 0.5 * (t_lo + t_hi)
                rng, res = check(t)
                n += 1
                if res.verdict == "proved":
                    proved, proved_result, t_hi = rng, res, t
                else:
                    if res.verdict == "refuted":
                        failing, witness = rng, res.witness
                    t_lo = t
        elif res.verdict == "refuted":
            failing, witness = rng, res.witness
            smallest_refuted = True
    full = (lo, hi)
    if proved == full:
        reason = f"(23) is proved on the whole range {axis} ∈ [{lo:g}, {hi:g}]"
    elif proved is not None:
        reason = (f"(23) is proved for {axis} ∈ [{proved[0]:.6g}, {proved[1]:.6g}] "
                  f"(other axes over their whole ranges)")
        if failing is not None:
            reason += (f" and fails for {axis} ∈ [{failing[0]:.6g}, {failing[1]:.6g}] "
                       f"(witness {_fmt(witness)})")
    else:
        reason = (f"(23) could not be proved on any range of {axis} obtained by mode "
                  f"{mode!r} (down to a fraction {tolerance:g} of the width)")
        if failing is not None:
            reason += f"; it fails at {_fmt(witness)}"
    holds = True if proved is not None else (False if smallest_refuted else None)
    return ValidRange(holds=holds, axis=axis, mode=mode, full_range=full, proved_range=proved,
                      failing_range=failing, witness=witness, proved_result=proved_result,
                      n_checks=n, reason=reason)


def _fmt(point: Optional[dict]) -> str:
    return _format.point(point, digits=6)
