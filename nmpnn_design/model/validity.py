"""Model validity on the operating set, proved before any design step.

Every hypothesis of the paper is a statement about the model functions on the compact
operating sets of eq. (1): ``b(z, η, u)`` on Ω_z × Ω_η × U (Assumption 2), ``f_η(z1, η)``
(or Δη) on Ω_z × Ω_η (the sector bound (2), Theorem 1), b̂(y, u) of eq. (15) and its
inverse (Assumption 3, eqs. (21)–(23)).  None of them means anything when a model
expression, or its first derivative, is not a finite real number somewhere on the set
(``1/z1`` on a box containing 0, ``log`` or ``sqrt`` of a range reaching ≤ 0, a constant
that folds to inf).  :func:`check_model_validity` decides this for every model expression
of a spec:

* **proved**: the rigorous interval enclosure (:class:`~nmpnn_design.proofs.interval.IntervalProgram`)
  of the expression *and of its gradient with respect to all its arguments* is finite, with
  no domain violation, on every box of a bisection cover of the set;
* **fails**: a witness point was found — a point where plain float64 evaluation (CasADi) of
  the value or of a derivative is inf or nan, or, for a pole at a point no float hits, two
  adjacent floating-point points between which a denominator changes sign (both signs
  confirmed rigorously, the denominator proved continuous between them);
* **undecided** (``holds=None``, method ``"sampled"``): neither within the time budget; every
  probed point evaluated finitely.  The spec is accepted and the reason recorded.

The domains (``docs/model-validity.md``):

=====================  ==========================================================
expression             set
=====================  ==========================================================
``plant.b``            z1..zr × η × u  (the whole operating box)
``plant.f_eta[i]``     z1 × η   (or ``plant.delta_eta[i]``, as the spec gives it)
``model.bhat``         y ∈ z1-range × u ∈ u-range
``model.bhat_inverse`` the image of that box under (y, u) ↦ (y, v = b̂(y, u)): the
                       points where the controller evaluates b̂⁻¹ (eq. (20)); checked
                       as a function of (y, u), the witness names y, u and v
=====================  ==========================================================
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Optional

import casadi as ca
import numpy as np

from ..core import format as _format
from ..core.errors import InputError, ModelValidityError
from ..core.sets import Box
from ..core.verdict import Verdict
from ..proofs.interval import IntervalProgram

if TYPE_CHECKING:
    from .plant import NormalFormPlant
    from .spec import ModelSpec, OperatingSets

__all__ = ["ModelValidity", "ModelExpression", "check_model_validity", "model_expressions",
           "require_model_validity", "DEFAULT_MAX_BOXES"]

#: Total budget of :func:`check_model_validity` in boxes evaluated, shared by the expressions: a count of work, not
#: a time, so that the same spec is decided the same way on every machine, busy or idle (``verify`` re-decides it
#: when it loads the spec).  About 3 s on a 2-core machine (370 000 boxes a second).
DEFAULT_MAX_BOXES = 1_000_000
# Boxes narrower than this fraction of the initial width on every axis are not split further.
_MIN_RELATIVE_WIDTH = 2.0 ** -30
_BATCH = 4096
# Sub-boxes searched for a sign change of a denominator when the bisection stalls.
_POLE_SEARCH_BOXES = 32
_RULE = ("a model expression and its first derivatives must be finite on the whole operating "
         "set (docs/model-validity.md)")
# Largest 3-point tensor grid probed on the whole box (else its corners).
_GRID_POINTS = 6561


@dataclass(frozen=True)
class ModelExpression:
    """One model expression and the set on which it must be finite.

    Attributes
    ----------
    key : str
        The spec entry (``"plant.b"``, ``"plant.f_eta[0]"``, ``"model.bhat"``).
    expr : casadi.SX
        The scalar expression in the symbols of ``args``.
    args : tuple of casadi.SX
        The scalar symbols the gradient is taken with respect to.
    box : Box
        The set: one axis per symbol of ``inputs``, named as the symbol.
    inputs : tuple of casadi.SX
        The symbols of the box axes; ``()`` means ``args``.
    defined : tuple
        ``(symbol, SX in inputs)`` pairs substituted *after* differentiation (``v = b̂(y, u)``
        for the inverse) and reported in the witness; ``()`` for none.
    """

    key: str
    expr: object
    args: tuple
    box: Box
    inputs: tuple = ()
    defined: tuple = ()


@dataclass(frozen=True, kw_only=True, repr=False)
class ModelValidity(Verdict):
    """Whether every model expression and its first derivatives are finite on the
    operating set (module docstring).

    Attributes
    ----------
    holds : bool or None
        True: proved for every expression; False: ``parameter`` fails at ``witness``;
        None: some expressions undecided within the budget (listed in ``undecided``).
    method : {"proved", "sampled"}
        ``"proved"`` when decided (a proof, or a witness confirmed by float evaluation and,
        for a pole, rigorous signs), ``"sampled"`` when undecided.
    reason : str
    witness : dict or None
        ``{"point": {name: value}, "part": "value" | "d/d<name>", "value": float}`` (the
        non-finite float value; for a pole the largest value found near it and the second
        point ``"point_other_side"``).
    parameter : str or None
        The failing expression key.
    expressions : tuple of str
        Keys of the expressions checked.
    undecided : tuple of str
        Keys neither proved nor refuted within the budget.
    n_boxes : int
        Interval evaluations (boxes) used.
    elapsed_seconds : float
    """

    holds: Optional[bool]
    method: str
    reason: str
    witness: Optional[dict]
    parameter: Optional[str]
    expressions: tuple
    undecided: tuple
    n_boxes: int
    elapsed_seconds: float
    _key_numbers = ("n_boxes", "elapsed_seconds")


def model_expressions(plant, sets, model=None) -> tuple:
    """The model expressions of a spec with their sets (the table of the module docstring).

    Parameters
    ----------
    plant : NormalFormPlant
        Eq. (1).  ``plant.f_eta`` is checked under the key ``plant.f_eta[i]``, or Δη under
        ``plant.delta_eta[i]`` when the plant was given by F, g and Δη.
    sets : OperatingSets
        Ω_z, Ω_η and the u-range (``spec.sets``).
    model : ModelSpec, optional
        b̂ of eq. (15) and its inverse (``spec.model``).

    Returns
    -------
    tuple of ModelExpression
    """
    full = sets.full
    z, eta, u = _elements(plant.z), _elements(plant.eta), plant.u
    out = [ModelExpression("plant.b", plant.b, tuple(z) + tuple(eta) + (u,), full)]
    internal_args = (z[0],) + tuple(eta)
    internal_box = full.select([s.name() for s in internal_args])
    use_delta = "delta_eta" in plant.expressions
    dyn, name = (plant.delta_eta, "delta_eta") if use_delta else (plant.f_eta, "f_eta")
    out += [ModelExpression(f"plant.{name}[{i}]", dyn[i], internal_args, internal_box)
            for i in range(plant.n_eta)]
    if model is not None:
        y, v = model.y, model.v
        (y_lo, y_hi), (u_lo, u_hi) = full.range_of(z[0].name()), full.range_of(u.name())
        yu_box = Box((y.name(), u.name()), np.array([y_lo, u_lo]), np.array([y_hi, u_hi]))
        out.append(ModelExpression("model.bhat", model.bhat_yu, (y, u), yu_box))
        if model.bhat_inverse_yv is not None:
            out.append(ModelExpression("model.bhat_inverse", model.bhat_inverse_yv, (y, v), yu_box,
                                       inputs=(y, u), defined=((v, model.bhat_yu),)))
    return tuple(out)


def check_model_validity(plant: NormalFormPlant, sets: OperatingSets, model: Optional[ModelSpec] = None, *, max_boxes: int = DEFAULT_MAX_BOXES,
                         max_seconds: Optional[float] = None) -> ModelValidity:
    """Decide whether every model expression and its gradient are finite on the operating set.

    Parameters
    ----------
    plant : NormalFormPlant
        Eq. (1): ``b`` and ``f_η`` (or Δη).
    sets : OperatingSets
        The compact sets Ω_z, Ω_η and the u-range.
    model : ModelSpec, optional
        b̂(y, u) of eq. (15) and b̂⁻¹(y, v) (domain: the image of the (z1, u) box, module
        docstring).
    max_boxes : int
        Total budget in boxes evaluated, shared by the expressions (each gets an equal share of what is left):
        the decision depends on the spec and this number only.
    max_seconds : float, optional
        An additional wall-clock cap, for interactive use only: with it the outcome may depend on the machine's
        speed (the spec loader and ``verify`` never pass it).

    Returns
    -------
    ModelValidity
        Holds (proved), fails at a witness (the first failing expression, in the order of
        :func:`model_expressions`) or undecided (``"sampled"``).
    """
    if isinstance(max_boxes, bool) or not isinstance(max_boxes, int) or max_boxes < 1:
        raise InputError(f"must be a positive integer, got {max_boxes!r}", "max_boxes")
    if max_seconds is not None and not (isinstance(max_seconds, (int, float)) and max_seconds > 0):
        raise InputError(f"must be a positive number, got {max_seconds!r}", "max_seconds")
    targets = model_expressions(plant, sets, model)
    start = time.perf_counter()
    n_boxes, undecided, notes = 0, [], []
    for i, target in enumerate(targets):
        share = max(max_boxes - n_boxes, 0) // (len(targets) - i)
        deadline = None
        if max_seconds is not None:
            deadline = time.perf_counter() + max(max_seconds - (time.perf_counter() - start), 0.0) / (len(targets) - i)
        outcome = _decide(target, share, deadline)
        n_boxes += outcome.n_boxes
        if outcome.witness is not None:
            return ModelValidity(holds=False, method="proved", reason=outcome.reason,
                                 witness=outcome.witness, parameter=target.key,
                                 expressions=tuple(t.key for t in targets), undecided=(),
                                 n_boxes=n_boxes, elapsed_seconds=time.perf_counter() - start)
        if not outcome.proved:
            undecided.append(target.key)
            notes.append(f"{target.key}: {outcome.reason}")
    keys = tuple(t.key for t in targets)
    elapsed = time.perf_counter() - start
    if undecided:
        budget = f"{max_boxes} boxes" + ("" if max_seconds is None else f" or {max_seconds:g} s")
        reason = (f"finiteness of {', '.join(undecided)} and their first derivatives on the "
                  f"operating set neither proved nor refuted within {budget}; accepted: "
                  + "; ".join(notes))
        return ModelValidity(holds=None, method="sampled", reason=reason, witness=None,
                             parameter=None, expressions=keys, undecided=tuple(undecided),
                             n_boxes=n_boxes, elapsed_seconds=elapsed)
    reason = (f"{', '.join(keys)} and their first derivatives are finite on the operating set "
              f"(interval enclosures finite on a cover of {n_boxes} boxes)")
    return ModelValidity(holds=True, method="proved", reason=reason, witness=None, parameter=None,
                         expressions=keys, undecided=(), n_boxes=n_boxes, elapsed_seconds=elapsed)


def require_model_validity(plant, sets, model=None, *, max_boxes: int = DEFAULT_MAX_BOXES,
                           max_seconds: Optional[float] = None) -> ModelValidity:
    """:func:`check_model_validity`, raising when an expression fails.

    Raises
    ------
    ModelValidityError
        (a :class:`~nmpnn_design.core.errors.SpecError`) naming the failing expression key, with
        the witness in the message and the result in ``.result``.
    """
    result = check_model_validity(plant, sets, model, max_boxes=max_boxes, max_seconds=max_seconds)
    if result.holds is False:
        raise ModelValidityError(result.reason, result.parameter, result)
    return result


# ---------------------------------------------------------------------------------------
# one expression
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Outcome:
    proved: bool
    witness: Optional[dict]
    reason: str
    n_boxes: int


class _Compiled:
    """The value and gradient of one expression as a Function of the box point."""

    def __init__(self, target: ModelExpression):
        outputs = ca.vertcat(target.expr, ca.jacobian(target.expr, ca.vertcat(*target.args)).T)
        self.labels = ("value",) + tuple(f"d/d{s.name()}" for s in target.args)
        self.names = target.box.names
        self.x = ca.vertcat(*(target.inputs or target.args))
        self.defined = None
        if target.defined:
            symbols, values = zip(*target.defined)
            outputs = ca.substitute(outputs, ca.vertcat(*symbols), ca.vertcat(*values))
            self.defined = ([s.name() for s in symbols],
                            ca.Function("defined", [self.x], [ca.vertcat(*values)]))
        self.outputs = outputs
        self.text = f"{target.key} = {_shorten(target.expr)}"
        self.function = ca.Function("model_expression", [self.x], [outputs])
        self.program = IntervalProgram(self.function)

    def floats(self, points: np.ndarray) -> np.ndarray:
        """Plain float64 values (CasADi), shape (N, n_out)."""
        return np.array(self.function(points.T)).reshape(len(self.labels), -1).T

    def witness(self, point: np.ndarray, values: np.ndarray) -> tuple:
        """(witness dict, reason) for a point where some output is not finite."""
        j = int(np.flatnonzero(~np.isfinite(values))[0])
        where = self.point(point)
        part = self.labels[j]
        what = "its value" if j == 0 else f"its derivative {part}"
        kind = ("nan (outside the domain: sqrt or log of a negative number, 0/0, inf - inf)"
                if math.isnan(values[j]) else
                f"{values[j]:g} (a pole, log(0) or a float64 overflow)")
        reason = (f"{self.text}: {what} is not finite at {_format.point(where, 16)}: float64 "
                  f"evaluation gives {kind}; {_RULE}")
        return {"point": where, "part": part, "value": float(values[j])}, reason

    def point(self, x: np.ndarray) -> dict:
        where = dict(zip(self.names, map(float, x)))
        if self.defined is not None:
            names, fn = self.defined
            where.update(zip(names, map(float, np.array(fn(x)).ravel())))
        return where


def _decide(target: ModelExpression, max_boxes: int, deadline: Optional[float]) -> _Outcome:
    """Prove, refute (a witness) or leave undecided the finiteness of one expression, evaluating at most
    ``max_boxes`` boxes in the bisection (and stopping at ``deadline`` of ``time.perf_counter`` when given)."""
    comp = _Compiled(target)
    box = target.box
    prog = comp.program
    used = np.zeros(box.dim, dtype=bool)
    used[list(prog.used_inputs)] = True
    scale = np.where(box.widths > 0, box.widths, np.inf)   # a zero-width axis is never split

    def probe(points):
        if len(points) == 0:
            return None
        values = comp.floats(points)
        bad = ~np.all(np.isfinite(values), axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            return comp.witness(points[i], values[i])
        return None

    rng = np.random.default_rng(0)
    grid = box.grid(3) if 3 ** box.dim <= _GRID_POINTS else box.corners()
    found = probe(np.concatenate([box.center[None, :], grid, box.sample(32, rng)]))
    if found is not None:
        return _Outcome(False, found[0], found[1], 0)
    lo, hi, dom = prog.evaluate(box.lower, box.upper)
    if np.all(np.isfinite(lo) & np.isfinite(hi) & ~dom):
        return _Outcome(True, None, "proved on the whole box", 1)
    pole = _pole_witness(comp, [grid])
    if pole is not None:
        return _Outcome(False, pole[0], pole[1], 1)
    q_lo, q_hi = box.lower[None, :].copy(), box.upper[None, :].copy()
    stalled_lo, stalled_hi = [], []
    n_boxes = 0
    while len(q_lo) and n_boxes < max_boxes and (deadline is None or time.perf_counter() < deadline):
        take = min(len(q_lo), _BATCH, max_boxes - n_boxes)
        b_lo, b_hi = q_lo[:take], q_hi[:take]
        q_lo, q_hi = q_lo[take:], q_hi[take:]
        n_boxes += take
        lo, hi, dom = prog.evaluate(b_lo, b_hi)
        ok = np.all(np.isfinite(lo) & np.isfinite(hi) & ~dom, axis=1)
        u_lo, u_hi = b_lo[~ok], b_hi[~ok]
        if not len(u_lo):
            continue
        mid = 0.5 * (u_lo + u_hi)
        found = probe(mid)
        if found is not None:
            return _Outcome(False, found[0], found[1], n_boxes)
        rel = np.where(used, (u_hi - u_lo) / scale, -1.0)
        axis = np.argmax(rel, axis=1)
        rows = np.arange(len(axis))
        small = rel[rows, axis] <= _MIN_RELATIVE_WIDTH
        stalled_lo.append(u_lo[small])
        stalled_hi.append(u_hi[small])
        keep = ~small
        s_lo, s_hi, s_ax, s_mid = u_lo[keep], u_hi[keep], axis[keep], mid[keep]
        rows = np.arange(len(s_ax))
        left_hi, right_lo = s_hi.copy(), s_lo.copy()
        left_hi[rows, s_ax] = s_mid[rows, s_ax]
        right_lo[rows, s_ax] = s_mid[rows, s_ax]
        q_lo = np.concatenate([q_lo, s_lo, right_lo])
        q_hi = np.concatenate([q_hi, left_hi, s_hi])
    left_lo = np.concatenate(stalled_lo + [q_lo])
    left_hi = np.concatenate(stalled_hi + [q_hi])
    if not len(left_lo):
        return _Outcome(True, None, f"proved on {n_boxes} boxes", n_boxes)
    pole = _pole_witness(comp, [Box(box.names, b_lo, b_hi).corners() for b_lo, b_hi in
                                zip(left_lo[:_POLE_SEARCH_BOXES], left_hi[:_POLE_SEARCH_BOXES])])
    if pole is not None:
        return _Outcome(False, pole[0], pole[1], n_boxes)
    why = ("budget exhausted" if len(q_lo) else
           f"boxes reached the minimum relative width {_MIN_RELATIVE_WIDTH:g}")
    return _Outcome(False, None, f"{why} with {len(left_lo)} boxes left whose interval "
                    "enclosure is not finite; float64 evaluation finite at every probed point",
                    n_boxes)


# ---------------------------------------------------------------------------------------
# poles no float point hits: a denominator changing sign
# ---------------------------------------------------------------------------------------
def _operations(roots):
    """``(index of the root, node)`` for every distinct operation node of the SX graphs of
    ``roots`` (each node once, with the first root that reaches it)."""
    seen = set()
    for j, root in enumerate(roots):
        stack = [root]
        while stack:
            e = stack.pop()
            h = e.element_hash()
            if h in seen or e.is_symbolic() or e.is_constant():
                continue
            seen.add(h)
            yield j, e
            stack.extend(e.dep(i) for i in range(e.n_dep()))


def _denominators(outputs) -> list:
    """``(SX, output index)`` of every distinct denominator (``a/d``, ``1/d``) in ``outputs``,
    with the first output that contains it (value before derivatives)."""
    found, keys = [], set()
    for j, e in _operations(_elements(outputs)):
        den = e.dep(1) if e.is_op(ca.OP_DIV) else e.dep(0) if e.is_op(ca.OP_INV) else None
        if den is not None and den.element_hash() not in keys:
            keys.add(den.element_hash())
            found.append((den, j))
    return found


def _has_sign_op(expr) -> bool:
    """Whether ``expr`` contains the only discontinuous operation the graphs can hold (sign)."""
    return any(e.is_op(ca.OP_SIGN) for _, e in _operations([expr]))


def _pole_witness(comp: _Compiled, point_sets: list):
    """Search for a denominator d that changes sign within one of ``point_sets`` (the grid of
    the box, or the corners of the boxes the bisection could not prove): bisect the segment
    between a point with d < 0 and one with d > 0 down to adjacent floats.
    Returns (witness, reason) or None."""
    dens = [(d, j) for d, j in _denominators(comp.outputs) if not _has_sign_op(d)]
    for d, j in dens:
        dfun = ca.Function("d", [comp.x], [d])
        dprog = IntervalProgram(dfun)
        for pts in point_sets:
            dv = np.array(dfun(pts.T)).ravel()
            neg, pos = np.flatnonzero(dv < 0), np.flatnonzero(dv > 0)
            if not (len(neg) and len(pos)):
                continue
            p, q = _bisect_sign(dfun, pts[neg[0]], pts[pos[0]])
            for x in (p, q):
                values = comp.floats(x[None, :])[0]
                if not np.all(np.isfinite(values)):
                    return comp.witness(x, values)
            proved = _sign_change_proved(dprog, p, q)
            if proved:
                values = comp.floats(np.stack([p, q]))
                part = comp.labels[j]
                what = "its value" if j == 0 else f"its derivative {part}"
                reason = (f"{comp.text}: {what} has a pole on the operating set: the denominator "
                          f"{_shorten(d)} changes sign between the adjacent points "
                          f"{_format.point(comp.point(p), 17)} and {_format.point(comp.point(q), 17)}"
                          " (signs and continuity proved by interval arithmetic), so it vanishes "
                          f"between them; {_RULE}")
                witness = {"point": comp.point(p), "point_other_side": comp.point(q), "part": part,
                           "value": float(np.max(np.abs(values[:, j])))}
                return witness, reason
    return None


def _bisect_sign(dfun, p: np.ndarray, q: np.ndarray) -> tuple:
    """Shrink the segment [p, q] (d(p) < 0 < d(q)) until its midpoint is one of its ends or
    d vanishes there (then both ends are that point)."""
    for _ in range(2200):
        m = 0.5 * (p + q)
        if np.array_equal(m, p) or np.array_equal(m, q):
            break
        dm = float(dfun(m))
        if dm == 0.0:
            return m, m
        if dm < 0:
            p = m
        else:
            q = m
    return p, q


def _sign_change_proved(dprog: IntervalProgram, p: np.ndarray, q: np.ndarray) -> bool:
    """d(p) < 0 < d(q) rigorously (arb balls at 128 bits: exact enough at adjacent floats) and
    d finite, hence continuous, on the hull of p and q (interval enclosure)."""
    h_lo, h_hi, h_dom = dprog.evaluate(np.minimum(p, q), np.maximum(p, q))
    if h_dom.any() or not (np.isfinite(h_lo[0, 0]) and np.isfinite(h_hi[0, 0])):
        return False
    d_p, d_q = dprog.point_enclosure(p)[0], dprog.point_enclosure(q)[0]
    return bool(d_p.is_finite() and d_q.is_finite() and d_p < 0 and d_q > 0)


def _shorten(expr) -> str:
    """CasADi's print of an expression, at most 80 characters."""
    return _format.shorten(str(expr), 80)


def _elements(v) -> list:
    return [v[i] for i in range(v.numel())]
