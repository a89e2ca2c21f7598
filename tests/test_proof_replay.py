"""Stored branch-and-bound proofs (CoverProof) and their replay: true inequalities replay,
the JSON form round-trips losslessly, every kind of tampering is detected, replay does no
search, and the proofs made inside the project's design replay against rebuilt Functions."""

from __future__ import annotations

import base64
import copy
import dataclasses
import json
import math
import zlib
from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

from nmpnn_design.core.errors import InputError
from nmpnn_design.core.sets import Box
from nmpnn_design.proofs.cover import PROOF_FORMAT, CoverProof, ReplayResult, replay_proof
from nmpnn_design.proofs.interval import IntervalProgram
from nmpnn_design.proofs.prover import prove
from nmpnn_design.section3.isps import closed_loop_expressions

X, Y, Z = ca.SX.sym("x"), ca.SX.sym("y"), ca.SX.sym("z")
# (x − y)² + 0.1 ≥ 0.1 > 0 everywhere, written expanded (the interval enclosure has to split)
F2 = ca.Function("f", [X, Y], [X ** 2 - 2 * X * Y + Y ** 2 + 0.1])
BOX2 = Box.from_ranges({"x": (-1.0, 1.0), "y": (-2.0, 3.0)})
# e^x ≥ 1 + x (convexity), so e^x − x + (y − z)² − 0.99 ≥ 0.01 > 0
F3 = ca.Function("g", [X, Y, Z], [ca.exp(X) - X + (Y - Z) ** 2 - 0.99])
BOX3 = Box.from_ranges({"x": (-1.0, 1.5), "y": (-1.0, 1.0), "z": (-0.5, 2.0)})


@pytest.fixture(scope="module")
def proof2():
    res = prove(F2, BOX2, ">=", 0.0)
    assert res.verdict == "proved" and res.proof is not None
    return res


@pytest.fixture(scope="module")
def proof3():
    res = prove(F3, BOX3, ">", 0.0)
    assert res.verdict == "proved" and res.proof is not None
    return res


def _boxes(proof: CoverProof) -> list:
    """Leaf boxes of a proof rebuilt independently, by a recursive preorder walk."""
    bits, axes = list(proof.tree), list(proof.axes)
    out, pos = [], [0, 0]                 # next bit, next axis

    def walk(lo, hi):
        bit = bits[pos[0]]
        pos[0] += 1
        if not bit:
            out.append((tuple(lo), tuple(hi)))
            return
        a = axes[pos[1]]
        pos[1] += 1
        mid = 0.5 * (lo[a] + hi[a])       # the prover's float midpoint
        walk(lo, hi[:a] + [mid] + hi[a + 1:])
        walk(lo[:a] + [mid] + lo[a + 1:], hi)

    walk(list(map(float, proof.lower)), list(map(float, proof.upper)))
    assert pos == [len(bits), len(axes)]
    return out


def _volume(boxes) -> Fraction:
    total = Fraction(0)
    for lo, hi in boxes:
        v = Fraction(1)
        for a, b in zip(lo, hi):
            v *= Fraction(b) - Fraction(a)
        total += v
    return total


# -- true inequalities replay ------------------------------------------------------------
@pytest.mark.parametrize("which", ["2d", "3d"])
def test_proofs_of_true_inequalities_replay(which, proof2, proof3):
    res, f, box, rel, true_min = {"2d": (proof2, F2, BOX2, ">=", 0.1),
                                  "3d": (proof3, F3, BOX3, ">", 0.01)}[which]
    p = res.proof
    assert p.n_leaves == res.n_proved_boxes and p.n_splits == p.n_leaves - 1
    assert p.n_nodes == res.n_boxes                # every evaluated box is a node of the tree
    assert p.min_margin == res.min_margin and 0.0 < p.min_margin <= true_min
    # the leaves are exactly the proved boxes, and they tile the box (exact volume)
    leaves = _boxes(p)
    proved = {(tuple(b[0]), tuple(b[1])) for b in res.proved_boxes}
    assert set(leaves) == proved and len(leaves) == len(proved)
    assert _volume(leaves) == _volume([(box.lower, box.upper)])
    rep = replay_proof(f, p, box, rel, 0.0)
    assert isinstance(rep, ReplayResult)
    assert rep.holds is True and rep.method == "proved" and rep.witness is None
    assert rep.n_leaves == p.n_leaves and rep.min_margin == res.min_margin
    assert f"replayed {p.n_leaves} leaves" in rep.reason and "\n" not in rep.reason
    assert repr(rep).count("\n") == 0 and repr(res).count("\n") == 0
    json.dumps(rep.to_dict())


def test_only_proved_results_carry_a_proof():
    assert prove(ca.Function("f", [X], [X ** 2 - 0.01]), Box.from_ranges({"x": (-1, 2)}),
                 ">", 0.0).proof is None                                       # refuted
    assert prove(ca.Function("f", [X], [X ** 2]), Box.from_ranges({"x": (-1, 2)}), ">", 0.0,
                 max_boxes=50).proof is None                                   # undecided
    one = prove(ca.Function("f", [X], [X ** 2 + 1]), Box.from_ranges({"x": (-1, 2)}), ">", 0.0)
    assert one.proof.n_nodes == 1 and one.proof.n_leaves == 1 and one.proof.n_splits == 0
    assert replay_proof(ca.Function("f", [X], [X ** 2 + 1]), one.proof).holds


def test_upper_bound_relation_and_unsplit_axes_replay():
    # x(1 − x) + y ≤ 1.25 + 0.05 on [0, 1]² (max 1.25 at x = ½, y = 1), only x split;
    # sin(x) < 1 on [0, 1.5]
    f = ca.Function("f", [X, Y], [X * (1 - X) + Y])
    box = Box.from_ranges({"x": (0.0, 1.0), "y": (0.0, 1.0)})
    res = prove(f, box, "<=", 1.3, split_axes=["x"])
    assert res.verdict == "proved" and res.proof.n_splits > 0
    assert set(res.proof.axes.tolist()) == {0}
    assert replay_proof(f, res.proof, box, "<=", 1.3).holds
    g = ca.Function("g", [X], [ca.sin(X)])
    res = prove(g, Box.from_ranges({"x": (0.0, 1.5)}), "<", 1.0)
    assert res.verdict == "proved"
    assert replay_proof(g, res.proof, relation="<", bound=1.0).holds


# -- the JSON form ---------------------------------------------------------------------------
def _cover(tree, axes: bytes = b"") -> str:
    """A ``cover`` entry: the zlib of the packed preorder bits and the axis bytes."""
    raw = np.packbits(np.asarray(tree, dtype=np.uint8)).tobytes() + bytes(axes)
    return base64.b64encode(zlib.compress(raw)).decode()


def _parts(d: dict) -> tuple:
    """(preorder bits, axis bytes) of a stored proof, decoded independently of the toolbox."""
    raw = zlib.decompress(base64.b64decode(d["cover"]))
    n_tree = (d["n_nodes"] + 7) // 8
    return np.unpackbits(np.frombuffer(raw[:n_tree], dtype=np.uint8))[:d["n_nodes"]], raw[n_tree:]


@pytest.mark.parametrize("which", ["2d", "3d"])
def test_json_round_trip_replays_identically(which, proof2, proof3):
    res, f = {"2d": (proof2, F2), "3d": (proof3, F3)}[which]
    d = res.proof.to_dict()
    assert d["format"] == PROOF_FORMAT == "bisection-preorder-v2" and d["n_nodes"] == res.proof.n_nodes
    back = CoverProof.from_dict(json.loads(json.dumps(d)))
    assert back.to_dict() == d
    for key in ("tree", "axes", "lower", "upper"):
        np.testing.assert_array_equal(getattr(back, key), getattr(res.proof, key))
    assert back.names == res.proof.names and back.bound == res.proof.bound
    assert back.leaf_bounds is None and back.min_margin is None          # not stored: the replay recomputes them
    a, b = replay_proof(f, res.proof), replay_proof(f, back)
    assert a.holds and b.holds and (a.n_leaves, a.min_margin) == (b.n_leaves, b.min_margin)
    assert a.min_margin == res.min_margin
    # the result's dict carries it
    rd = res.to_dict()
    assert rd["proof"] == d and rd["method"] == "proved"
    json.dumps(rd)


def test_stored_floats_are_exact_hex_and_the_cover_is_the_tree():
    box = Box.from_ranges({"x": (0.1, 1 / 3)})
    f = ca.Function("f", [X], [X + 1])
    p = prove(f, box, ">", math.pi / 10).proof
    d = p.to_dict()
    assert float.fromhex(d["lower"][0]) == 0.1 and float.fromhex(d["upper"][0]) == 1 / 3
    assert float.fromhex(d["bound"]) == math.pi / 10
    bits, axes = _parts(d)
    np.testing.assert_array_equal(bits, p.tree)
    np.testing.assert_array_equal(np.frombuffer(axes, dtype=np.uint8), p.axes)
    assert set(d) == {"format", "names", "lower", "upper", "relation", "bound", "n_nodes", "cover"}


def test_the_stored_form_is_compact(proof3):
    """Issue 21 item 6: about a quarter of a byte per node (the tree bits and one axis byte per split, compressed),
    where the v1 form spent 11 bytes per leaf on base64 float64 margins."""
    d = proof3.proof.to_dict()
    assert proof3.proof.n_nodes > 50 and len(d["cover"]) <= 0.75 * proof3.proof.n_nodes + 40


# -- tampering ---------------------------------------------------------------------------------
def test_removed_leaf_is_detected(proof2):
    d = proof2.proof.to_dict()
    bits, axes = _parts(d)
    i = int(np.flatnonzero(bits[1:])[0]) + 1                 # a 1 below the root, made a leaf
    bits = bits.copy()
    bits[i] = 0
    with pytest.raises(InputError, match="tree"):
        CoverProof.from_dict(d | {"cover": _cover(bits, axes)})
    # the same edit on the object itself: the replay refuses the malformed tree
    tree = proof2.proof.tree.copy()
    tree[np.flatnonzero(tree[1:])[0] + 1] = 0
    rep = replay_proof(F2, dataclasses.replace(proof2.proof, tree=tree))
    assert rep.holds is False and "malformed" in rep.reason and "tree" in rep.reason
    rep = replay_proof(F2, dataclasses.replace(proof2.proof, leaf_bounds=proof2.proof.leaf_bounds[:-1]))
    assert rep.holds is False and "leaf_bounds" in rep.reason


def test_the_search_s_leaf_bounds_are_not_trusted(proof2):
    """The leaf bounds the search found are not stored, and a proof object's own bounds change nothing: every leaf
    is evaluated afresh (soundness rests on the replay alone)."""
    p = proof2.proof
    raised = dataclasses.replace(p, leaf_bounds=p.leaf_bounds + 1.0)
    a, b = replay_proof(F2, p), replay_proof(F2, raised)
    assert a.holds and b.holds and a.min_margin == b.min_margin == proof2.min_margin
    assert "leaf_bounds" not in p.to_dict() and raised.to_dict() == p.to_dict()


def test_moved_split_is_detected(proof2):
    p = proof2.proof
    axes = p.axes.copy()
    axes[0] = 1 - axes[0]                       # bisect the root along the other axis
    rep = replay_proof(F2, dataclasses.replace(p, axes=axes))
    assert rep.holds is False and "leaf" in rep.reason and rep.witness is not None
    d = p.to_dict()
    bits, raw = _parts(d)
    raw = bytearray(raw)
    raw[0] ^= 1
    back = CoverProof.from_dict(d | {"cover": _cover(bits, raw)})
    rep = replay_proof(F2, back)
    assert rep.holds is False and "leaf" in rep.reason


def test_widened_box_and_other_statements_are_refused(proof2):
    p = proof2.proof
    wide = Box.from_ranges({"x": (-1.0, 1.0), "y": (-2.0, 3.5)})
    rep = replay_proof(F2, p, box=wide)
    assert rep.holds is False and "not the box asked" in rep.reason
    # the file's root box widened: the caller's statement (verify always gives it) no longer matches it
    tampered = dataclasses.replace(p, upper=wide.upper)
    rep = replay_proof(F2, tampered, box=BOX2)
    assert rep.holds is False and "not the box asked" in rep.reason
    renamed = Box(("x", "w"), BOX2.lower, BOX2.upper)
    assert replay_proof(F2, p, box=renamed).holds is False
    rep = replay_proof(F2, p, bound=0.05)
    assert rep.holds is False and "bound" in rep.reason
    rep = replay_proof(F2, p, relation=">")
    assert rep.holds is False and "relation" in rep.reason
    assert replay_proof(F2, p, BOX2, ">=", 0.0).holds
    # a proof for another Function: different arity, or the statement fails on a leaf
    assert replay_proof(F3, p).holds is False
    other = ca.Function("f", [X, Y], [X ** 2 - 2 * X * Y + Y ** 2 - 0.1])
    rep = replay_proof(other, p)
    assert rep.holds is False and "is not proved on leaf" in rep.reason


def test_split_of_a_zero_width_axis_is_refused():
    f = ca.Function("f", [X, Y], [X + Y + 1])
    p = CoverProof(names=("x", "y"), lower=[0.0, 1.0], upper=[1.0, 1.0], relation=">", bound=0.0,
                   tree=[1, 0, 0], axes=[1])
    rep = replay_proof(f, p)
    assert rep.holds is False and "zero width" in rep.reason
    good = dataclasses.replace(p, axes=[0])
    assert replay_proof(f, good).holds


def test_truncated_or_oversized_covers_are_input_errors(proof3):
    d = proof3.proof.to_dict()
    with pytest.raises(InputError, match="cover"):
        CoverProof.from_dict(d | {"cover": d["cover"][:-3]})          # broken padding
    with pytest.raises(InputError, match="cover"):
        CoverProof.from_dict(d | {"cover": d["cover"][:len(d["cover"]) // 2 // 4 * 4]})   # valid base64, cut zlib
    bits, axes = _parts(d)
    with pytest.raises(InputError, match="cover"):                      # one byte more than n_nodes imply
        CoverProof.from_dict(d | {"cover": _cover(bits, axes + b"\x00")})
    bomb = base64.b64encode(zlib.compress(bytes(50_000_000))).decode()  # 50 MB of zeros in ~50 kB
    with pytest.raises(InputError, match="cover"):
        CoverProof.from_dict(d | {"cover": bomb})


def _with(**changes):
    def edit(d):
        return d | changes
    return edit


def _without(key):
    def edit(d):
        return {k: v for k, v in d.items() if k != key}
    return edit


@pytest.mark.parametrize("edit, field", [
    (_with(format="bisection-preorder-v1"), "format"),
    (_without("cover"), "cover"),
    (_with(extra=1), "extra"),
    (_with(leaf_bounds="AAAA"), "leaf_bounds"),               # the v1 field is unknown here
    (_with(names="x"), "names"),
    (_with(names=["x", "x"]), "names"),
    (_with(lower=["-0x1p+0"]), "lower"),
    (_with(lower=[-1.0, -2.0]), "lower"),
    (_with(upper=["0x1p+0", "zz"]), "upper"),
    (_with(upper=["0x1p+0", "inf"]), "upper"),
    (_with(lower=["0x1p+1", "-0x1p+1"]), "lower"),            # lower > upper
    (_with(relation="=="), "relation"),
    (_with(bound=0.0), "bound"),
    (_with(bound="nan"), "bound"),
    (_with(n_nodes="7"), "n_nodes"),
    (_with(n_nodes=True), "n_nodes"),
    (_with(n_nodes=0), "n_nodes"),
    (_with(n_nodes=2), "n_nodes"),                            # a full binary tree has an odd number of nodes
    (_with(n_nodes=1 << 30), "n_nodes"),                      # above MAX_PROOF_NODES, refused before inflating
    (_with(cover=123), "cover"),
    (_with(cover="not base64!"), "cover"),
    (_with(cover=base64.b64encode(b"not zlib").decode()), "cover"),
    (_with(cover=_cover([1, 0, 0], bytes([5])), n_nodes=3), "axes"),   # axis 5 of a 2-d box
    (_with(cover=_cover([1, 0, 0, 1], bytes([0])), n_nodes=3), "cover"),   # padding bit set
    (_with(cover=_cover([0, 0, 0], bytes([0])), n_nodes=3), "tree"),       # 0 0 0: complete after node 0
    (_with(cover=_cover([1, 1, 0], bytes([0])), n_nodes=3), "tree"),       # 1 1 0: incomplete
])
def test_malformed_dict_is_an_input_error_naming_the_field(proof2, edit, field):
    d = copy.deepcopy(proof2.proof.to_dict())
    with pytest.raises(InputError) as err:
        CoverProof.from_dict(edit(d))
    assert err.value.parameter == field


def test_non_dict_and_bad_arguments_are_input_errors(proof2):
    with pytest.raises(InputError, match="proof"):
        CoverProof.from_dict([1, 2])
    with pytest.raises(InputError, match="proof"):
        replay_proof(F2, proof2.proof.to_dict())
    with pytest.raises(InputError, match="box"):
        replay_proof(F2, proof2.proof, box={"x": (-1, 1)})
    with pytest.raises(InputError, match="relation"):
        replay_proof(F2, proof2.proof, relation="!=")
    with pytest.raises(InputError, match="scalar"):
        replay_proof(ca.Function("h", [X, Y], [ca.vertcat(X, Y)]), proof2.proof)
    with pytest.raises(InputError, match="tree"):
        dataclasses.replace(proof2.proof, tree=[0, 2, 0])


# -- replay does no search -------------------------------------------------------------------
def test_replay_evaluates_each_leaf_once_in_batches(proof3, monkeypatch):
    calls = []
    original = IntervalProgram.evaluate

    def counting(self, lower, upper):
        calls.append(len(lower))
        return original(self, lower, upper)

    monkeypatch.setattr(IntervalProgram, "evaluate", counting)
    p = proof3.proof
    rep = replay_proof(F3, p, batch_size=100)
    assert rep.holds
    assert len(calls) == math.ceil(p.n_leaves / 100) and sum(calls) == p.n_leaves
    calls.clear()
    assert replay_proof(F3, p).holds and calls == [p.n_leaves]


# -- the proofs made inside the project's design ---------------------------------------------
def test_sector_and_isps_proofs_of_the_design_replay(repaired_design):
    spec, d = repaired_design.spec, repaired_design.internal     # design_internal(paper_repaired)
    plant = spec.plant
    assert plant.n_eta == 1
    # the sector bound (2), rebuilt as internal.fit_sector builds it for one η
    z1, eta = plant.z[0], plant.eta
    c0, c1, c2 = d.sector.c
    margin = c0 + c1 * ca.fabs(z1) + c2 * ca.fabs(eta[0]) - ca.fabs(plant.delta_eta[0])
    f = ca.Function("sector_margin", [z1, eta], [margin], ["z1", "eta"], ["margin"])
    sector = CoverProof.from_dict(json.loads(json.dumps(d.sector.proof["proof"])))
    box = spec.sets.z.select(["z1"]).product(spec.sets.eta)
    rep = replay_proof(f, sector, box, ">", 0.0)
    assert rep.holds and rep.n_leaves == d.sector.proof["n_proved_boxes"]
    # the ISPS inequality of Theorem 1 with the certified (a, b, d)
    cert = d.isps
    eta, e, _, dL1 = closed_loop_expressions(plant, d.k, d.P1, d.kappa)
    g = ca.Function("isps_margin", [eta, e],
                    [-cert.a * ca.sumsqr(eta) + cert.b * e ** 2 + cert.d - dL1])
    isps = CoverProof.from_dict(json.loads(json.dumps(cert.proof["proof"])))
    box = spec.sets.eta.product(Box(("e",), [cert.e_range[0]], [cert.e_range[1]]))
    rep = replay_proof(g, isps, box, ">", 0.0)
    assert rep.holds and rep.min_margin == cert.proof["min_margin"]
    # a stronger statement (d lowered by twice the smallest margin) is not proved by this cover: refused; a weaker
    # one (d doubled) is (the same leaves prove it: a cover proves whatever its leaves prove)
    stronger = ca.Function("isps_margin", [eta, e], [-cert.a * ca.sumsqr(eta) + cert.b * e ** 2 + cert.d
                                                      - 2 * cert.proof["min_margin"] - dL1])
    assert replay_proof(stronger, isps, box, ">", 0.0).holds is False
    weaker = ca.Function("isps_margin", [eta, e], [-cert.a * ca.sumsqr(eta) + cert.b * e ** 2 + 2 * cert.d - dL1])
    assert replay_proof(weaker, isps, box, ">", 0.0).holds
