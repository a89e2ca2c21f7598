"""Soundness and tightness of the interval evaluation of CasADi SX graphs.

References are independent of the code under test: CasADi's own float
evaluation at sampled points, python-flint arb balls at the box corners and at
sample points, and closed-form ranges.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from flint import arb, ctx
from helpers import EXPRESSIONS
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nmpnn_design.core.errors import InputError
from nmpnn_design.model.expressions import parse_expression
from nmpnn_design.proofs.interval import LIBM_RELATIVE_WIDENING, IntervalProgram, interval_eval, point_enclosure

X, Y, Z = ca.SX.sym("x"), ca.SX.sym("y"), ca.SX.sym("z")
SYMBOLS = {"x": X, "y": Y, "z": Z}

_widths = st.sampled_from([0.0, 1e-6, 0.01, 0.3, 1.0, 4.0, 20.0, 300.0])


@st.composite
def boxes(draw, dim=3):
    centers = [draw(st.floats(-6.0, 6.0, allow_nan=False)) for _ in range(dim)]
    widths = [draw(_widths) for _ in range(dim)]
    lo = np.array([c - w / 2 for c, w in zip(centers, widths)])
    hi = np.array([c + w / 2 for c, w in zip(centers, widths)])
    return lo, hi


def _function(text: str) -> ca.Function:
    """The parsed expression and its gradient (covers the ops CasADi's AD emits)."""
    e = parse_expression(text, SYMBOLS, "expr")
    v = ca.vertcat(X, Y, Z)
    return ca.Function("f", [X, Y, Z], [e, ca.jacobian(e, v).T])


def _corners(lo, hi):
    grids = np.meshgrid(*zip(lo, hi), indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=1)


def _arb_consistent(ball, lo: float, hi: float) -> bool:
    """The 128-bit ball (which contains the true value) is not certainly outside [lo, hi].

    (Full containment cannot be asked for: tanh(100) = 1 − 3.7e-87 is below the
    enclosure bound 1.0, but its ball 1 ± 6e-39 straddles it.)
    """
    return not bool(ball < arb(lo)) and not bool(ball > arb(hi))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=EXPRESSIONS, box=boxes(), seed=st.integers(0, 2**31 - 1))
def test_enclosure_contains_sampled_values(text, box, seed):
    f = _function(text)
    lo_b, hi_b = box
    lo, hi = interval_eval(f, lo_b[None, :], hi_b[None, :])
    assert lo.shape == hi.shape == (1, 4)
    assert np.all(lo <= hi)
    rng = np.random.default_rng(seed)
    points = np.vstack([_corners(lo_b, hi_b), lo_b + rng.random((3000, 3)) * (hi_b - lo_b)])
    value_row, grads = f.map(len(points))(points[:, 0], points[:, 1], points[:, 2])
    values, grads = np.array(value_row).ravel(), np.array(grads)
    out = np.vstack([values[None, :], grads])          # (4, n_points)
    finite = ~np.isnan(out)
    inside = (out >= lo[0][:, None]) & (out <= hi[0][:, None])
    bad = finite & ~inside
    assert not bad.any(), (text, lo_b, hi_b, lo, hi, points[np.any(bad, axis=0)][:3])


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=EXPRESSIONS, box=boxes())
def test_enclosure_contains_arb_values_at_corners_and_centre(text, box):
    """Rigorous reference: arb balls (128 bits) at the corners and the centre."""
    f = _function(text)
    lo_b, hi_b = box
    lo, hi = interval_eval(f, lo_b[None, :], hi_b[None, :])
    for p in np.vstack([_corners(lo_b, hi_b), 0.5 * (lo_b + hi_b)]):
        for j, ball in enumerate(point_enclosure(f, p)):
            if ball.is_finite():
                assert _arb_consistent(ball, lo[0, j], hi[0, j]), (text, p, j, ball, lo, hi)


@settings(max_examples=40, deadline=None)
@given(text=EXPRESSIONS, box=boxes(), seed=st.integers(0, 1000))
def test_vectorised_equals_one_by_one_and_sub_boxes_are_tighter(text, box, seed):
    f = _function(text)
    prog = IntervalProgram(f)
    lo_b, hi_b = box
    rng = np.random.default_rng(seed)
    a = lo_b + rng.random((5, 3)) * (hi_b - lo_b)
    c = lo_b + rng.random((5, 3)) * (hi_b - lo_b)
    sub_lo, sub_hi = np.minimum(a, c), np.maximum(a, c)
    lo, hi, dom = prog.evaluate(sub_lo, sub_hi)
    for i in range(5):
        lo1, hi1, _ = prog.evaluate(sub_lo[i], sub_hi[i])
        np.testing.assert_array_equal(lo1[0], lo[i])
        np.testing.assert_array_equal(hi1[0], hi[i])
    big_lo, big_hi, big_dom = prog.evaluate(lo_b, hi_b)
    assert np.all(lo >= big_lo) and np.all(hi <= big_hi)   # inclusion isotonicity
    assert np.all(dom <= big_dom)


# ---------------------------------------------------------------------------
# tight known cases (closed forms)
# ---------------------------------------------------------------------------
def _enc(expr, lo, hi, x=X):
    f = ca.Function("f", [x], [expr])
    l, h = interval_eval(f, [[lo]], [[hi]])
    return float(l[0, 0]), float(h[0, 0])


def _ulps(value: float, n: int, direction: float) -> float:
    for _ in range(n):
        value = float(np.nextafter(value, direction))
    return value


def test_square_on_minus1_2_is_exactly_0_4_up_to_rounding():
    lo, hi = _enc(X ** 2, -1.0, 2.0)
    assert lo == 0.0
    assert 4.0 <= hi <= _ulps(4.0, 1, np.inf)


@pytest.mark.parametrize("expr, lo, hi, ref", [
    (X ** 3, -2.0, 1.0, (-8.0, 1.0)),
    (X ** 4, -2.0, 1.0, (0.0, 16.0)),
    (ca.fabs(X), -3.0, 2.0, (0.0, 3.0)),
    (1 / X, 1.0, 4.0, (0.25, 1.0)),
    (X ** -2, -2.0, -0.5, (0.25, 4.0)),
    (X ** 0.5, 0.0, 4.0, (0.0, 2.0)),
    (X ** 1.5, 1.0, 4.0, (1.0, 8.0)),
    (ca.exp(X), 0.0, 1.0, (1.0, math.e)),
    (ca.exp(-X ** 2), -1.0, 2.0, (math.exp(-4.0), 1.0)),
    (ca.log(X), 1.0, math.e, (0.0, 1.0)),
    (ca.sqrt(X), 0.0, 9.0, (0.0, 3.0)),
    (ca.sin(X), 0.0, 3.0, (0.0, 1.0)),
    (ca.sin(X), -10.0, 10.0, (-1.0, 1.0)),
    (ca.sin(X), 2.0, 4.0, (math.sin(4.0), math.sin(2.0))),
    (ca.cos(X), -1.0, 1.0, (math.cos(1.0), 1.0)),
    (ca.cos(X), 3.0, 4.0, (-1.0, max(math.cos(3.0), math.cos(4.0)))),
    (ca.cos(X), 0.5, 2.5, (math.cos(2.5), math.cos(0.5))),
    (ca.tan(X), -1.0, 1.0, (math.tan(-1.0), math.tan(1.0))),
    (ca.tanh(X), -1e3, 1e3, (-1.0, 1.0)),
    (ca.atan(X), -1.0, 1.0, (-math.pi / 4, math.pi / 4)),
    (ca.sinh(X), -1.0, 2.0, (math.sinh(-1.0), math.sinh(2.0))),
    (ca.cosh(X), -1.0, 2.0, (1.0, math.cosh(2.0))),
    (ca.cosh(X), 1.0, 2.0, (math.cosh(1.0), math.cosh(2.0))),
    (ca.sign(X), -1.0, 2.0, (-1.0, 1.0)),
    (ca.SX(2.0) ** X, -1.0, 3.0, (0.5, 8.0)),
])
def test_known_ranges_are_enclosed_tightly(expr, lo, hi, ref):
    got_lo, got_hi = _enc(expr, lo, hi)
    assert got_lo <= ref[0] and got_hi >= ref[1]
    slack = 1e-13 * (1.0 + max(abs(ref[0]), abs(ref[1])))
    assert ref[0] - got_lo <= slack and got_hi - ref[1] <= slack


def test_general_pow_uses_the_corners():
    f = ca.Function("f", [X, Y], [X ** Y])
    lo, hi = interval_eval(f, [[0.5, -1.0]], [[2.0, 2.0]])
    # x^y on [0.5, 2] x [-1, 2]: min 0.25 (x = 0.5, y = 2), max 4 (x = 2, y = 2)
    assert lo[0, 0] <= 0.25 <= lo[0, 0] + 1e-13 and hi[0, 0] >= 4.0 >= hi[0, 0] - 1e-13


@pytest.mark.parametrize("expr, lo, hi", [
    (ca.log(X), 0.0, 1.0),
    (ca.log(X), -1.0, 1.0),
    (ca.sqrt(X), -1.0, 4.0),
    (1 / X, -1.0, 1.0),
    (X / (X - 1), 0.0, 2.0),
    (ca.tan(X), 1.0, 2.0),           # contains π/2
    (X ** 2.5, -1.0, 1.0),           # negative base, non-integer exponent
    (X ** -2, -1.0, 1.0),            # pole
    (X ** Y, -1.0, 1.0),
])
def test_domain_violations_give_the_infinite_enclosure_and_a_flag(expr, lo, hi):
    f = ca.Function("f", [X, Y], [expr])
    prog = IntervalProgram(f)
    l, h, dom = prog.evaluate([[lo, 1.5]], [[hi, 1.5]])
    assert dom[0, 0]
    assert l[0, 0] == -np.inf and h[0, 0] == np.inf


def test_domain_violation_propagates_through_every_rule():
    """NaN from a violated domain must survive any later operation (never silently finite)."""
    prog_ops = [lambda e: e ** 2, ca.fabs, ca.sign, ca.exp, ca.sin, ca.cos, ca.tanh, ca.atan,
                ca.cosh, ca.sinh, lambda e: 0 * e + 1, lambda e: e ** 3, lambda e: 2 * e,
                lambda e: -e, lambda e: ca.fmin(e, 1)]
    for op in prog_ops:
        f = ca.Function("f", [X], [op(ca.log(X))])
        lo, hi, dom = IntervalProgram(f).evaluate([[-1.0]], [[1.0]])
        if dom[0, 0]:
            assert lo[0, 0] == -np.inf and hi[0, 0] == np.inf
        else:  # CasADi folded the expression (e.g. 0*e) so that log is gone
            assert "log" not in str(f)


def test_point_enclosure_is_exact_where_the_value_is_exact():
    f = ca.Function("f", [X], [1 - ca.exp(-X ** 2)])
    ball = point_enclosure(f, [0.0])[0]
    assert ball.is_exact() and ball.is_zero()
    assert not point_enclosure(ca.Function("g", [X], [ca.log(X)]), [-1.0])[0].is_finite()


def test_vector_inputs_and_sparse_outputs_are_flattened_in_order():
    v = ca.SX.sym("v", 2)
    w = ca.SX.sym("w")
    out = ca.SX(2, 2)
    out[0, 0] = v[0] + w
    out[1, 1] = v[1] * w
    f = ca.Function("f", [v, w], [out, v[1]])
    lo, hi = interval_eval(f, [[1.0, 2.0, 3.0]], [[1.0, 2.0, 3.0]])
    # outputs: 2x2 column-major (4 entries, structural zeros are 0) then v[1]
    assert lo.shape == (1, 5)
    np.testing.assert_allclose(lo[0], [4.0, 0.0, 0.0, 6.0, 2.0], rtol=1e-15)
    np.testing.assert_allclose(hi[0], [4.0, 0.0, 0.0, 6.0, 2.0], rtol=1e-15)


def test_unsupported_operation_is_named():
    f = ca.Function("f", [X], [ca.erf(X)])
    with pytest.raises(InputError, match="erf"):
        IntervalProgram(f)
    with pytest.raises(InputError, match="floor"):
        IntervalProgram(ca.Function("g", [X], [ca.floor(X)]))


def test_bad_bounds_are_input_errors():
    f = ca.Function("f", [X, Y], [X + Y])
    with pytest.raises(InputError, match="shape"):
        interval_eval(f, [[0.0]], [[1.0]])
    with pytest.raises(InputError, match="finite"):
        interval_eval(f, [[0.0, np.nan]], [[1.0, 1.0]])
    with pytest.raises(InputError, match="exceeds"):
        interval_eval(f, [[2.0, 0.0]], [[1.0, 1.0]])
    with pytest.raises(InputError, match="Function"):
        interval_eval("x + y", [[0.0, 0.0]], [[1.0, 1.0]])


def test_mx_functions_are_expanded():
    x = ca.MX.sym("x")
    f = ca.Function("f", [x], [ca.sin(x) * x])
    lo, hi = interval_eval(f, [[0.0]], [[1.0]])
    assert lo[0, 0] <= 0.0 and hi[0, 0] >= math.sin(1.0)


# ---------------------------------------------------------------------------
# the rounding model's assumption, measured on this machine
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("name, fn, lo, hi", [
    ("exp", np.exp, -700.0, 700.0), ("log", np.log, 1e-300, 1e300), ("sin", np.sin, -1e6, 1e6),
    ("cos", np.cos, -1e6, 1e6), ("tan", np.tan, -1e3, 1e3), ("tanh", np.tanh, -20.0, 20.0),
    ("sinh", np.sinh, -700.0, 700.0), ("cosh", np.cosh, -700.0, 700.0),
    ("atan", np.arctan, -1e8, 1e8),
])
def test_numpy_libm_error_is_far_below_the_widening(name, fn, lo, hi):
    """The widening assumes ≤ 64 ulp error; NumPy's kernels must be within 8 ulp here."""
    rng = np.random.default_rng(1)
    if name == "log":
        xs = np.exp(rng.uniform(np.log(lo), np.log(hi), 400))
    else:
        xs = np.concatenate([rng.uniform(lo, hi, 300), rng.uniform(-2.0, 2.0, 100)])
    ys = fn(xs)
    old = ctx.prec
    ctx.prec = 200
    try:
        worst = 0.0
        for x, y in zip(xs, ys):
            ref = getattr(arb(float(x)), "atan" if name == "atan" else name)()
            err = abs(float((arb(float(y)) - ref).mid())) / float(np.spacing(abs(y)))
            worst = max(worst, err)
    finally:
        ctx.prec = old
    assert worst <= 8.0, (name, worst)
    assert LIBM_RELATIVE_WIDENING >= 64 * 2.0 ** -52
