"""The shape of a claim: its definition (compute and verify side by side) and its result.

A :class:`ClaimDef` is defined once per claim of the paper (or of the toolbox): its key,
title, kind, the keys of the claims it takes as hypotheses, the schema of its numbers, and
two methods kept together like cvxpy's ``Reduction.apply``/``invert``:

``compute(design) -> Claim``
    decide the claim for a :class:`~nmpnn_design.design.Design` (solvers allowed);
``verify(spec, claim, earlier, memo) -> (holds, method, message)``
    re-decide it from a spec and the numbers stored in a certificate, without the design
    solvers, raising :class:`Mismatch` when a stored number, witness or proof disagrees; the
    method it returns is the one ``compute`` must have stored (it is compared).  ``memo`` is the
    :class:`~nmpnn_design.core.memo.Memo` of this verification (its recomputations only: never a value of
    the design that wrote the certificate).

The hypothesis logic is applied here, once, for both directions: a claim whose
:attr:`ClaimDef.hypotheses` do not all hold cannot hold (:func:`conclude`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..core.errors import InputError
from ..core.jsonable import to_jsonable
from ..core.verdict import METHODS, Verdict

__all__ = ["KINDS", "SEARCH_BOXES", "SEARCH_MARGIN", "Claim", "ClaimDef", "Mismatch", "Number", "StoredClaims", "StoredNumbers", "StoredProofs", "conclude", "replay", "same_array",
           "same_witness", "undecided_search", "violated_at", "within_margin", "weakest_method", "witness_point"]

#: Kinds of statement a certificate keeps apart (docs/architecture.md, "Claims, the Design session and
#: certificates"): (a) the hypotheses of the paper's theorems, (b) the paper's conclusions, (c) what the
#: toolbox itself establishes about the closed loop, and the simulation evidence (labelled as such).
KINDS = ("hypothesis", "conclusion", "established", "evidence")

#: Relative tolerance for numbers that are recomputed in floating point.
RTOL = 1e-9

#: Strength of the methods, strongest first: a conclusion is only as strong as its weakest part.
_STRENGTH = {"exact": 0, "proved": 1, "numeric": 2, "sampled": 3}


class Mismatch(Exception):
    """A stored verdict, number, witness or proof disagrees with the recomputation."""


@dataclass(frozen=True)
class Number:
    """One number of a claim's schema.

    Attributes
    ----------
    name : str
    shape : str
        ``"scalar"``, or a shape in the plant's dimensions, e.g. ``"(n_eta, n_eta)"``, ``"(p,)"``.
    description : str
    unit : str
    integer : bool
        Stored as a JSON integer rather than a lossless float.
    optional : bool
        Present only in some outcomes (e.g. only when the claim holds).
    complex : bool
        May be complex.
    nonfinite : bool
        May be ±inf or nan (e.g. "no lower bound"); every other number must be finite.
    nonnegative : bool
        A norm, count, radius, tolerance or horizon: a stored negative value is malformed (whatever tolerance its
        comparison with the recomputation allows, e.g. an absolute one near 0).
    """

    name: str
    shape: str = "scalar"
    description: str = ""
    unit: str = ""
    integer: bool = False
    optional: bool = False
    complex: bool = False
    nonfinite: bool = False
    nonnegative: bool = False

    @property
    def ndim(self) -> int:
        """Number of dimensions of :attr:`shape` (0 for a scalar)."""
        return 0 if self.shape == "scalar" else self.shape.strip("()").rstrip(",").count(",") + 1


#: The work done by a budgeted search that ended undecided (one definition for every claim decided by one):
#: ``verify`` re-runs the search and compares (:func:`undecided_search`).
SEARCH_BOXES = Number("search_boxes", integer=True, optional=True, nonnegative=True,
                      description="boxes the design's budgeted search evaluated when it ended undecided (the work "
                                  "done; verify re-runs the search)")


class StoredNumbers(dict):
    """The numbers of a claim read from a certificate: a missing one is a :class:`Mismatch`."""

    def __missing__(self, key):
        raise Mismatch(f"number {key!r} is missing")


class StoredProofs(dict):
    """The proofs of a claim read from a certificate; :attr:`read` records the names a verifier looked up, so that a
    stored proof the verdict does not rest on (free text in a proof's place) is a :class:`Mismatch`."""

    def __init__(self, *args):
        super().__init__(*args)
        self.read = set()

    def get(self, key, default=None):
        self.read.add(key)
        return super().get(key, default)


class StoredClaims(dict):
    """The earlier claims read from a certificate, by key: one that could not be read is a
    :class:`Mismatch` of the claim that needs it."""

    def __missing__(self, key):
        raise Mismatch(f"claim {key!r}, which this claim reads, could not be read from the certificate")


@dataclass(frozen=True, kw_only=True, repr=False)
class Claim(Verdict):
    """One claim decided for one design, or read back from a certificate.

    Attributes
    ----------
    key, title, kind : str
        From the claim's definition.
    hypotheses : tuple of str
        Keys of the claims this one takes as hypotheses.
    holds : bool or None
        The verdict (None: undecided), after the hypothesis logic.
    method : {"exact", "proved", "sampled", "numeric"}
    reason : str
        One line for humans.
    numbers : dict
        The publishable numbers (schema :attr:`ClaimDef.numbers`), stored losslessly.
    witness : dict or None
        The counterexample, or the point that decided the claim.
    proofs : dict
        Name -> stored proof (:meth:`nmpnn_design.proofs.cover.CoverProof.to_dict`) of every
        branch-and-bound statement the verdict rests on; replayed by ``verify``.
    details : dict
        The full result objects as plain JSON (diagnostics; not re-checked).
    """

    key: str
    title: str
    kind: str
    hypotheses: tuple = ()
    holds: Optional[bool]
    method: str
    reason: str
    numbers: dict = field(default_factory=dict)
    witness: Optional[dict] = None
    proofs: dict = field(default_factory=dict)
    details: dict = field(default_factory=dict)

    _key_numbers = ()

    def __post_init__(self):
        if self.method not in METHODS:
            raise InputError(f"unknown method {self.method!r}; one of {METHODS}", "method")
        if self.kind not in KINDS:
            raise InputError(f"unknown kind {self.kind!r}; one of {KINDS}", "kind")

    def __repr__(self) -> str:
        reason = self.reason if len(self.reason) <= 90 else self.reason[:87] + "..."
        return f"<Claim {self.key}: {self.verdict_word} ({self.method}) — {reason}>"

    def to_dict(self) -> dict:
        """The claim as plain JSON (numbers and witness lossless, as a certificate stores them)."""
        return {"key": self.key, "title": self.title, "kind": self.kind,
                "hypotheses": list(self.hypotheses), "holds": self.holds, "method": self.method,
                "reason": self.reason, "numbers": to_jsonable(self.numbers),
                "witness": to_jsonable(self.witness), "proofs": self.proofs,
                "details": to_jsonable(self.details)}


def weakest_method(*methods: str) -> str:
    """The weakest of ``methods`` (exact > proved > numeric > sampled)."""
    return max(methods, key=_STRENGTH.__getitem__)


def conclude(holds: Optional[bool], method: str, reason: str, hypotheses: tuple,
             earlier: dict) -> tuple:
    """Apply the hypothesis logic: ``(holds, method, reason)`` of a claim given its own verdict
    and the verdicts of its hypotheses (``earlier``: key -> :class:`Claim`).

    A claim holds only if it holds itself *and* every hypothesis holds; it fails if a hypothesis
    fails; it is undecided if a hypothesis is undecided and none fails.  Its method is the
    weakest of its own and its hypotheses'.
    """
    if not hypotheses:
        return holds, method, reason
    hyps = [earlier[k] for k in hypotheses]
    failed = [h.key for h in hyps if h.holds is False]
    open_ = [h.key for h in hyps if h.holds is None]
    method = weakest_method(method, *(h.method for h in hyps))
    if failed:
        return False, method, f"hypothesis {', '.join(failed)} fails (on its own: {reason})"
    if open_:
        return (None if holds is not False else False), method, (
            f"hypothesis {', '.join(open_)} undecided (on its own: {reason})")
    return holds, method, reason


class ClaimDef:
    """Definition of one claim; subclasses set the class attributes and the two methods.

    Class attributes
    ----------------
    key : str
        Stable identifier (``"assumption2.input_sign"``).
    title : str
    kind : {"hypothesis", "conclusion", "established", "evidence"}
    hypotheses : tuple of str
        Keys of earlier claims this claim takes as hypotheses (logic, see :func:`conclude`).
    numbers : tuple of Number
        The schema of :attr:`Claim.numbers`.
    witness : str
        What the witness is (documentation and JSON Schema).
    proofs : tuple of str
        Names of the stored branch-and-bound proofs.
    reads : tuple of str
        Keys of earlier claims whose stored numbers ``verify`` reads (besides the hypotheses);
        when one of them is wrong this claim is not re-decided.
    failure_outcome : bool
        The claim may come with no numbers at all: the design it rests on could not be built
        (the witness then names the failing parameter).
    method : str
        How the claim is decided, for the documentation.
    """

    key: str = ""
    title: str = ""
    kind: str = "hypothesis"
    hypotheses: tuple = ()
    numbers: tuple = ()
    witness: str = ""
    proofs: tuple = ()
    reads: tuple = ()
    failure_outcome: bool = False
    method: str = ""

    # -- the two directions ----------------------------------------------------------------
    def compute(self, design) -> Claim:                     # pragma: no cover - abstract
        raise NotImplementedError

    def verify(self, spec, claim: Claim, earlier: dict, memo) -> tuple:    # pragma: no cover - abstract
        raise NotImplementedError

    # -- shared plumbing ---------------------------------------------------------------------
    def make(self, *, holds, method: str, reason: str, numbers: Optional[dict] = None,
             witness: Optional[dict] = None, proofs: Optional[dict] = None,
             details: Optional[dict] = None) -> Claim:
        """The :class:`Claim` of this definition with its own verdict (no hypothesis logic yet)."""
        numbers = dict(numbers or {})
        self.check_schema(numbers)
        return Claim(key=self.key, title=self.title, kind=self.kind, hypotheses=self.hypotheses,
                     holds=None if holds is None else bool(holds), method=method, reason=reason,
                     numbers=numbers, witness=witness, proofs=dict(proofs or {}),
                     details=dict(details or {}))

    def evaluate(self, design, earlier: dict) -> Claim:
        """:meth:`compute`, then the hypothesis logic against the ``earlier`` claims."""
        own = self.compute(design)
        holds, method, reason = conclude(own.holds, own.method, own.reason, self.hypotheses, earlier)
        return dataclasses.replace(own, holds=holds, method=method, reason=reason)

    def check_schema(self, numbers: dict):
        """Every number is in the schema with its type, number of dimensions and finiteness, and
        every required one is present; raises :class:`Mismatch`.  A claim with no numbers at all
        is the outcome of a design that could not be built (:attr:`failure_outcome`)."""
        if not numbers and self.failure_outcome:
            return
        schema = {n.name: n for n in self.numbers}
        unknown = sorted(set(numbers) - set(schema))
        if unknown:
            raise Mismatch(f"numbers {unknown} are not in the schema of {self.key}")
        missing = [n.name for n in self.numbers if not n.optional and n.name not in numbers]
        if missing:
            raise Mismatch(f"numbers {missing} of {self.key} are missing")
        for name, value in numbers.items():
            if not _fits(schema[name], value):
                number = schema[name]
                raise Mismatch(f"number {name} of {self.key} is not a {number.shape} "
                               f"{'integer' if number.integer else 'finite number' if not number.nonfinite else 'number'}"
                               f": {value!r:.80}")

    def check_shapes(self, numbers: dict, dims: dict):
        """Every array has the sizes its schema names: the plant's dimensions (``dims``: ``n_eta``, ``r``) exactly,
        any other symbol (``p``, ``n_runs``) the same wherever it occurs in this claim, ``deg`` free; raises
        :class:`Mismatch` (a 1×1 P for a 6-state realisation would otherwise reach the verifier)."""
        bound = dict(dims)
        for number in self.numbers:
            if number.ndim == 0 or number.name not in numbers:
                continue
            sizes = np.shape(numbers[number.name])
            for term, size in zip(_shape_terms(number.shape), sizes):
                symbols = [t for t in term if isinstance(t, str)]
                if symbols == ["deg"]:
                    continue
                constant = sum(t for t in term if isinstance(t, int))
                unknown = [s for s in symbols if s not in bound]
                known = constant + sum(bound[s] for s in symbols if s in bound)
                if len(unknown) == 1:
                    bound[unknown[0]] = size - known
                    if bound[unknown[0]] < 0:
                        raise Mismatch(f"number {number.name} of {self.key} has {size} entries, fewer than "
                                       f"{number.shape} allows")
                elif size != known:
                    raise Mismatch(f"number {number.name} of {self.key} has shape {sizes}, not {number.shape} with "
                                   + ", ".join(f"{k} = {v}" for k, v in bound.items()))

    def __repr__(self) -> str:
        return f"<ClaimDef {self.key}: {self.title}>"


def _shape_terms(shape: str) -> list:
    """``"(r + n_eta, p)"`` -> ``[["r", "n_eta"], ["p"]]`` (integers as ints): a shape of the schema as data."""
    terms = []
    for item in shape.strip("()").split(","):
        if item.strip():
            terms.append([int(t) if t.strip().isdigit() else t.strip() for t in item.split("+")])
    return terms


#: Largest integer a certificate may store (larger ones are no count of anything here).
_MAX_INTEGER = 2 ** 53


def _fits(number: Number, value) -> bool:
    """Does ``value`` have the type, dimensions and finiteness of ``number``?"""
    if number.integer and number.ndim == 0:
        return (isinstance(value, (int, np.integer)) and not isinstance(value, bool) and abs(int(value)) <= _MAX_INTEGER
                and not (number.nonnegative and value < 0))
    if number.integer:                 # an array of integers (stored losslessly as floats)
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError, OverflowError):
            return False
        return (arr.ndim == number.ndim and bool(np.all(np.isfinite(arr))) and bool(np.all(arr == np.round(arr)))
                and bool(np.all(np.abs(arr) <= _MAX_INTEGER)) and not (number.nonnegative and bool(np.any(arr < 0))))
    kinds = (float, int, np.floating, np.integer) + ((complex, np.complexfloating) if number.complex else ())
    if isinstance(value, bool) or not isinstance(value, (np.ndarray, list, tuple) + kinds):
        return False
    try:
        arr = np.asarray(value, dtype=complex if number.complex else float)
    except (TypeError, ValueError, OverflowError):
        return False
    return (arr.ndim == number.ndim and (number.nonfinite or bool(np.all(np.isfinite(arr))))
            and not (number.nonnegative and not bool(np.all(arr.real >= 0))))


# -- helpers for the verifiers ---------------------------------------------------------------
def same_array(name: str, stored, recomputed, rtol: float = RTOL, atol: float = 0.0):
    """Raise :class:`Mismatch` unless ``stored`` and ``recomputed`` agree (NaN equals NaN); a stored value that is
    not a number, or complex where the recomputation is real, is a :class:`Mismatch` too."""
    if np.iscomplexobj(stored) and not np.iscomplexobj(recomputed):
        raise Mismatch(f"{name}: stored {stored!r:.80} is complex, the recomputed value is real")
    try:
        stored = np.asarray(stored, dtype=complex if np.iscomplexobj(stored) else float)
        recomputed = np.asarray(recomputed, dtype=stored.dtype)
    except (TypeError, ValueError, OverflowError):
        raise Mismatch(f"{name}: stored {stored!r:.80} is not a number") from None
    if stored.shape != recomputed.shape or not np.allclose(stored, recomputed, rtol=rtol, atol=atol,
                                                           equal_nan=True):
        raise Mismatch(f"{name}: stored {np.array2string(stored, precision=10)} ≠ recomputed "
                       f"{np.array2string(recomputed, precision=10)}")


def same_witness(stored: Optional[dict], recomputed: Optional[dict], rtol: float = RTOL):
    """Raise :class:`Mismatch` unless both witnesses are absent or agree coordinate by coordinate."""
    if (stored is None) != (recomputed is None):
        raise Mismatch(f"witness: stored {stored} ≠ recomputed {recomputed}")
    if stored is None:
        return
    if set(stored) != set(recomputed):
        raise Mismatch(f"witness keys {sorted(stored)} ≠ {sorted(recomputed)}")
    for k in stored:
        same_array(f"witness.{k}", stored[k], recomputed[k], rtol=rtol, atol=1e-12)


def replay(claim: Claim, name: str, f, box, relation: str, bound: float):
    """Replay the stored proof ``name`` of ``f <relation> bound`` on ``box``.

    The statement (``f``, ``box``, ``relation``, ``bound``) is rebuilt by the caller from the
    spec and the stored numbers; the file only supplies the cover of boxes.  Returns the
    :class:`~nmpnn_design.proofs.cover.ReplayResult`; raises :class:`Mismatch` when the proof is
    missing, malformed, about another statement, or does not replay.
    """
    from ..proofs.cover import CoverProof, replay_proof

    stored = claim.proofs.get(name)
    if stored is None:
        raise Mismatch(f"the claim rests on a proof of '{name}', but none is stored")
    try:
        proof = CoverProof.from_dict(stored)
        result = replay_proof(f, proof, box=box, relation=relation, bound=bound)
    except InputError as exc:
        raise Mismatch(f"stored proof '{name}' is malformed or about another statement: {exc}") from None
    if not result.holds:
        raise Mismatch(f"stored proof '{name}' does not replay: {result.reason}")
    return result


#: A budgeted search that decides within this fraction of its budget decides on every machine (see
#: :func:`undecided_search`).
SEARCH_MARGIN = 0.9


def within_margin(boxes: int, budget: int) -> bool:
    """Did a search that decided after ``boxes`` of its ``budget`` decide within :data:`SEARCH_MARGIN` of it, so that
    the design's search, with the same budget, decides it too on any machine?"""
    return boxes <= SEARCH_MARGIN * budget


def undecided_search(what: str, numbers: dict, verdict: Optional[bool], decided_at: int, spent: int,
                     budget: int) -> str:
    """Check a claim stored as undecided (or only sampled) after a budgeted search against ``verify``'s re-run of
    the same search (same statement, same budget: a count of boxes, so the same on every machine).

    The stored verdict must not be weaker than what the re-run establishes: a re-run that proves or refutes the
    statement (``verdict``) with every proof it rests on finished within :data:`SEARCH_MARGIN` of its budget
    (``decided_at`` ≤ 0.9 ``budget`` boxes) is a :class:`Mismatch` — the design's search, with the same budget,
    decides it too, whatever the last bits of this machine's arithmetic (they move a search tree by a few boxes,
    not by a tenth of its budget).  A re-run that decides in the last tenth leaves the stored "undecided" standing
    (a search at its budget's margin; the message says so) provided the stored work covers the re-run's
    (``numbers["search_boxes"]`` ≥ ``spent``).  A re-run that is undecided too must have done the stored work
    (within 1 %).  Returns the message of the check.
    """
    if verdict is not None:
        word = "proves" if verdict else "refutes"
        if within_margin(decided_at, budget):
            raise Mismatch(f"{what}: the design's search {word} it after {decided_at} boxes, within "
                           f"{SEARCH_MARGIN:.0%} of its budget of {budget} boxes a proof: it cannot be stored as "
                           "undecided")
        if numbers["search_boxes"] < spent:
            raise Mismatch(f"{what}: stored work {numbers['search_boxes']} boxes, less than the {spent} the search "
                           "needs to reach its margin")
        return (f"{what}: undecided as stored; the same search here {word} it after {decided_at} boxes, in the last "
                f"tenth of the budget of {budget} (at the budget's margin, so not held against the certificate)")
    same_array("search_boxes", numbers["search_boxes"], spent, rtol=0.01)
    return f"{what}: undecided after {spent} boxes of search, here as stored"


def violated_at(f, point) -> bool:
    """Is ``f(point) ≤ 0`` rigorously (ball arithmetic at 128 and 512 bits)?  For a witness of a
    statement ``f > 0``."""
    from ..proofs.interval import point_enclosure

    for prec in (128, 512):
        ball = point_enclosure(f, point, prec)[0]
        if ball.is_finite() and ball <= 0:
            return True
    return False


def witness_point(box, witness) -> np.ndarray:
    """The witness as a point of ``box`` (axis order), or :class:`Mismatch` when it is not one."""
    if not isinstance(witness, dict) or set(witness) != set(box.names):
        raise Mismatch(f"witness {witness!r:.80} is not a point with the box axes {list(box.names)}")
    values = [witness[name] for name in box.names]
    if not all(isinstance(v, (float, int, np.floating, np.integer)) and not isinstance(v, bool) for v in values):
        raise Mismatch(f"witness coordinates must be numbers, got {witness!r:.80}")
    point = np.array(values, dtype=float)
    if not bool(np.all(box.contains(point[None, :]))):
        raise Mismatch(f"witness {witness} is not a point of the box {box.to_dict()}")
    return point
