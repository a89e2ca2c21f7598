"""Branch and bound over a box: :func:`prove` decides ``f(x) <relation> bound for all x in box`` with the
rigorous enclosures of :mod:`nmpnn_design.proofs.interval`, actively searches for counterexamples (confirmed in
ball arithmetic) and returns, with a proof, its bisection tree (:class:`~nmpnn_design.proofs.cover.CoverProof`)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np

from ..core.errors import InputError
from ..core.jsonable import dataclass_to_dict
from ..core.sets import Box
from .cover import CoverProof, cover_proof_of
from .interval import RELATIONS, IntervalProgram, RelationMargin, format_point, program_of

__all__ = ["PROOF_BOXES", "ProofResult", "prove"]

#: Budget of box evaluations of one proof search of a design (:func:`prove`'s ``max_boxes``): a count, not seconds,
#: so that a design decides the same on a slow machine and ``verify`` can re-run the same search (about 0.1-0.3 s
#: per proof here, at roughly a million boxes a second).
PROOF_BOXES = 200_000


# ---------------------------------------------------------------------------
# branch and bound
# ---------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class ProofResult:
    """Outcome of :func:`prove` for ``f(x) <relation> bound for all x in box``.

    Attributes
    ----------
    verdict : {"proved", "refuted", "undecided"}
    holds : bool or None
        True (proved), False (refuted), None (undecided).
    relation, bound : str, float
        The statement decided.
    names : tuple of str
        Box axis names (the order of the box arrays and of ``witness``).
    n_boxes : int
        Boxes processed (interval evaluations of ``f``).
    n_proved_boxes : int
        Boxes on which the relation was proved.
    min_margin : float or None
        Rigorous lower bound of the margin ``f − bound`` (for ``>``/``>=``) or
        ``bound − f`` (for ``<``/``<=``) over the proved region; None if nothing
        was proved.
    witness : dict or None
        A point violating the relation (axis name -> value), confirmed by plain
        float evaluation of the CasADi Function *and* by a rigorous arb-ball
        evaluation (or lying in a box whose interval enclosure violates the
        relation everywhere).
    witness_value : float or None
        Plain float value of ``f`` at the witness.
    proved_boxes, refuted_boxes, undecided_boxes : ndarray, shape (k, 2, dim)
        ``[lower, upper]`` of the boxes where the relation was proved, where it
        is violated everywhere, and which are left undecided (for plots).
    elapsed_seconds : float
    reason : str
        Human-readable explanation of the verdict.
    proof : CoverProof or None
        The bisection tree of the search when the verdict is "proved" (re-check it
        with :func:`replay_proof`, no search and no time budget); None otherwise.
    """

    verdict: str
    holds: bool | None
    relation: str
    bound: float
    names: tuple
    n_boxes: int
    n_proved_boxes: int
    min_margin: float | None
    witness: dict | None
    witness_value: float | None
    proved_boxes: np.ndarray = field(repr=False)
    refuted_boxes: np.ndarray = field(repr=False)
    undecided_boxes: np.ndarray = field(repr=False)
    elapsed_seconds: float = 0.0
    reason: str = ""
    proof: CoverProof | None = None

    @property
    def is_proved(self) -> bool:
        return self.verdict == "proved"

    @property
    def is_refuted(self) -> bool:
        return self.verdict == "refuted"

    @property
    def method(self) -> str:
        """How the verdict was obtained: ``"proved"`` (interval branch and bound)."""
        return "proved"

    def to_dict(self) -> dict:
        """All fields except the box arrays, which are replaced by their counts; the
        proof as :meth:`CoverProof.to_dict` (or None)."""
        d = dataclass_to_dict(self, exclude=("proved_boxes", "refuted_boxes", "undecided_boxes",
                                             "proof"))
        d["method"] = self.method
        d["n_refuted_boxes"] = int(len(self.refuted_boxes))
        d["n_undecided_boxes"] = int(len(self.undecided_boxes))
        d["proof"] = None if self.proof is None else self.proof.to_dict()
        return d

    def __repr__(self) -> str:
        margin = "none" if self.min_margin is None else f"{self.min_margin:.6g}"
        proof = "none" if self.proof is None else f"{self.proof.n_leaves} leaves"
        return (f"ProofResult({self.verdict}: f {self.relation} {self.bound:g} on "
                f"{'×'.join(self.names)}, {self.n_boxes} boxes, {self.n_proved_boxes} proved, "
                f"{len(self.refuted_boxes)} refuted, {len(self.undecided_boxes)} undecided, "
                f"min margin {margin}, proof {proof})")


def _plain_value(f: ca.Function, x: np.ndarray) -> float:
    """Plain float evaluation of the scalar output of ``f`` by CasADi itself."""
    args, pos = [], 0
    for i in range(f.n_in()):
        sp = f.sparsity_in(i)
        n = sp.numel()
        args.append(ca.DM(np.reshape(x[pos:pos + n], (sp.size1(), sp.size2()), order="F")))
        pos += n
    res = f.call(args)
    for r in res:
        if r.numel():
            return float(ca.DM(r).full().ravel(order="F")[0])
    return 0.0


def _confirm_witness(prog: IntervalProgram, margin: RelationMargin, x: np.ndarray):
    """Check a candidate counterexample: plain float *and* arb must both violate.

    Returns the plain float value if confirmed, else None.
    """
    from flint import arb

    value = _plain_value(prog.function, x)
    if not math.isfinite(value):
        return None
    mv = margin.value(value)
    if not (mv <= 0.0 if margin.strict else mv < 0.0):
        return None
    for prec in (128, 512):
        ball = prog.point_enclosure(x, prec)[0]
        if not ball.is_finite():
            continue
        mb = (ball - arb(margin.bound)) if margin.sign > 0 else (arb(margin.bound) - ball)
        if (mb <= 0) if margin.strict else (mb < 0):
            return value
    return None


def _check_prove_args(prog: IntervalProgram, box, relation, bound, max_boxes, max_seconds, min_width,
                      split_axes) -> tuple:
    """Validate the arguments of :func:`prove`.

    Returns
    -------
    bound : float
    min_width : float
        The relative minimum width (default ``2**-40``).
    split_idx : ndarray of int
        Indices of the axes that may be bisected.
    """
    if not isinstance(box, Box):
        raise InputError(f"box must be a nmpnn_design.core.sets.Box, got {type(box).__name__}", "box")
    if prog.n_out != 1:
        raise InputError(f"prove needs a scalar-output Function, got {prog.n_out} outputs", "f")
    if box.dim != prog.dim:
        raise InputError(f"box has {box.dim} axes {box.names} but f has {prog.dim} inputs "
                         f"{prog.input_names}", "box")
    if relation not in RELATIONS:
        raise InputError(f"relation must be one of {RELATIONS}, got {relation!r}", "relation")
    try:
        bound = float(bound)
    except (TypeError, ValueError):
        raise InputError(f"bound must be a number, got {bound!r}", "bound") from None
    if not math.isfinite(bound):
        raise InputError(f"bound must be finite, got {bound}", "bound")
    if int(max_boxes) < 1:
        raise InputError(f"max_boxes must be >= 1, got {max_boxes}", "max_boxes")
    if max_seconds is not None and not float(max_seconds) > 0:
        raise InputError(f"max_seconds must be > 0, got {max_seconds}", "max_seconds")
    min_width = 2.0 ** -40 if min_width is None else float(min_width)
    if not 0.0 <= min_width < 1.0:
        raise InputError(f"min_width must be in [0, 1), got {min_width}", "min_width")
    split_idx = np.array(prog.used_inputs if split_axes is None else
                         [box.index(a) for a in split_axes], dtype=int)
    return bound, min_width, split_idx


class _BranchAndBound:
    """State of one :func:`prove` search: the queue of boxes, the findings and the bisection tree.

    The bisection tree (recorded for the CoverProof): every queued box has a node id
    (the root is 0, children get consecutive ids when created); per batch, the split
    nodes with their axes and the proved leaves with their margin lower bounds.
    """

    def __init__(self, prog: IntervalProgram, box: Box, margin: RelationMargin, split_idx: np.ndarray,
                 min_width: float):
        self.prog, self.box, self.margin, self.min_width = prog, box, margin, min_width
        widths0 = box.widths.copy()
        self.scale = np.where(widths0 > 0, widths0, np.inf)   # zero-width axes are never split
        self.mask_axes = np.zeros(box.dim, dtype=bool)
        self.mask_axes[split_idx] = True
        self.proved, self.refuted, self.final = [], [], []
        self.min_margin = np.inf
        self.n_boxes = 0
        self.witness_x, self.witness_value = None, None
        self.domain_points = 0
        self.q_lo, self.q_hi = box.lower[None, :].copy(), box.upper[None, :].copy()
        self.q_id = np.zeros(1, dtype=np.int64)
        self.n_nodes = 1
        self.split_log, self.leaf_log = [], []

    def search(self, points: np.ndarray):
        """Rigorous point enclosures at ``points``; confirm the most violating few."""
        if self.witness_x is not None or len(points) == 0:
            return
        lo, hi, dom = self.prog.evaluate(points, points)
        self.domain_points += int(dom[:, 0].sum())
        m_lo, m_hi = self.margin.bounds(lo[:, 0], hi[:, 0])
        with np.errstate(all="ignore"):
            approx = 0.5 * (m_lo + m_hi)
        cand = np.flatnonzero((approx <= 0.0) & ~dom[:, 0])
        for i in cand[np.argsort(approx[cand])][:4]:
            value = _confirm_witness(self.prog, self.margin, points[i])
            if value is not None:
                self.witness_x, self.witness_value = points[i].copy(), value
                return

    def probe(self, seed: int):
        """Search counterexamples at the corners (up to 12 axes), the centre and 64 random points of the box."""
        rng = np.random.default_rng(seed)
        probes = [self.box.center[None, :], self.box.sample(64, rng)]
        if self.box.dim <= 12:
            probes.insert(0, self.box.corners())
        self.search(np.concatenate(probes))

    def run(self, max_boxes, max_seconds, batch_size: int, exhaustive: bool, start: float) -> str:
        """Process the queue batch by batch until it is empty or a budget or a counterexample stops it.

        Returns the reason of the stop, ``""`` when the queue ran empty.
        """
        while len(self.q_lo):
            if self.witness_x is not None and not exhaustive:
                return "counterexample found"
            if self.n_boxes >= max_boxes:
                return f"box budget max_boxes={max_boxes} exhausted"
            if max_seconds is not None and time.perf_counter() - start > max_seconds:
                return f"time budget max_seconds={max_seconds} exhausted"
            self._step(min(len(self.q_lo), batch_size, max_boxes - self.n_boxes))
        return ""

    def _step(self, take: int):
        """Evaluate the first ``take`` queued boxes: record the proved and refuted ones, bisect the others."""
        b_lo, b_hi, b_id = self.q_lo[:take], self.q_hi[:take], self.q_id[:take]
        self.q_lo, self.q_hi, self.q_id = self.q_lo[take:], self.q_hi[take:], self.q_id[take:]
        self.n_boxes += take
        lo, hi, _ = self.prog.evaluate(b_lo, b_hi)
        m_lo, m_hi = self.margin.bounds(lo[:, 0], hi[:, 0])
        ok = self.margin.holds(m_lo)
        bad = self.margin.violated(m_hi) & ~ok
        if ok.any():
            self.proved.append(np.stack([b_lo[ok], b_hi[ok]], axis=1))
            self.min_margin = min(self.min_margin, float(m_lo[ok].min()))
            self.leaf_log.append((b_id[ok], m_lo[ok]))
        if bad.any():
            self.refuted.append(np.stack([b_lo[bad], b_hi[bad]], axis=1))
            if self.witness_x is None:
                # the enclosure violates the relation on the whole box: any point is a witness
                self.witness_x = 0.5 * (b_lo[bad][0] + b_hi[bad][0])
                self.witness_value = _plain_value(self.prog.function, self.witness_x)
        rest = ~(ok | bad)
        if rest.any():
            self._bisect(b_id[rest], b_lo[rest], b_hi[rest])

    def _bisect(self, u_id: np.ndarray, u_lo: np.ndarray, u_hi: np.ndarray):
        """Search their midpoints, then queue both halves of the undecided boxes along their widest split axis.

        Boxes already at the minimum width on every split axis are set aside as final (undecided).
        """
        mid = 0.5 * (u_lo + u_hi)
        self.search(mid)
        rel = np.where(self.mask_axes, (u_hi - u_lo) / self.scale, -1.0)
        axis = np.argmax(rel, axis=1)
        small = rel[np.arange(len(axis)), axis] <= self.min_width
        if small.any():
            self.final.append(np.stack([u_lo[small], u_hi[small]], axis=1))
        keep = ~small
        s_lo, s_hi, s_ax, s_mid = u_lo[keep], u_hi[keep], axis[keep], mid[keep]
        rows = np.arange(len(s_ax))
        left_hi = s_hi.copy()
        left_hi[rows, s_ax] = s_mid[rows, s_ax]
        right_lo = s_lo.copy()
        right_lo[rows, s_ax] = s_mid[rows, s_ax]
        self.q_lo = np.concatenate([self.q_lo, s_lo, right_lo])
        self.q_hi = np.concatenate([self.q_hi, left_hi, s_hi])
        # children ids: the left ones n_nodes .. n_nodes+k-1, then the right ones
        self.split_log.append((u_id[keep], s_ax, self.n_nodes))
        self.q_id = np.concatenate([self.q_id, np.arange(self.n_nodes, self.n_nodes + 2 * len(s_ax))])
        self.n_nodes += 2 * len(s_ax)

    def result(self, relation: str, bound: float, stop_reason: str, start: float) -> ProofResult:
        """The verdict, its reason and (when proved) the :class:`CoverProof`, as a :class:`ProofResult`."""
        box = self.box
        if len(self.q_lo):
            self.final.append(np.stack([self.q_lo, self.q_hi], axis=1))
        empty = np.zeros((0, 2, box.dim))
        proved_b = np.concatenate(self.proved) if self.proved else empty
        refuted_b = np.concatenate(self.refuted) if self.refuted else empty
        undecided_b = np.concatenate(self.final) if self.final else empty
        n_proved = len(proved_b)
        statement = f"f {relation} {bound:g} on the box"
        proof = None
        if self.witness_x is not None:
            verdict, holds = "refuted", False
            reason = (f"{statement} fails at {format_point(box.names, self.witness_x)}: "
                      f"f = {self.witness_value:.6g} (confirmed by plain float and rigorous evaluation)")
        elif len(undecided_b) == 0 and len(refuted_b) == 0:
            verdict, holds = "proved", True
            reason = (f"{statement} proved on {n_proved} boxes; rigorous margin >= {self.min_margin:.6g}")
            proof = cover_proof_of(box, relation, bound, self.n_nodes, self.split_log, self.leaf_log)
        else:
            verdict, holds = "undecided", None
            why = stop_reason or ("boxes reached the minimum width "
                                  f"{self.min_width:g} (relative) without a decision")
            reason = (f"{statement} undecided: {why}; {len(undecided_b)} boxes left undecided, "
                      f"{n_proved} proved, no counterexample found")
            if self.domain_points:
                reason += (f"; f is undefined (outside the domain of some operation) at "
                           f"{self.domain_points} probed points")
        return ProofResult(
            verdict=verdict, holds=holds, relation=relation, bound=bound, names=box.names,
            n_boxes=self.n_boxes, n_proved_boxes=n_proved,
            min_margin=None if n_proved == 0 else float(self.min_margin),
            witness=None if self.witness_x is None else dict(zip(box.names, map(float, self.witness_x))),
            witness_value=None if self.witness_value is None else float(self.witness_value),
            proved_boxes=proved_b, refuted_boxes=refuted_b, undecided_boxes=undecided_b,
            elapsed_seconds=time.perf_counter() - start, reason=reason, proof=proof)


def prove(f: ca.Function, box: Box, relation: str = ">", bound: float = 0.0, *,
          max_boxes: int = PROOF_BOXES, max_seconds: float | None = None, min_width: float | None = None,
          split_axes: Sequence[str] | None = None, exhaustive: bool = False,
          batch_size: int = 8192, seed: int = 0) -> ProofResult:
    """Decide ``f(x) <relation> bound`` for all ``x`` in ``box`` by branch and bound.

    Each box is enclosed with :func:`interval_eval`; boxes whose enclosure
    satisfies the relation are *proved*, boxes whose enclosure violates it
    everywhere are *refuted*, the others are bisected along their widest axis
    (relative to the initial box).  Meanwhile counterexamples are searched
    actively: the corners, the centre and random points of the initial box and
    the midpoint of every undecided box are evaluated, and a point counts as a
    refutation only if the plain float value of ``f`` (CasADi) violates the
    relation and an arb-ball evaluation confirms it rigorously.

    Parameters
    ----------
    f : casadi.Function or IntervalProgram
        Scalar-output SX Function; ``box`` axes map to its flattened inputs in order.
    box : Box
        The set (its axis count must equal the number of inputs of ``f``).
    relation : {">", ">=", "<", "<="}
    bound : float
    max_boxes : int
        Budget of box evaluations: the search, and so its verdict, is the same on every machine.
    max_seconds : float, optional
        An extra wall-clock cap for interactive exploration (checked between batches; one batch takes
        milliseconds).  Default: none.  No claim of the toolbox uses it: a verdict that depends on the machine's
        speed could not be re-derived by ``verify``.
    min_width : float, optional
        Boxes whose width on every split axis is at most ``min_width`` times the
        initial width are not split further (left undecided).  Default ``2**-40``.
    split_axes : sequence of str, optional
        Axes that may be bisected; default: the axes ``f`` depends on
        (splitting the others cannot tighten anything).  The others keep their
        whole range, so a proved box holds for every value of them (used for
        slice pictures).
    exhaustive : bool
        Keep classifying boxes after a counterexample is found (to map the
        proved / refuted regions); by default the search stops at the first
        confirmed counterexample.
    batch_size : int
        Boxes evaluated per vectorised call.
    seed : int
        Seed of the random probe points (results are reproducible).

    Returns
    -------
    ProofResult
        When proved, ``proof`` holds the bisection tree (:class:`CoverProof`): every
        evaluated box is a node, split nodes with their axis, the proved boxes as
        leaves with their margin lower bounds.  :func:`replay_proof` re-checks it.
    """
    prog = program_of(f)
    bound, min_width, split_idx = _check_prove_args(prog, box, relation, bound, max_boxes, max_seconds,
                                                    min_width, split_axes)
    start = time.perf_counter()
    bnb = _BranchAndBound(prog, box, RelationMargin(relation, bound), split_idx, min_width)
    bnb.probe(seed)
    stop_reason = bnb.run(max_boxes, max_seconds, batch_size, exhaustive, start)
    return bnb.result(relation, bound, stop_reason, start)
