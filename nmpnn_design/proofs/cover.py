"""Stored proofs: the bisection tree of a proved search (:class:`CoverProof`, the compact lossless JSON form
``bisection-preorder-v2``) and its replay (:func:`replay_proof`: one rigorous interval evaluation per leaf, no
search and no time budget)."""

from __future__ import annotations

import base64
import binascii
import math
import time
import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Optional

import numpy as np

from ..core.errors import InputError
from ..core.jsonable import dataclass_to_dict
from ..core.sets import Box
from .interval import RELATIONS, RelationMargin, format_box, program_of

if TYPE_CHECKING:
    import casadi as ca

__all__ = ["CoverProof", "ReplayResult", "replay_proof", "PROOF_FORMAT", "MAX_PROOF_NODES"]

#: ``format`` tag of :meth:`CoverProof.to_dict`.
PROOF_FORMAT = "bisection-preorder-v2"
#: Most nodes a stored proof may have (:meth:`CoverProof.from_dict` refuses larger ones before decompressing).
MAX_PROOF_NODES = 1 << 24


# ---------------------------------------------------------------------------
# stored proofs: the bisection tree of a proved search, and its replay
# ---------------------------------------------------------------------------
def _axis_dtype(dim: int) -> np.dtype:
    """Stored width of an axis index: one byte, two (little endian) above 256 axes."""
    return np.dtype(np.uint8) if dim <= 256 else np.dtype("<u2")


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, kw_only=True, eq=False)
class CoverProof:
    """A proof of ``f(x) <relation> bound`` on a box by a cover with sub-boxes.

    The cover is the bisection tree of :func:`prove`: the root is the box, a split
    node is bisected at the midpoint ``0.5·(lo + hi)`` of one axis into a left
    (lower) and a right (upper) child, and each leaf is a sub-box on which the
    interval enclosure of ``f`` satisfies the relation.  The leaves cover the box
    by construction, so re-checking the proof (:func:`replay_proof`) only needs one
    interval evaluation per leaf: no search, no time budget.

    Attributes
    ----------
    names : tuple of str
        Axis names of the box.
    lower, upper : ndarray, shape (dim,)
        The root box.
    relation : {">", ">=", "<", "<="}
    bound : float
        The statement proved: ``f <relation> bound`` on the box.
    tree : ndarray of uint8, shape (n_nodes,)
        The tree in preorder (left child before right): 1 = split node, 0 = leaf.
    axes : ndarray of int, shape (n_splits,)
        Split axis (index into ``names``) of each split node, in preorder.
    leaf_bounds : ndarray of float, shape (n_leaves,), or None
        Certified lower bound of the margin (``f − bound`` for ``>``/``>=``,
        ``bound − f`` for ``<``/``<=``) on each leaf, in preorder, as the search found
        them; not stored (:meth:`to_dict`): a proof read back has None, and
        :func:`replay_proof` recomputes them.

    Notes
    -----
    Compare two proofs by their :meth:`to_dict` (the arrays make ``==`` ambiguous).
    """

    names: tuple
    lower: np.ndarray
    upper: np.ndarray
    relation: str
    bound: float
    tree: np.ndarray
    axes: np.ndarray
    leaf_bounds: Optional[np.ndarray] = None

    def __post_init__(self):
        names = tuple(self.names)
        if not names or len(set(names)) != len(names) or not all(
                isinstance(n, str) and n for n in names):
            raise InputError(f"names must be unique non-empty strings, got {names!r}", "names")
        dim = len(names)
        arrays = {}
        for key in ("lower", "upper"):
            try:
                a = np.array(getattr(self, key), dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise InputError(f"{key} must be {dim} numbers", key) from None
            if a.shape != (dim,) or not np.all(np.isfinite(a)):
                raise InputError(f"{key} must be {dim} finite numbers, got {a}", key)
            arrays[key] = a
        if np.any(arrays["lower"] > arrays["upper"]):
            raise InputError("lower exceeds upper on some axis", "lower")
        if self.relation not in RELATIONS:
            raise InputError(f"relation must be one of {RELATIONS}, got {self.relation!r}",
                             "relation")
        if (isinstance(self.bound, (bool, np.bool_))
                or not isinstance(self.bound, (int, float, np.number))
                or not math.isfinite(float(self.bound))):
            raise InputError(f"bound must be a finite number, got {self.bound!r}", "bound")
        for key, kind in (("tree", "iub"), ("axes", "iu"), ("leaf_bounds", "f")):
            if key == "leaf_bounds" and self.leaf_bounds is None:
                continue
            a = np.asarray(getattr(self, key))
            if a.ndim != 1 or (a.dtype.kind not in kind and not (a.size == 0 and kind != "f")):
                raise InputError(f"{key} must be a one-dimensional array of "
                                 f"{'floats' if kind == 'f' else 'integers'}", key)
            arrays[key] = a
        if np.any((arrays["tree"] != 0) & (arrays["tree"] != 1)):
            raise InputError("tree entries must be 0 (leaf) or 1 (split)", "tree")
        if np.any(arrays["axes"] < 0):
            raise InputError("axis indices must be >= 0", "axes")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "bound", float(self.bound))
        for key, dtype in (("lower", float), ("upper", float), ("tree", np.uint8),
                           ("axes", np.int64), ("leaf_bounds", float)):
            if key in arrays:
                object.__setattr__(self, key, _readonly(arrays[key].astype(dtype)))

    @property
    def n_nodes(self) -> int:
        return int(len(self.tree))

    @property
    def n_splits(self) -> int:
        return int(self.tree.sum())

    @property
    def n_leaves(self) -> int:
        return self.n_nodes - self.n_splits

    @property
    def min_margin(self) -> float | None:
        """Smallest leaf margin bound of the search (None without ``leaf_bounds``)."""
        return float(self.leaf_bounds.min()) if self.leaf_bounds is not None and len(self.leaf_bounds) else None

    @property
    def box(self) -> Box:
        return Box(self.names, self.lower, self.upper)

    def to_dict(self) -> dict:
        """Compact lossless JSON form (format ``"bisection-preorder-v2"``).

        Floats are ``float.hex`` strings; ``cover`` is the base64 of the zlib-compressed bytes
        ``numpy.packbits`` of the preorder bits (``n_nodes`` of them, zero padded) followed by the axis
        indices as uint8 (little-endian uint16 for more than 256 axes).  The leaf margin bounds are not
        stored: the replay recomputes every leaf, and soundness rests on that alone.
        """
        raw = np.packbits(self.tree).tobytes() + self.axes.astype(_axis_dtype(len(self.names))).tobytes()
        return {"format": PROOF_FORMAT, "names": list(self.names),
                "lower": [float(v).hex() for v in self.lower],
                "upper": [float(v).hex() for v in self.upper],
                "relation": self.relation, "bound": self.bound.hex(), "n_nodes": self.n_nodes,
                "cover": base64.b64encode(zlib.compress(raw, 9)).decode("ascii")}

    @classmethod
    def from_dict(cls, d: dict) -> "CoverProof":
        """Inverse of :meth:`to_dict`, validated strictly.

        Raises
        ------
        InputError
            Naming the field: not a dict, missing or unknown keys, unknown format,
            wrong types, a float that is not a finite hex float, more than
            :data:`MAX_PROOF_NODES` nodes, bad base64 or zlib data, a cover of another
            length than its ``n_nodes`` imply (checked while decompressing, so a small
            entry cannot expand into a large one), nonzero padding bits, or ``axes`` that
            do not match the tree (see :func:`_tree_problem`).
        """
        if not isinstance(d, dict):
            raise InputError(f"a stored proof must be a dict, got {type(d).__name__}", "proof")
        keys = ("format", "names", "lower", "upper", "relation", "bound", "n_nodes", "cover")
        for key in keys:
            if key not in d:
                raise InputError("missing entry", key)
        unknown = sorted(set(d) - set(keys), key=str)
        if unknown:
            raise InputError(f"unknown entries {unknown}", str(unknown[0]))
        if d["format"] != PROOF_FORMAT:
            raise InputError(f"unknown proof format {d['format']!r}; this version reads "
                             f"{PROOF_FORMAT!r}", "format")
        names = d["names"]
        if not isinstance(names, list) or not names or not all(
                isinstance(n, str) and n for n in names) or len(set(names)) != len(names):
            raise InputError("must be a non-empty list of unique non-empty strings", "names")
        dim = len(names)
        lower, upper = (_read_hex_list(d[k], dim, k) for k in ("lower", "upper"))
        if np.any(lower > upper):
            raise InputError("lower exceeds upper on some axis", "lower")
        if not isinstance(d["relation"], str) or d["relation"] not in RELATIONS:
            raise InputError(f"must be one of {RELATIONS}, got {d['relation']!r}", "relation")
        bound = _read_hex(d["bound"], "bound")
        n_nodes = d["n_nodes"]
        if isinstance(n_nodes, bool) or not isinstance(n_nodes, int) or not 1 <= n_nodes <= MAX_PROOF_NODES \
                or n_nodes % 2 == 0:
            raise InputError(f"must be an odd integer in [1, {MAX_PROOF_NODES}] (a full binary tree), got "
                             f"{n_nodes!r}", "n_nodes")
        axis_dtype = _axis_dtype(dim)
        n_tree = (n_nodes + 7) // 8
        expected = n_tree + (n_nodes - 1) // 2 * axis_dtype.itemsize
        raw = _inflate_exactly(_read_b64(d["cover"], "cover"), expected, "cover")
        bits = np.unpackbits(np.frombuffer(raw[:n_tree], dtype=np.uint8))
        if bits[n_nodes:].any():
            raise InputError("nonzero padding bits after the last node", "cover")
        proof = cls(names=tuple(names), lower=lower, upper=upper, relation=d["relation"],
                    bound=bound, tree=bits[:n_nodes], axes=np.frombuffer(raw[n_tree:], dtype=axis_dtype))
        problem = _tree_problem(proof)
        if problem is not None:
            raise InputError(problem[1], problem[0])
        return proof

    def __repr__(self) -> str:
        margin = "none" if self.min_margin is None else f"{self.min_margin:.6g}"
        root = format_box(self.names, self.lower, self.upper)
        return (f"CoverProof(f {self.relation} {self.bound:g} on {root}: "
                f"{self.n_leaves} leaves, {self.n_splits} splits, min margin {margin})")


def _read_hex(value, key: str) -> float:
    if not isinstance(value, str):
        raise InputError(f"must be a hex float string (float.hex), got {value!r}", key)
    try:
        x = float.fromhex(value)
    except (ValueError, OverflowError):
        raise InputError(f"{value!r} is not a hex float", key) from None
    if not math.isfinite(x):
        raise InputError(f"must be finite, got {value!r}", key)
    return x


def _read_hex_list(values, n: int, key: str) -> np.ndarray:
    if not isinstance(values, list) or len(values) != n:
        raise InputError(f"must be a list of {n} hex floats (one per axis)", key)
    return np.array([_read_hex(v, key) for v in values])


def _read_b64(value, key: str) -> bytes:
    if not isinstance(value, str):
        raise InputError(f"must be a base64 string, got {type(value).__name__}", key)
    try:
        return base64.b64decode(value, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise InputError(f"invalid base64 ({exc})", key) from None


def _inflate_exactly(data: bytes, size: int, key: str) -> bytes:
    """The zlib ``data`` decompressed, which must be exactly ``size`` bytes; at most ``size + 1`` are ever
    produced (a compressed bomb is refused, not expanded)."""
    inflater = zlib.decompressobj()
    try:
        out = inflater.decompress(data, size + 1)
    except zlib.error as exc:
        raise InputError(f"invalid zlib data ({exc})", key) from None
    if len(out) != size or not inflater.eof or inflater.unused_data:
        raise InputError(f"the cover holds {'more than ' if len(out) > size else ''}{len(out)} bytes where its "
                         f"n_nodes imply {size}", key)
    return out


def _tree_problem(proof: CoverProof) -> tuple | None:
    """Is the preorder bit string a full binary tree matching ``axes`` (and ``leaf_bounds``, when present)?

    Walks the bits once: a stack of pending subtrees starts at 1, a node pops one
    and a split node pushes two; the string is a tree iff the stack first empties
    at the last bit.  Returns ``(field, message)`` for the first problem, else None.
    """
    n = proof.n_nodes
    if n == 0:
        return "tree", "empty tree"
    pending = 1 + np.cumsum(2 * proof.tree.astype(np.int64) - 1)   # after each node
    done = np.flatnonzero(pending == 0)
    if len(done) == 0:
        return "tree", (f"incomplete: {int(pending[-1])} subtrees missing after the last "
                        f"of its {n} nodes")
    if done[0] != n - 1:
        return "tree", (f"the tree is complete after node {int(done[0])} but the string has "
                        f"{n} nodes")
    if len(proof.axes) != proof.n_splits:
        return "axes", f"{len(proof.axes)} axis indices for {proof.n_splits} split nodes"
    dim = len(proof.names)
    out = np.flatnonzero(proof.axes >= dim)
    if len(out):
        return "axes", (f"split {int(out[0])} has axis index {int(proof.axes[out[0]])}, but the "
                        f"box has {dim} axes")
    if proof.leaf_bounds is None:
        return None
    if len(proof.leaf_bounds) != proof.n_leaves:
        return "leaf_bounds", f"{len(proof.leaf_bounds)} bounds for {proof.n_leaves} leaves"
    nan = np.flatnonzero(np.isnan(proof.leaf_bounds))
    if len(nan):
        return "leaf_bounds", f"NaN bound of leaf {int(nan[0])}"
    return None


def cover_proof_of(box: Box, relation: str, bound: float, n_nodes: int, split_log: list,
                 leaf_log: list) -> CoverProof:
    """The tree recorded by :func:`prove`, renumbered from creation order to preorder.

    ``split_log`` holds per batch ``(ids, axes, first)``: split node ids, their axes,
    and the id of the first child created (left children ``first + j``, right
    children ``first + k + j``); ``leaf_log`` holds ``(ids, margin lower bounds)``.
    Children are split in later batches than their parent, so subtree sizes follow
    from one backward pass over the batches and preorder positions from one forward
    pass (left child at parent + 1, right child after the left subtree).
    """
    size = np.ones(n_nodes, dtype=np.int64)
    for ids, _, first in reversed(split_log):
        k = len(ids)
        size[ids] = 1 + size[first:first + k] + size[first + k:first + 2 * k]
    pos = np.zeros(n_nodes, dtype=np.int64)
    for ids, _, first in split_log:
        k = len(ids)
        pos[first:first + k] = pos[ids] + 1
        pos[first + k:first + 2 * k] = pos[ids] + 1 + size[first:first + k]
    tree = np.zeros(n_nodes, dtype=np.uint8)
    axis_at = np.zeros(n_nodes, dtype=np.int64)
    bound_at = np.zeros(n_nodes)
    for ids, axes, _ in split_log:
        tree[pos[ids]] = 1
        axis_at[pos[ids]] = axes
    for ids, m_lo in leaf_log:
        bound_at[pos[ids]] = m_lo
    split = tree == 1
    return CoverProof(names=box.names, lower=box.lower, upper=box.upper, relation=relation,
                      bound=bound, tree=tree, axes=axis_at[split], leaf_bounds=bound_at[~split])


def _leaf_boxes(proof: CoverProof):
    """Rebuild the leaves of a well-formed tree (see :func:`_tree_problem`) in preorder.

    The right child of split node ``i`` is the next node ``j > i`` with the same
    number of pending subtrees before it (the left subtree keeps more pending), found
    with one stable sort of these small integers (radix sort in numpy).  The boxes are
    then built top-down one tree level at a time with the prover's arithmetic
    (midpoint ``0.5·(lo + hi)``), so the leaves are bit-identical to the proved boxes.

    Returns
    -------
    lo, hi : ndarray, shape (n_leaves, dim), or None
    problem : str or None
        A split of a zero-width axis (the prover never makes one).
    """
    tree = proof.tree
    n = proof.n_nodes
    before = np.concatenate([[1], 1 + np.cumsum(2 * tree[:-1].astype(np.int64) - 1)])
    order = np.argsort(before.astype(np.min_scalar_type(int(before.max()))), kind="stable")
    same = before[order[1:]] == before[order[:-1]]
    right_of = np.full(n, -1, dtype=np.int64)
    right_of[order[:-1][same]] = order[1:][same]
    split_rank = np.cumsum(tree, dtype=np.int64) - 1
    leaf_rank = np.cumsum(1 - tree, dtype=np.int64) - 1
    dim = len(proof.names)
    leaves_lo = np.empty((proof.n_leaves, dim))
    leaves_hi = np.empty((proof.n_leaves, dim))
    idx = np.zeros(1, dtype=np.int64)
    lo, hi = proof.lower[None, :].copy(), proof.upper[None, :].copy()
    while len(idx):
        is_split = tree[idx] == 1
        leaf = ~is_split
        leaves_lo[leaf_rank[idx[leaf]]] = lo[leaf]
        leaves_hi[leaf_rank[idx[leaf]]] = hi[leaf]
        p, p_lo, p_hi = idx[is_split], lo[is_split], hi[is_split]
        ax = proof.axes[split_rank[p]]
        rows = np.arange(len(p))
        a, b = p_lo[rows, ax], p_hi[rows, ax]
        flat = np.flatnonzero(b <= a)
        if len(flat):
            k = flat[0]
            return None, None, (f"split node {int(p[k])} bisects axis {proof.names[ax[k]]!r} "
                                f"of zero width on {format_box(proof.names, p_lo[k], p_hi[k])}")
        mid = 0.5 * (a + b)
        left_hi = p_hi.copy()
        left_hi[rows, ax] = mid
        right_lo = p_lo.copy()
        right_lo[rows, ax] = mid
        idx = np.concatenate([p + 1, right_of[p]])
        lo = np.concatenate([p_lo, right_lo])
        hi = np.concatenate([left_hi, p_hi])
    return leaves_lo, leaves_hi, None


@dataclass(frozen=True, kw_only=True)
class ReplayResult:
    """Outcome of :func:`replay_proof`.

    Attributes
    ----------
    holds : bool
        True iff the stored proof certifies the statement: every leaf satisfies the
        relation by a fresh rigorous interval evaluation.
    reason : str
        One line: what was checked, or what failed and where (leaf index and box).
    witness : dict or None
        The first failing leaf's box (axis name -> ``[lower, upper]``), if a leaf failed.
    n_leaves : int
        Leaves in the stored tree.
    min_margin : float or None
        Recomputed rigorous margin lower bound over all leaves (None unless ``holds``).
    elapsed_seconds : float
    """

    holds: bool
    reason: str
    witness: dict | None = None
    n_leaves: int = 0
    min_margin: float | None = None
    elapsed_seconds: float = 0.0

    @property
    def method(self) -> str:
        """How the verdict was obtained: ``"proved"`` (a rigorous cover of the box)."""
        return "proved"

    def to_dict(self) -> dict:
        return dataclass_to_dict(self) | {"method": self.method}

    def __repr__(self) -> str:
        margin = "none" if self.min_margin is None else f"{self.min_margin:.6g}"
        return (f"ReplayResult(holds={self.holds}, {self.n_leaves} leaves, min margin {margin}, "
                f"{self.elapsed_seconds:.3g} s: {self.reason})")


def replay_proof(f: ca.Function, proof: CoverProof, box: Box | None = None, relation: str | None = None,
                 bound: float | None = None, *, batch_size: int = 65536) -> ReplayResult:
    """Re-check a stored :class:`CoverProof` of ``f <relation> bound`` on a box.

    No search and no time budget, in time linear in the number of leaves:

    1. the statement given by the caller (``box``, ``relation``, ``bound``, any that
       are given) must be exactly the proof's (names, float bounds bit for bit): the
       statement certified is the caller's, not the file's;
    2. the bit string is walked to check the tree is well formed and to rebuild every
       leaf box (:func:`_leaf_boxes`); the leaves cover the root box by construction;
    3. the leaves are evaluated in batches with :meth:`IntervalProgram.evaluate`; each
       must satisfy the relation by its rigorous margin lower bound (``> 0`` for strict
       relations, ``>= 0`` otherwise).

    Soundness rests on step 3's fresh evaluation only (any tree that covers the box with
    leaves that all satisfy the relation is a proof, whoever wrote it).

    Parameters
    ----------
    f : casadi.Function or IntervalProgram
        The scalar-output Function of the statement.
    proof : CoverProof
    box : Box, optional
    relation : {">", ">=", "<", "<="}, optional
    bound : float, optional
    batch_size : int
        Leaves per vectorised evaluation.

    Returns
    -------
    ReplayResult
        ``holds`` False with the reason (and the failing leaf's box) when the proof does
        not certify the statement.

    Raises
    ------
    InputError
        ``f`` is not a scalar-output Function, ``proof`` not a CoverProof, or ``box``,
        ``relation``, ``bound``, ``batch_size`` malformed.
    """
    start = time.perf_counter()
    prog = program_of(f)
    if prog.n_out != 1:
        raise InputError(f"replay needs a scalar-output Function, got {prog.n_out} outputs", "f")
    if not isinstance(proof, CoverProof):
        raise InputError(f"proof must be a CoverProof, got {type(proof).__name__}", "proof")
    if box is not None and not isinstance(box, Box):
        raise InputError(f"box must be a nmpnn_design.core.sets.Box, got {type(box).__name__}", "box")
    if relation is not None and relation not in RELATIONS:
        raise InputError(f"relation must be one of {RELATIONS}, got {relation!r}", "relation")
    if bound is not None:
        try:
            bound = float(bound)
        except (TypeError, ValueError):
            raise InputError(f"bound must be a number, got {bound!r}", "bound") from None
    if int(batch_size) < 1:
        raise InputError(f"batch_size must be >= 1, got {batch_size}", "batch_size")

    statement = f"f {proof.relation} {proof.bound:g}"

    def result(holds, reason, witness=None, min_margin=None):
        return ReplayResult(holds=holds, reason=reason, witness=witness,
                            n_leaves=proof.n_leaves, min_margin=min_margin,
                            elapsed_seconds=time.perf_counter() - start)

    proof_box = format_box(proof.names, proof.lower, proof.upper)
    if box is not None and (box.names != proof.names or not np.array_equal(box.lower, proof.lower)
                            or not np.array_equal(box.upper, proof.upper)):
        return result(False, f"the proof covers {proof_box}, not the box asked "
                             f"{format_box(box.names, box.lower, box.upper)}")
    if relation is not None and relation != proof.relation:
        return result(False, f"the proof certifies {statement}, not the relation {relation!r} "
                             "asked")
    if bound is not None and bound != proof.bound:
        return result(False, f"the proof certifies {statement} (bound {proof.bound.hex()}), not "
                             f"the bound {bound!r} ({bound.hex()}) asked")
    if prog.dim != len(proof.names):
        return result(False, f"the proof has {len(proof.names)} axes {proof.names} but f has "
                             f"{prog.dim} inputs {prog.input_names}")
    problem = _tree_problem(proof)
    if problem is not None:
        return result(False, f"malformed proof tree ({problem[0]}): {problem[1]}")
    leaves_lo, leaves_hi, problem = _leaf_boxes(proof)
    if problem is not None:
        return result(False, f"malformed proof tree: {problem}")

    margin = RelationMargin(proof.relation, proof.bound)
    n = proof.n_leaves
    m_lo = np.empty(n)
    undefined = np.empty(n, dtype=bool)
    for s in range(0, n, int(batch_size)):
        e = min(s + int(batch_size), n)
        lo, hi, dom = prog.evaluate(leaves_lo[s:e], leaves_hi[s:e])
        m_lo[s:e] = margin.bounds(lo[:, 0], hi[:, 0])[0]
        undefined[s:e] = dom[:, 0]
    fails = np.flatnonzero(~margin.holds(m_lo))
    if len(fails):
        k = int(fails[0])
        where = format_box(proof.names, leaves_lo[k], leaves_hi[k])
        witness = {name: [float(a), float(b)]
                   for name, a, b in zip(proof.names, leaves_lo[k], leaves_hi[k])}
        why = (f"{statement} is not proved on leaf {k} of {n} {where}: rigorous margin "
               f"lower bound {m_lo[k]:.6g}"
               + (" (f may be undefined on the leaf)" if undefined[k] else "")
               + f"; {len(fails)} of {n} leaves fail")
        return result(False, why, witness)
    min_margin = float(m_lo.min())
    return result(True, f"replayed {n} leaves: {statement} holds on every leaf, min margin "
                        f"{min_margin:.6g}", min_margin=min_margin)
