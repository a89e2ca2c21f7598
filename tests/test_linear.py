"""Tests of nmpnn_design.error_dynamics.linear: exact polynomials, Hurwitz test, error dynamics of Section 4.2.

References are independent: hand derivations, closed forms, numpy roots, python-control
transfer-function algebra, scipy step responses.
"""

from __future__ import annotations

import json
import math
from fractions import Fraction

import control
import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from nmpnn_design.core.errors import InputError
from nmpnn_design.error_dynamics.linear import check_filter, error_dynamics, error_dynamics_from_spec
from nmpnn_design.error_dynamics.polynomials import (
    as_poly,
    evaluate,
    exact_number,
    halfline_roots,
    hurwitz_test,
    magnitude_squared,
    ratio_minimum,
    real_part_numerator,
    to_fmpq,
)
from nmpnn_design.error_dynamics.transfer import as_rational

PAPER = dict(r=2, L=([18, 16, 12], [1, 7, 0]), G_ad=([50, 300, 300], [1, 30, 200]), T=[0.5, 1])


# ---------------------------------------------------------------- exact coefficients

def test_floats_are_read_as_their_decimal():
    assert exact_number(0.1, "c") == Fraction(1, 10)
    assert exact_number(np.float64(2.5), "c") == Fraction(5, 2)
    assert exact_number(3, "c") == 3
    assert exact_number("1/3", "c") == Fraction(1, 3)


@pytest.mark.parametrize("bad", [math.nan, math.inf, True, "abc", None])
def test_bad_coefficients_raise_input_error(bad):
    with pytest.raises(InputError) as err:
        as_poly([1.0, bad], "den")
    assert err.value.parameter == "den"


def test_leading_zeros_dropped_and_zero_polynomial_rejected():
    assert as_poly([0, 0, 1, 2], "p") == (1, 2)
    with pytest.raises(InputError):
        as_poly([0, 0], "p")
    with pytest.raises(InputError):
        as_poly([], "p")


def test_improper_transfer_function_is_input_error():
    with pytest.raises(InputError, match="improper"):
        as_rational([1, 0, 1], [1, 1])


def test_transfer_function_input_is_accepted():
    tf = as_rational(control.tf([1, 2], [1, 4, 3]))
    assert tf.num == (1, 2) and tf.den == (1, 4, 3)
    with pytest.raises(InputError):
        as_rational(control.tf([1], [1, 1], dt=0.1))


# ---------------------------------------------------------------- Hurwitz (Routh in rationals)

@pytest.mark.parametrize("poly, hurwitz", [
    ([1, 3, 2], True),                 # (s+1)(s+2)
    ([1, 0, 1], False),                # +-j on the axis
    ([1, 1, 2, 8], False),             # Routh column 1, 1, -6, 8: two RHP roots
    ([1, 7, 18, 16, 12], True),        # the paper's s^2 D_L + N_L
    ([1, -1], False),
    ([2.0], True),
])
def test_hurwitz_known_answers(poly, hurwitz):
    res = hurwitz_test(poly)
    assert res.holds is hurwitz
    if not hurwitz:
        worst = np.max(np.roots(poly).real)
        assert res.max_real_part == pytest.approx(worst, abs=1e-9)
        assert res.witness_root.real >= -1e-12


def test_routh_column_by_hand():
    # s^3 + s^2 + 2 s + 8: rows (1, 2), (1, 8), ((1*2 - 1*8)/1 = -6), 8
    assert hurwitz_test([1, 1, 2, 8]).routh_column == (1, 1, -6, 8)
    assert hurwitz_test([1, 1, 2, 8]).rhp_roots == 2


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3, 3, allow_nan=False, width=32), min_size=1, max_size=7))
def test_hurwitz_agrees_with_numpy_roots(real_parts):
    # build a polynomial from chosen roots; skip near-axis cases (float roots undecidable)
    rts = [complex(r, 0) for r in real_parts]
    if min(abs(r.real) for r in rts) < 1e-3:
        return
    poly = np.poly(rts).real
    expected = all(r.real < 0 for r in rts)
    assert hurwitz_test(list(poly)).holds is expected


# ---------------------------------------------------------------- x = w^2 forms

def test_real_part_numerator_matches_numeric_evaluation():
    rng = np.random.default_rng(0)
    for _ in range(20):
        num, den = rng.normal(size=4), np.concatenate([[1.0], rng.normal(size=4)])
        p = real_part_numerator(as_poly(num, "n"), as_poly(den, "d"))
        q = magnitude_squared(as_poly(den, "d"))
        for w in (0.0, 0.3, 1.7, 5.0):
            s = 1j * w
            ref = (np.polyval(num, s) * np.conj(np.polyval(den, s))).real
            assert evaluate(p, w * w) == pytest.approx(ref, rel=1e-9, abs=1e-9)
            assert evaluate(q, w * w) == pytest.approx(abs(np.polyval(den, s)) ** 2, rel=1e-9)


def test_halfline_roots_with_multiplicities():
    # x^2 (x - 4)^2 (x + 3)(x - 1): roots in [0, inf): 0 (x2, exact), 1, 4 (x2)
    p = to_fmpq(as_poly(np.poly([0, 0, 4, 4, -3, 1]).round().astype(int).tolist(), "p"))
    rts = halfline_roots(p)
    assert [(round(r.x, 12), r.multiplicity, r.exact_zero) for r in rts] == \
        [(0.0, 2, True), (1.0, 1, False), (4.0, 2, False)]


def test_ratio_minimum_notch_minimum_closed_form():
    # |G(jw)|^2 for G = (s^2 + 0.1 s + 1)/(s + 1)^2 has its minimum at w = 1: |0.1j/2j| = 0.05
    a = magnitude_squared(as_poly([1, 0.1, 1], "n"))
    b = magnitude_squared(as_poly([1, 2, 1], "d"))
    ext = ratio_minimum(a, b)
    assert math.sqrt(ext.value) == pytest.approx(0.05, rel=1e-12)
    assert ext.x == pytest.approx(1.0, rel=1e-9)


# ---------------------------------------------------------------- T^{-1} conditions

def test_filter_paper_T():
    f = check_filter([0.5, 1])
    assert f.hinf_norm == pytest.approx(1.0) and f.hinf_holds
    assert f.no_overshoot == "holds" and f.holds


def test_filter_hinf_fails_when_dc_gain_exceeds_one():
    f = check_filter([0.5, 0.8])           # ||1/(0.5 s + 0.8)||_inf = 1/0.8
    assert not f.hinf_holds
    assert f.hinf_norm == pytest.approx(1.25)


def test_filter_second_order_overshoot_closed_form_and_scipy():
    f = check_filter([1, 0.2, 1])          # zeta = 0.1
    zeta = 0.1
    assert f.no_overshoot == "fails"
    assert f.overshoot == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2)))
    t = np.linspace(0, 30, 30001)
    _, y = scipy.signal.step(scipy.signal.lti([1], [1, 0.2, 1]), T=t)
    assert y.max() - 1 == pytest.approx(f.overshoot, rel=1e-4)
    assert not f.hinf_holds                 # resonance peak 1/(2 zeta sqrt(1-zeta^2)) > 1
    assert f.hinf_norm == pytest.approx(1 / (2 * zeta * math.sqrt(1 - zeta ** 2)), rel=1e-9)


def test_filter_real_roots_monotone():
    f = check_filter([0.5, 1.5, 1])        # (s + 1)(s + 2)/2
    assert f.real_negative_roots and f.no_overshoot == "holds"
    t = np.linspace(0, 20, 4001)
    _, y = scipy.signal.step(scipy.signal.lti([1], [0.5, 1.5, 1]), T=t)
    assert np.all(np.diff(y) >= -1e-12) and y.max() <= 1 + 1e-9


def test_filter_third_order_overshoot_proved_with_ball_arithmetic():
    T = np.poly([-5, -1 + 3j, -1 - 3j]).real.tolist()    # s^3 + 7 s^2 + 20 s + 50
    f = check_filter(T)
    assert f.no_overshoot == "fails"
    t = np.linspace(0, 20, 20001)
    _, y = scipy.signal.step(scipy.signal.lti([1], T), T=t)
    assert f.overshoot == pytest.approx(y.max() * T[-1] - 1, rel=1e-2)


def test_filter_third_order_without_visible_overshoot_is_undecided():
    f = check_filter([1, 2, 3, 1])           # real root dominant, complex pair
    assert f.no_overshoot == "undecided"
    assert "not proved" in f.overshoot_reason


def test_filter_unstable_T_fails():
    f = check_filter([1, -1])
    assert not f.hurwitz and f.no_overshoot == "fails" and not f.hinf_holds


def test_filter_T0_zero_is_input_error():
    with pytest.raises(InputError):
        check_filter([1, 0])


# ---------------------------------------------------------------- error dynamics (27)-(32)

def test_paper_error_dynamics_against_python_control():
    ed = error_dynamics(**PAPER)
    s = control.tf("s")
    NL, DL = control.tf([18, 16, 12], [1]), control.tf([1, 7, 0], [1])
    Nad, Dad = control.tf([50, 300, 300], [1]), control.tf([1, 30, 200], [1])
    G_ref = (DL * Nad) / (Dad * (s ** 2 * DL + NL))
    num_ref = np.trim_zeros(np.ravel(G_ref.num[0][0]), "f")
    den_ref = np.ravel(G_ref.den[0][0])
    scale = den_ref[0]
    np.testing.assert_allclose([float(c) for c in ed.G.num], num_ref / scale, rtol=1e-12)
    np.testing.assert_allclose([float(c) for c in ed.G.den], den_ref / scale, rtol=1e-12)
    assert ed.rho == 2 and ed.rho_formula == 2
    assert ed.degree_rule_holds and ed.p == 6 and ed.order == 6
    assert ed.gbar_relative_degree == 1
    assert ed.closed_loop.holds and ed.complete
    assert ed.closed_loop_poly == (1, 7, 18, 16, 12)
    assert ed.gad_dc == pytest.approx(1.5) and ed.gad_dc_nonzero
    assert ed.G_inf == pytest.approx(1.5) and ed.G_inf_omega == 0.0
    # G_inf against a dense grid (drawing-only reference): inf |G_ad| = 1.5 at w = 0
    w = np.logspace(-3, 4, 20000)
    gad = np.abs(np.polyval([50, 300, 300], 1j * w) / np.polyval([1, 30, 200], 1j * w))
    assert gad.min() >= 1.5 - 1e-9
    assert ed.filter.holds
    assert any("D_L(0) = 0" in n for n in ed.notes)
    # realization (32): c^T (sI - A)^{-1} b is Gbar
    R = ed.realization
    tf = control.ss2tf(control.ss(R.A, R.b[:, None], R.c[None, :], 0))
    w = np.array([0.1, 1.0, 10.0])
    np.testing.assert_allclose(tf(1j * w), ed.Gbar(1j * w), rtol=1e-9)
    json.dumps(ed.to_dict())


def test_error_dynamics_from_spec_matches_direct(paper_spec):
    ed = error_dynamics_from_spec(paper_spec)
    ref = error_dynamics(**PAPER)
    assert ed.Gbar == ref.Gbar and ed.checks() == ref.checks()


def test_error_dynamics_unstable_incomplete_closed_loop():
    ed = error_dynamics(2, ([1], [1]), ([1], [1]), [1])   # s^2 + 1: incomplete, on the axis
    assert not ed.complete and not ed.closed_loop.holds
    assert abs(ed.closed_loop.witness_root.imag) == pytest.approx(1.0)
    assert ed.closed_loop.witness_root.real == pytest.approx(0.0, abs=1e-12)


def test_error_dynamics_degree_checks_reported():
    ed = error_dynamics(1, ([1], [1, 1]), ([1, 0, 1], [1, 2, 1]), [1])
    assert not ed.deg_nad_le_deg_dl and not ed.deg_dad_eq_deg_dl
    assert not ed.degree_rule_holds          # 2 + 0 != 1 + 1 - 1
    ed = error_dynamics(1, ([1], [1, 1]), ([0.5], [1, 2]), [1])
    assert ed.gad_dc_nonzero                  # G_ad(0) = 0.25 != 0
    assert ed.gad_dc == pytest.approx(0.25)


@pytest.mark.parametrize("kwargs, parameter", [
    (dict(PAPER, r=0), "r"),
    (dict(PAPER, r=1.5), "r"),
    (dict(PAPER, L=([1, 0, 0, 1], [1, 7, 0])), "L"),
    (dict(PAPER, G_ad=([1, 1, 1, 1], [1, 30, 200])), "G_ad"),
    (dict(PAPER, T=[0, 0]), "T"),
])
def test_error_dynamics_bad_input(kwargs, parameter):
    with pytest.raises(InputError) as err:
        error_dynamics(**kwargs)
    assert err.value.parameter == parameter


def test_filter_negative_dc_gain_fails():
    f = check_filter([-0.5, -1])             # T^{-1} = -1/(0.5 s + 1): step response negative
    assert f.hurwitz and f.no_overshoot == "fails" and "T(0)" in f.overshoot_reason


def test_error_dynamics_accepts_python_control_transfer_functions():
    ed = error_dynamics(2, control.tf([18, 16, 12], [1, 7, 0]),
                        control.tf([50, 300, 300], [1, 30, 200]), control.tf([0.5, 1], [1]))
    ref = error_dynamics(**PAPER)
    assert ed.Gbar == ref.Gbar and ed.T == ref.T
    with pytest.raises(InputError):
        error_dynamics(2, PAPER["L"], PAPER["G_ad"], control.tf([1], [0.5, 1]))
    np.testing.assert_allclose(ed.Gbar.to_control()(1j), ref.Gbar(1j), rtol=1e-12)
