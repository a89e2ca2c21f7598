"""Theorem 3 / eq. (56): the condition itself, the (49) constants, and both verdicts on designs."""

import json
import math

import casadi as ca
import numpy as np
import pytest
import tomllib
from helpers import example_spec

from nmpnn_design.closed_loop.smallgain import (
    check_small_gain,
    error_dynamics_bound,
    hidden_disturbance,
    small_gain_condition,
)
from nmpnn_design.core.errors import InputError
from nmpnn_design.model.examples import example_path
from nmpnn_design.model.spec import load_spec


def _lhs(g11, g21, k11, k21, e1, e2):
    return g11 * g21 / ((1 - e1) * k11 * (1 - e2) * k21)


# ------------------------------------------------------------------------------ (56) alone
def test_gamma21_zero_makes_56_hold_for_any_epsilon():
    r = small_gain_condition(2.0, 5.0, 0.3, 0.0)
    assert r.holds and r.lhs == 0 and r.ratio == 0 and 0 < r.eps1 < 1 and 0 < r.eps2 < 1
    assert "γ21 = 0" in r.reason


def test_epsilons_found_satisfy_56_by_hand():
    r = small_gain_condition(k11=2.0, gamma11=1.0, k21=2.0, gamma21=1.0)   # ratio 1/4
    assert r.holds and r.ratio == pytest.approx(0.25)
    assert r.eps1 == pytest.approx(0.25) and r.eps2 == pytest.approx(0.25)
    assert r.lhs == pytest.approx(_lhs(1.0, 1.0, 2.0, 2.0, 0.25, 0.25)) == pytest.approx(0.25 / 0.5625)
    assert r.lhs < 1


@pytest.mark.parametrize("g21", [4.0, 8.0])
def test_56_fails_when_the_gain_product_is_at_least_one(g21):
    r = small_gain_condition(k11=2.0, gamma11=1.0, k21=2.0, gamma21=g21)   # ratio 1 and 2
    assert r.holds is False and r.eps1 is None and "fails for every" in r.reason
    grid = np.linspace(1e-6, 1 - 1e-6, 201)
    assert min(_lhs(1.0, g21, 2.0, 2.0, a, b) for a in grid for b in grid) >= 1   # brute force


def test_no_decay_means_no_small_gain():
    r = small_gain_condition(k11=-0.1, gamma11=1.0, k21=1.0, gamma21=0.0)
    assert r.holds is False and "k11" in r.reason
    assert small_gain_condition(1.0, 1.0, 0.0, 0.0).holds is False


@pytest.mark.parametrize("kwargs, parameter", [
    (dict(k11=math.nan, gamma11=1, k21=1, gamma21=0), "k11"),
    (dict(k11=1, gamma11=-1, k21=1, gamma21=0), "gamma11"),
    (dict(k11=1, gamma11=1, k21=1, gamma21="0"), "gamma21"),
])
def test_small_gain_rejects_bad_constants(kwargs, parameter):
    with pytest.raises(InputError) as exc:
        small_gain_condition(**kwargs)
    assert exc.value.parameter == parameter


# ------------------------------------------------------------------------------ eq. (49)
def test_error_dynamics_bound_first_order_by_hand():
    """Gbar = 1/(s+1): A = -1, b = c = 1, P = 1 (Pb = c), Q = 2."""
    b = error_dynamics_bound([[1.0]], [[2.0]], [1.0], 0.5)
    assert (b.Q_m, b.c_norm, b.k_xi, b.k_e_tilde) == (2.0, 1.0, 1.0, 1.0)
    assert b.k21 == pytest.approx(0.25) and b.k21_printed == pytest.approx(4.0)
    assert b.gamma21 == 0.0
    assert error_dynamics_bound([[1.0]], [[2.0]], [1.0], 0.0).k21_printed == math.inf


@pytest.mark.parametrize("P, Q, c, parameter", [
    ([[1.0, 0], [0, -1]], np.eye(2), [1, 0], "P"),
    (np.eye(2), [[1.0, 2.0], [0.0, 1.0]], [1, 0], "Q"),
    (np.eye(3), np.eye(3), [1, 0], "P"),
    (np.eye(2), np.eye(2), [0, 0], "c_cl"),
])
def test_error_dynamics_bound_rejects_bad_matrices(P, Q, c, parameter):
    with pytest.raises(InputError) as exc:
        error_dynamics_bound(P, Q, c, 1.0)
    assert exc.value.parameter == parameter


# ------------------------------------------------------------------------------ hidden η term
@pytest.mark.parametrize("option", ["none", "model"])
def test_hidden_disturbance_is_the_true_second_derivative_of_yd(option):
    raw = tomllib.loads(example_path("paper").read_text())
    raw["nn"]["yd_derivative"] = option
    spec = load_spec(raw)
    c = -1.5
    eta = ca.SX.sym("eta")
    sup, gain = hidden_disturbance(spec, ca.Function("y_d", [eta], [c * eta]), n_random=4000)

    def d(z1, z2, e):   # ÿ_d = c (ż1 ∂f/∂z1 + ∂f/∂η f), f = z1 + 0.8η + 0.1 z1² + η²
        true = c * ((1 + 0.2 * z1) * z2 + (0.8 + 2 * e) * (z1 + 0.8 * e + 0.1 * z1 ** 2 + e ** 2))
        used = 0.0 if option == "none" else c * 0.8 * (0.8 * e + z1)
        return np.abs(true - used)

    Z1, Z2, E = np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-2, 2, 41), np.linspace(-.5, .5, 41))
    exact_sup = d(Z1, Z2, E).max()
    assert sup <= exact_sup * (1 + 1e-12) and sup >= 0.97 * exact_sup
    es = np.linspace(-0.5, 0.5, 2001)
    es = es[np.abs(es) > 1e-9]
    assert gain == pytest.approx(np.max(d(0, 0, es) / np.abs(es)), rel=2e-2)


# ------------------------------------------------------------------------------ designs
def test_paper_design_cannot_use_theorem3(paper_design):
    """k_c = −4 as printed leaves the η origin unstable and D_L(0) = 0 rules out SPR: no constants."""
    d = paper_design
    r = check_small_gain(d.spec, internal=d.internal, kyp=d.kyp, error_dynamics=d.error_dynamics)
    assert r.to_dict() == d.small_gain.to_dict()
    assert r.holds is False and r.k11 is None and r.k21 is None
    assert "ISPS" in r.reason and "KYP" in r.reason
    assert r.sources["kyp"]["holds"] is False
    json.dumps(r.to_dict())


def test_small_gain_computes_no_design_of_its_own():
    """Issue 22 item 4: the designs are the caller's (the Design session's), never re-run inside."""
    with pytest.raises(TypeError, match="internal"):
        check_small_gain(example_spec("paper"))


def test_spr_design_with_admissible_kc_satisfies_56_with_the_papers_constants():
    raw = tomllib.loads(example_path("paper").read_text())
    raw["error_dynamics"]["D_L"] = [1, 7, 1]      # no integrator: Gbar can be SPR
    raw["internal"]["k_c"] = "auto"
    spec = load_spec(raw)
    from nmpnn_design.error_dynamics.linear import error_dynamics_from_spec
    from nmpnn_design.error_dynamics.spr.kyp import kyp_certificate
    from nmpnn_design.section3.reference import design_internal

    internal = design_internal(spec)
    ed = error_dynamics_from_spec(spec)
    kyp = kyp_certificate(ed.Gbar)
    assert internal.isps.holds and kyp.holds
    r = check_small_gain(spec, internal=internal, kyp=kyp, error_dynamics=ed)
    assert r.holds is True and r.gamma21 == 0.0 and r.lhs == 0.0
    assert (r.k11, r.gamma11, r.gamma12) == (internal.isps.a, internal.isps.b, internal.isps.d)
    Q_m = np.linalg.eigvalsh(kyp.Q).min()
    c2 = float(np.sum(np.asarray(kyp.c) ** 2))
    assert r.k21 == pytest.approx(0.5 * Q_m * ed.G_inf ** 2 / c2, rel=1e-12)
    assert r.k21_printed == pytest.approx(0.5 * Q_m / (ed.G_inf ** 2 * c2), rel=1e-12)
    # what gamma21 = 0 rests on is reported, not hidden
    assert r.disturbance_sup > 1 and r.disturbance_eta_gain > 0.5
    assert any("not met as stated" in c for c in r.caveats)
    assert any("ISPS" in c for c in r.caveats)
    json.dumps(r.to_dict())
