"""Section 4.3 building blocks: delay line (35), MLP (37), Lemma 1, T⁻¹ filters, (40), (47), (20)."""

import math

import casadi as ca
import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from nmpnn_design.controller.nn import (
    MLP,
    ChannelFilter,
    DelayLine,
    adaptation_laws,
    initial_weights,
    robust_gain,
    robust_term,
    solve_feedthrough,
    switching,
)
from nmpnn_design.core.errors import InputError

SEEDS = st.integers(min_value=0, max_value=2**31 - 1)


def _num(x):
    return np.array(ca.DM(x), dtype=float).squeeze()


# ---------------------------------------------------------------------------- delay line
def test_delay_line_of_the_paper_has_seven_inputs_in_the_printed_order():
    line = DelayLine(n1=4, r=2, Td=0.01)
    assert (line.n_y_taps, line.n_u_taps, line.n_zeta, line.u_slot) == (3, 2, 7, 5)
    assert line.zeta_names == ("1", "y(t)", "y(t-1Td)", "y(t-2Td)", "y(t-3Td)", "u(t)", "u(t-1Td)")
    taps = np.array([11.0, 12.0, 13.0, 21.0, 22.0])  # y(t_{k-1..k-3}), u(t_k^-), u(t_{k-1}^-)
    delayed = _num(line.zeta(10.0, taps, 99.0))
    np.testing.assert_array_equal(delayed, [1, 10, 11, 12, 13, 21, 22])  # u(t) <- u(t_k^-)
    implicit = _num(DelayLine(4, 2, 0.01, "implicit").zeta(10.0, taps, 99.0))
    np.testing.assert_array_equal(implicit, [1, 10, 11, 12, 13, 99, 22])  # u(t) <- u_now


def test_delay_line_shift_and_history():
    line = DelayLine(n1=4, r=2, Td=0.01)
    taps = np.array([11.0, 12.0, 13.0, 21.0, 22.0])
    np.testing.assert_array_equal(line.shift(taps, 10.0, 20.0), [10, 11, 12, 20, 21])
    np.testing.assert_array_equal(line.initial_taps(0.3), [0.3, 0.3, 0.3, 0.0, 0.0])
    # the symbolic shift is the same map
    t = ca.SX.sym("t", 5)
    fn = ca.Function("s", [t], [line.shift(t, 10.0, 20.0)])
    np.testing.assert_array_equal(_num(fn(taps)), [10, 11, 12, 20, 21])
    # minimal line n1 = r + 1: one u sample only
    small = DelayLine(n1=3, r=2, Td=0.1)
    assert small.n_u_taps == 1 and small.n_zeta == 5
    np.testing.assert_array_equal(small.shift([1.0, 2.0, 5.0], 0.0, 6.0), [0, 1, 6])


@pytest.mark.parametrize("kwargs, parameter", [
    (dict(n1=2, r=2, Td=0.01), "nn.n1"),
    (dict(n1=4, r=2, Td=0.0), "nn.Td"),
    (dict(n1=4, r=2, Td=-1e-3), "nn.Td"),
    (dict(n1=4, r=2, Td=math.nan), "nn.Td"),
    (dict(n1=4, r=2, Td=0.01, mode="sometimes"), "mode"),
])
def test_delay_line_rejects_bad_parameters(kwargs, parameter):
    with pytest.raises(InputError) as exc:
        DelayLine(**kwargs)
    assert exc.value.parameter == parameter


# ---------------------------------------------------------------------------- MLP and Lemma 1
def _random_net(seed, n_zeta=7, m=5, scale=1.0):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=m) * scale, rng.normal(size=(n_zeta, m)) * scale,
            np.concatenate([[1.0], rng.normal(size=n_zeta - 1)]))


@settings(max_examples=25, deadline=None)
@given(SEEDS)
def test_mlp_output_and_lemma1_signals_match_numpy(seed):
    w, V, zeta = _random_net(seed)
    fn = MLP(7, 5).function()
    u_ad, psi, Psi = (_num(v) for v in fn(w, V, zeta))
    a = V.T @ zeta
    assert u_ad == pytest.approx(w @ np.tanh(a), rel=1e-13, abs=1e-13)
    dsig = 1 - np.tanh(a) ** 2
    np.testing.assert_allclose(psi, np.tanh(a) - dsig * a, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(Psi, np.outer(zeta, w * dsig), rtol=1e-12, atol=1e-13)


@settings(max_examples=20, deadline=None)
@given(SEEDS)
def test_Psi_is_the_gradient_of_u_ad_in_V_and_psi_is_sigma_minus_its_radial_derivative(seed):
    """Ψ = ∂u_ad/∂V (CasADi jacobian and central differences); ψ = ∂u_ad/∂w − d/dλ σ(λVᵀζ)|λ=1."""
    w, V, zeta = _random_net(seed)
    mlp = MLP(7, 5)
    ws, Vs, zs = ca.SX.sym("w", 5), ca.SX.sym("V", 7, 5), ca.SX.sym("z", 7)
    u = mlp.output(ws, Vs, zs)
    jac = ca.Function("j", [ws, Vs, zs], [ca.reshape(ca.jacobian(u, ca.vec(Vs)), 7, 5),
                                           ca.jacobian(u, ws).T])
    dV, dw = (_num(v) for v in jac(w, V, zeta))
    _, psi, Psi = (_num(v) for v in mlp.function()(w, V, zeta))
    np.testing.assert_allclose(Psi, dV, rtol=1e-12, atol=1e-13)
    out = mlp.function()
    h = 1e-6
    fd = np.zeros_like(V)
    for i in range(7):
        for j in range(5):
            E = np.zeros_like(V)
            E[i, j] = h
            fd[i, j] = (float(out(w, V + E, zeta)[0]) - float(out(w, V - E, zeta)[0])) / (2 * h)
    np.testing.assert_allclose(Psi, fd, rtol=1e-6, atol=1e-8)
    radial = (np.tanh((1 + h) * V.T @ zeta) - np.tanh((1 - h) * V.T @ zeta)) / (2 * h)
    np.testing.assert_allclose(psi, dw - radial, rtol=1e-6, atol=1e-8)


@settings(max_examples=20, deadline=None)
@given(SEEDS)
def test_lemma1_decomposition_holds_exactly_with_its_remainder(seed):
    """w*ᵀσ(V*ᵀζ) − wᵀσ(Vᵀζ) = w̃ᵀψ + tr(ṼᵀΨ) + δ, δ = w̃ᵀσ′V*ᵀζ + w*ᵀ(σ* − σ − σ′Ṽᵀζ)  (eq. 38)."""
    w, V, zeta = _random_net(seed)
    rng = np.random.default_rng(seed + 1)
    ws, Vs = w + 0.3 * rng.normal(size=w.shape), V + 0.3 * rng.normal(size=V.shape)
    _, psi, Psi = (_num(v) for v in MLP(7, 5).function()(w, V, zeta))
    wt, Vt = ws - w, Vs - V
    a, a_s = V.T @ zeta, Vs.T @ zeta
    dsig = 1 - np.tanh(a) ** 2
    delta = wt @ (dsig * a_s) + ws @ (np.tanh(a_s) - np.tanh(a) - dsig * (a_s - a))
    lhs = ws @ np.tanh(a_s) - w @ np.tanh(a)
    assert lhs == pytest.approx(wt @ psi + np.trace(Vt.T @ Psi) + delta, abs=1e-12)
    # the trace identity used before eq. (41)
    assert np.trace(Vt.T @ Psi) == pytest.approx(w @ (dsig * (Vt.T @ zeta)), abs=1e-12)


def test_mlp_rejects_bad_shapes():
    with pytest.raises(InputError) as exc:
        MLP(7, 0)
    assert exc.value.parameter == "nn.hidden"
    with pytest.raises(InputError) as exc:
        MLP(7, 3, activation="relu")
    assert exc.value.parameter == "nn.activation"


# ---------------------------------------------------------------------------- initial weights
def test_initial_weights_seeded_scaled_or_explicit():
    w1, V1 = initial_weights(7, 20, scale=0.01, seed=3)
    w2, V2 = initial_weights(7, 20, scale=0.01, seed=3)
    w3, _ = initial_weights(7, 20, scale=0.01, seed=4)
    assert w1.shape == (20,) and V1.shape == (7, 20)
    np.testing.assert_array_equal(w1, w2)
    np.testing.assert_array_equal(V1, V2)
    assert not np.array_equal(w1, w3)
    assert np.max(np.abs(V1)) <= 0.01 and np.max(np.abs(w1)) <= 0.01 and np.max(np.abs(V1)) > 0.005
    w, V = initial_weights(7, 2, scale=0.0, seed=0, weights={"w": [1, 2], "V": np.ones((7, 2))})
    np.testing.assert_array_equal(w, [1, 2])


@pytest.mark.parametrize("weights, parameter", [
    ({"w": np.zeros(19), "V": np.zeros((7, 20))}, "weights.w"),
    ({"w": np.zeros(20), "V": np.zeros((20, 7))}, "weights.V"),
    ({"w": np.zeros(20), "V": np.zeros((6, 20))}, "weights.V"),
    ({"w": np.zeros(20)}, "weights"),
    ({"w": np.zeros(20), "V": np.zeros((7, 20)), "phi": 1.0}, "weights"),
    ({"w": np.full(20, np.nan), "V": np.zeros((7, 20))}, "weights.w"),
    ([1, 2], "weights"),
])
def test_initial_weights_reject_wrong_sizes(weights, parameter):
    with pytest.raises(InputError) as exc:
        initial_weights(7, 20, scale=0.1, seed=0, weights=weights)
    assert exc.value.parameter == parameter


# ---------------------------------------------------------------------------- robust term
@settings(max_examples=20, deadline=None)
@given(SEEDS, st.sampled_from([0.0, 0.9, 0.05]))
def test_robust_term_and_gain_of_lemma2(seed, eps):
    w, V, zeta = _random_net(seed)
    rng = np.random.default_rng(seed)
    phi, et = rng.normal(), rng.normal()
    g_ref = (2 + np.linalg.norm(V, "fro") + np.linalg.norm(w)) * (1 + np.linalg.norm(zeta)) + abs(phi)
    assert float(_num(robust_gain(ca.DM(w), ca.DM(V), ca.DM(zeta), phi))) == pytest.approx(g_ref, rel=1e-13)
    s = np.sign(et) if eps == 0 else np.tanh(et / eps)
    assert float(_num(robust_term(g_ref, phi, et, eps))) == pytest.approx(-g_ref * phi * s, rel=1e-13)
    assert float(_num(switching(0.0, 0.0))) == 0.0
    with pytest.raises(InputError) as exc:
        switching(1.0, -0.1)
    assert exc.value.parameter == "nn.epsilon"


# ---------------------------------------------------------------------------- adaptation (47)
@settings(max_examples=20, deadline=None)
@given(SEEDS)
def test_adaptation_laws_equal_the_hand_written_formulas(seed):
    rng = np.random.default_rng(seed)
    et, psi_f, Psi_f, tg = rng.normal(), rng.normal(size=5), rng.normal(size=(7, 5)), abs(rng.normal())
    gw, gv, gp = rng.uniform(0.01, 2, size=3)
    for a_ad, a_R in ((0, 0), (1, 0), (1, 1)):
        wd, Vd, pd = adaptation_laws(ca.DM(et), ca.DM(psi_f), ca.DM(Psi_f), ca.DM(tg), gamma_w=gw,
                                     gamma_v=gv, gamma_phi=gp, a_ad=a_ad, a_R=a_R)
        np.testing.assert_allclose(_num(wd), a_ad * gw * et * psi_f, rtol=1e-14)
        assert _num(wd).shape == (5,)  # erratum 3: the shape of w, i.e. of psi_f
        np.testing.assert_allclose(_num(Vd), a_ad * gv * et * Psi_f, rtol=1e-14)
        assert float(_num(pd)) == pytest.approx(a_R * gp * abs(et) * tg, rel=1e-14)


@pytest.mark.parametrize("key", ["gamma_w", "gamma_v", "gamma_phi"])
@pytest.mark.parametrize("value", [0.0, -0.1])
def test_adaptation_rejects_non_positive_learning_rates(key, value):
    rates = dict(gamma_w=0.1, gamma_v=0.1, gamma_phi=0.1)
    rates[key] = value
    with pytest.raises(InputError) as exc:
        adaptation_laws(1.0, ca.DM.ones(2), ca.DM.ones(2, 2), 1.0, **rates)
    assert exc.value.parameter == f"nn.{key}"


# ---------------------------------------------------------------------------- T^-1 filters
def _tinv(T):
    from nmpnn_design.controller.build import realize
    return realize([1.0], T, "T^-1")


@pytest.mark.parametrize("T", [[0.5, 1.0], [0.5, 1.5, 1.0], [2.0]])
def test_filter_steady_state_is_the_dc_gain_1_over_T0(T):
    filt = _tinv(T)
    assert filt.order == len(T) - 1
    dc = float(control.dcgain(control.tf([1.0], T)))
    assert filt.dc_gain == pytest.approx(dc, rel=1e-13)
    s = np.array([0.7, -1.3, 2.0])
    X = ca.SX.sym("X", filt.order * 3)
    sx = ca.SX.sym("s", 3)
    f = ca.Function("f", [X, sx], [filt.derivative(X, sx), filt.output(X, sx)])
    Xs = filt.steady_state(s)
    xdot, out = f(Xs, s)
    np.testing.assert_allclose(_num(xdot), 0.0, atol=1e-14)
    np.testing.assert_allclose(_num(out), s / T[-1], rtol=1e-13)
    if filt.order:   # and a trajectory from rest converges to it (no overshoot for these T)
        sol = solve_ivp(lambda t, x: _num(f(x, s)[0]).ravel(), (0, 40), np.zeros(filt.order * 3),
                        rtol=1e-10, atol=1e-12, dense_output=True)
        ys = np.array([_num(f(sol.sol(t), s)[1]) for t in np.linspace(0, 40, 200)])
        np.testing.assert_allclose(ys[-1], s / T[-1], rtol=1e-7)
        assert np.all(np.abs(ys) <= np.abs(s / T[-1]) * (1 + 1e-9))


def test_filter_channels_are_independent_and_laid_out_channel_major():
    filt = _tinv([0.5, 1.5, 1.0])  # order 2
    X = ca.SX.sym("X", 2 * 3)
    s = ca.SX.sym("s", 3)
    J = ca.Function("J", [X, s], [ca.jacobian(filt.derivative(X, s), X)])(np.zeros(6), np.zeros(3))
    J = _num(J)
    A = np.asarray(filt.A)
    np.testing.assert_array_equal(J, np.kron(np.eye(3), A))
    tf = control.ss(A, np.asarray(filt.B).reshape(2, 1), np.asarray(filt.C).reshape(1, 2), filt.D)
    for sv in (0.3j, 2.0 + 1j, 5j):
        ref = 1.0 / np.polyval([0.5, 1.5, 1.0], sv)
        assert complex(tf(sv)) == pytest.approx(ref, rel=1e-12)


def test_channel_filter_dataclass_basic():
    f = ChannelFilter(np.array([[-2.0]]), np.array([1.0]), np.array([2.0]), 0.0)
    assert f.order == 1 and f.dc_gain == pytest.approx(1.0)


# ---------------------------------------------------------------------------- fixed point (20)
def _scalar_fn(expr_of):
    x = ca.SX.sym("x")
    return ca.Function("h", [x], [expr_of(x)])


def test_feedthrough_solves_a_contraction_to_tolerance():
    h = _scalar_fn(lambda u: 0.5 * ca.cos(u) + 0.2)
    res = solve_feedthrough(h, 0.0, tolerance=1e-13)
    ref = brentq(lambda u: u - 0.5 * np.cos(u) - 0.2, -5, 5, xtol=1e-15)
    assert res.holds and res.converged and res.is_contraction
    assert res.u == pytest.approx(ref, abs=1e-12) and res.residual <= 1e-13
    assert res.loop_gain == pytest.approx(abs(0.5 * np.sin(ref)), rel=1e-10)


def test_feedthrough_reports_loss_of_contraction_when_the_loop_gain_exceeds_one():
    h = _scalar_fn(lambda u: 3.0 * ca.tanh(u) + 0.1)   # h'(0) = 3: three fixed points
    res = solve_feedthrough(h, 0.0)
    assert res.converged and not res.is_contraction and not res.holds
    assert res.loop_gain == pytest.approx(3.0 * (1 - np.tanh(res.u) ** 2), rel=1e-9)
    assert res.loop_gain > 1 and "loss of contraction" in res.reason


def test_feedthrough_reports_non_convergence():
    res = solve_feedthrough(_scalar_fn(lambda u: u + 1.0 + 0.01 * ca.sin(u)), 0.0)  # no fixed point
    assert not res.converged and not res.holds and "did not solve" in res.reason
    assert res.to_dict()["holds"] is False
    flat = solve_feedthrough(_scalar_fn(lambda u: u + 1.0), 0.0)   # structurally singular loop
    assert not flat.converged and not flat.holds and flat.loop_gain == 1.0
