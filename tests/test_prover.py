"""Branch-and-bound prover: known answers, witnesses checked in exact arithmetic,
budgets, partitions of the box and input validation."""

from __future__ import annotations

import dataclasses
import json
import math
from fractions import Fraction

import casadi as ca
import numpy as np
import pytest
from helpers import EXPRESSIONS
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from nmpnn_design.core.errors import InputError
from nmpnn_design.core.sets import Box
from nmpnn_design.model.expressions import parse_expression
from nmpnn_design.proofs.cover import replay_proof
from nmpnn_design.proofs.interval import point_enclosure
from nmpnn_design.proofs.prover import prove

X, Y = ca.SX.sym("x"), ca.SX.sym("y")


def fx(expr):
    return ca.Function("f", [X], [expr])


def fxy(expr):
    return ca.Function("f", [X, Y], [expr])


BOX_X = Box.from_ranges({"x": (-1.0, 2.0)})
BOX_XY = Box.from_ranges({"x": (-1.0, 1.0), "y": (-2.0, 3.0)})


def _volume(boxes: np.ndarray) -> float:
    return float(np.prod(boxes[:, 1, :] - boxes[:, 0, :], axis=1).sum()) if len(boxes) else 0.0


def _partition_volume(res) -> float:
    return _volume(res.proved_boxes) + _volume(res.refuted_boxes) + _volume(res.undecided_boxes)


def test_proves_x_squared_plus_one_positive():
    res = prove(fx(X ** 2 + 1), BOX_X, ">", 0.0)
    assert res.verdict == "proved" and res.holds is True and res.is_proved
    assert res.witness is None and res.n_boxes >= 1 and res.n_proved_boxes >= 1
    # rigorous lower bound of the margin: the true minimum of x^2 + 1 is 1
    assert res.min_margin <= 1.0 and res.min_margin > 1.0 - 1e-12
    assert len(res.undecided_boxes) == 0
    assert _partition_volume(res) == pytest.approx(3.0)


def test_refutes_x_squared_minus_a_hundredth_with_a_valid_witness():
    res = prove(fx(X ** 2 - 0.01), BOX_X, ">", 0.0)
    assert res.verdict == "refuted" and res.holds is False
    x = res.witness["x"]
    assert -1.0 <= x <= 2.0
    # independent exact check: x^2 - 1/100 <= 0 in rational arithmetic
    assert Fraction(x) ** 2 - Fraction(1, 100) <= 0
    assert res.witness_value == pytest.approx(x * x - 0.01, abs=1e-15)
    assert res.witness_value <= 0.0


def test_x_squared_positive_on_a_box_containing_zero_is_not_proved_at_a_coarse_budget():
    # [-1, 2]: bisection midpoints -1 + 3k/2^j never hit 0 exactly
    res = prove(fx(X ** 2), BOX_X, ">", 0.0, max_boxes=50)
    assert res.verdict == "undecided" and res.holds is None
    assert res.n_boxes <= 50
    und = res.undecided_boxes
    assert len(und) >= 1
    assert np.any((und[:, 0, 0] <= 0.0) & (und[:, 1, 0] >= 0.0))   # 0 is left undecided
    assert "budget" in res.reason
    assert _partition_volume(res) == pytest.approx(3.0)


def test_x_squared_positive_stays_unproved_down_to_min_width():
    res = prove(fx(X ** 2), BOX_X, ">", 0.0, min_width=1e-6, max_boxes=100_000)
    assert res.verdict == "undecided"
    und = res.undecided_boxes
    assert np.all(und[:, 1, 0] - und[:, 0, 0] <= 3e-6 + 1e-15)
    assert np.all((und[:, 0, 0] <= 1e-5) & (und[:, 1, 0] >= -1e-5))   # only around 0
    assert "minimum width" in res.reason


def test_x_squared_positive_on_symmetric_box_is_refuted_at_exactly_zero():
    # the centre 0 is probed; x^2 = 0 exactly, confirmed by exact arb arithmetic
    res = prove(fx(X ** 2), Box.from_ranges({"x": (-1.0, 1.0)}), ">", 0.0)
    assert res.verdict == "refuted" and res.witness == {"x": 0.0} and res.witness_value == 0.0


def test_non_strict_relations_and_upper_bounds():
    assert prove(fx(X ** 2), BOX_X, ">=", 0.0).verdict == "proved"
    assert prove(fx(X ** 2), BOX_X, "<=", 4.5).verdict == "proved"
    res = prove(fx(X ** 2), BOX_X, "<", 4.0)            # fails at the corner x = 2
    assert res.verdict == "refuted" and res.witness["x"] == 2.0
    res = prove(fx(ca.sin(X)), BOX_X, "<", 1.5)
    assert res.verdict == "proved" and res.min_margin <= 0.5 and res.min_margin > 0.0


def test_rounding_near_the_bound_is_not_a_refutation():
    """sin(x) < 1 on [0, 3] is true (π/2 is not a float), although sin(fl(π/2)) == 1.0 in
    floating point; a plain-float prover would refute it wrongly."""
    x = math.pi / 2
    assert math.sin(x) == 1.0
    box = Box.from_ranges({"x": (x, x)})
    assert prove(fx(ca.sin(X)), box, "<", 1.0).verdict != "refuted"
    res = prove(fx(ca.sin(X)), Box.from_ranges({"x": (0.0, 3.0)}), "<", 1.0, max_seconds=1.0)
    assert res.verdict != "refuted"


def test_two_dimensional_proof_and_refutation():
    # x^2 + y^2 - x*y >= 0 everywhere (= (x - y/2)^2 + 3y^2/4)
    res = prove(fxy(X ** 2 + Y ** 2 - X * Y + 0.1), BOX_XY, ">", 0.0)
    assert res.verdict == "proved" and res.min_margin <= 0.1
    assert _partition_volume(res) == pytest.approx(10.0)
    # x*y > -1.5 fails where x*y <= -1.5, e.g. at (1, -2) (x*y = -2)
    res = prove(fxy(X * Y), BOX_XY, ">", -1.5)
    assert res.verdict == "refuted"
    w = res.witness
    assert Fraction(w["x"]) * Fraction(w["y"]) <= Fraction(-3, 2)


def test_exhaustive_maps_refuted_regions():
    # x > 0.25 on [-1, 2]: refuted for x <= 0.25 (everywhere on such boxes), proved above
    res = prove(fx(X), BOX_X, ">", 0.25, exhaustive=True, min_width=1e-3)
    assert res.verdict == "refuted"
    assert np.all(res.refuted_boxes[:, 1, 0] <= 0.25)
    assert np.all(res.proved_boxes[:, 0, 0] >= 0.25)
    assert _volume(res.proved_boxes) == pytest.approx(1.75, abs=3e-3)
    assert _volume(res.refuted_boxes) == pytest.approx(1.25, abs=3e-3)
    assert _partition_volume(res) == pytest.approx(3.0)


def test_split_axes_keep_other_axes_whole():
    res = prove(fxy(X + 0 * Y + 2), BOX_XY, ">", 0.0, split_axes=["x"])
    assert res.verdict == "proved"
    res = prove(fxy(X - 0.5 + 0.01 * Y), BOX_XY, ">", 0.0, split_axes=["x"], exhaustive=True,
                min_width=1 / 64)
    for boxes in (res.proved_boxes, res.refuted_boxes, res.undecided_boxes):
        if len(boxes):
            np.testing.assert_array_equal(boxes[:, 0, 1], -2.0)
            np.testing.assert_array_equal(boxes[:, 1, 1], 3.0)


def test_budgets_never_hang():
    f = fxy(ca.sin(10 * X) * ca.cos(10 * Y) + 1)   # minimum exactly 0: never strictly proved
    res = prove(f, BOX_XY, ">", 0.0, max_seconds=0.2, max_boxes=10**9, min_width=0.0)
    assert res.verdict in ("undecided", "refuted")
    assert res.elapsed_seconds < 3.0
    res = prove(f, BOX_XY, ">", 0.0, max_boxes=300)
    assert res.n_boxes <= 300


def test_domain_violation_is_never_proved():
    res = prove(fx(ca.log(X)), Box.from_ranges({"x": (0.0, 1.0)}), ">", -1e3, max_boxes=2000)
    assert res.verdict == "undecided"
    assert "undefined" in res.reason
    res = prove(fx(1 / X), Box.from_ranges({"x": (-1.0, 1.0)}), ">", -1e300, max_boxes=500)
    assert res.verdict != "proved"


def test_result_to_dict_is_json():
    res = prove(fx(X ** 2 - 0.01), BOX_X, ">", 0.0)
    d = res.to_dict()
    json.dumps(d)
    assert d["verdict"] == "refuted" and d["witness"]["x"] == res.witness["x"]
    assert "proved_boxes" not in d and d["n_undecided_boxes"] == len(res.undecided_boxes)
    assert d["proof"] is None and d["method"] == "proved"
    res = prove(fx(X ** 2 + 1), BOX_X, ">", 0.0)
    d = json.loads(json.dumps(res.to_dict()))
    assert d["proof"]["format"] == "bisection-preorder-v2" and d["proof"]["n_nodes"] == 1


def test_result_is_frozen_keyword_only_with_a_one_line_repr():
    res = prove(fxy(X ** 2 + Y ** 2 - X * Y + 0.1), BOX_XY, ">", 0.0)
    text = repr(res)
    assert "\n" not in text and len(text) < 300
    assert text.startswith("ProofResult(proved: f > 0 on x×y")
    assert f"{res.n_boxes} boxes" in text and f"{res.proof.n_leaves} leaves" in text
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.verdict = "refuted"
    fields = {f.name: getattr(res, f.name) for f in dataclasses.fields(res)}
    with pytest.raises(TypeError):
        type(res)(*fields.values())
    assert type(res)(**fields).proof is res.proof


def test_input_validation():
    f = fx(X)
    with pytest.raises(InputError, match="relation"):
        prove(f, BOX_X, "!=", 0.0)
    with pytest.raises(InputError, match="finite"):
        prove(f, BOX_X, ">", float("nan"))
    with pytest.raises(InputError, match="axes"):
        prove(f, BOX_XY, ">", 0.0)
    with pytest.raises(InputError, match="scalar"):
        prove(ca.Function("g", [X], [ca.vertcat(X, X)]), BOX_X)
    with pytest.raises(InputError, match="max_boxes"):
        prove(f, BOX_X, max_boxes=0)
    with pytest.raises(InputError, match="Box"):
        prove(f, {"x": (0, 1)})


# ---------------------------------------------------------------------------
# soundness on random parser expressions
# ---------------------------------------------------------------------------
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=EXPRESSIONS, lo=st.floats(-3.0, 2.0), width=st.floats(0.1, 3.0),
       q=st.sampled_from([0.0, 0.01, 0.5, 0.99, 1.0]), shift=st.floats(-0.2, 0.2),
       relation=st.sampled_from([">", ">=", "<", "<="]))
@example(text="cosh((x + cosh(8)))", lo=0.0, width=1.0, q=0.0, shift=0.0, relation=">")
def test_verdicts_on_random_expressions_are_sound(text, lo, width, q, shift, relation):
    z = ca.SX.sym("z")
    e = parse_expression(text, {"x": X, "y": Y, "z": z}, "expr")
    f = ca.Function("f", [X, Y, z], [e])
    box = Box.from_ranges({"x": (lo, lo + width), "y": (0.5, 1.5), "z": (-1.0, 1.0)})
    pts = box.sample(2000, 0)
    vals = np.array(f.map(len(pts))(*pts.T)).ravel()
    finite = vals[np.isfinite(vals)]
    spread = float(np.ptp(finite)) + 1.0 if len(finite) else 1.0
    bound = (float(np.quantile(finite, q)) if len(finite) else 0.0) + shift * spread
    res = prove(f, box, relation, bound, max_seconds=0.5, max_boxes=20_000)
    assert (res.proof is not None) == (res.verdict == "proved")
    if res.verdict == "proved":
        # a domain violation (NaN) is never proved; ±inf from float overflow is not one:
        # cosh(x + cosh(8)) > 0 is true on the box although every sample overflows to +inf
        assert not np.any(np.isnan(vals))
        ok = {">": vals > bound, ">=": vals >= bound, "<": vals < bound, "<=": vals <= bound}
        assert np.all(ok[relation])
        # the stored proof replays without search
        assert replay_proof(f, res.proof, box, relation, bound).holds
    elif res.verdict == "refuted":
        w = np.array([res.witness[n] for n in box.names])
        assert box.contains(w[None, :])[0]
        ball = point_enclosure(f, w)[0]
        violated = {">": ball <= bound, ">=": ball < bound, "<": ball >= bound,
                    "<=": ball > bound}[relation]
        assert violated
