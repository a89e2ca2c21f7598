"""The assembled controller: contract, an independent numpy re-implementation, the three laws of
Fig. 2, the implicit loop (20), b̂⁻¹ by rootfinder, the discrete step, and bad input."""

import dataclasses

import casadi as ca
import control
import numpy as np
import pytest
import tomllib
from helpers import design, example_spec
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from nmpnn_design.controller.build import (
    INPUT_NAMES,
    OUTPUT_NAMES,
    SIGNAL_NAMES,
    build_controller,
    check_bhat,
    law_vector,
    realize,
)
from nmpnn_design.core.errors import InputError, SpecError
from nmpnn_design.model.examples import example_path
from nmpnn_design.model.spec import load_spec

K = -1.5  # y_d(eta) = K eta, the paper's k (tests do not depend on the internal design)


def reference_fn(n_eta=1):
    eta = ca.SX.sym("eta", n_eta)
    return ca.Function("y_d", [eta], [K * eta[0]])


@pytest.fixture(scope="module")
def paper():
    return example_spec("paper")


@pytest.fixture(scope="module")
def ctrl(paper):
    return build_controller(paper, reference=reference_fn())


@pytest.fixture(scope="module")
def ctrl_implicit(paper):
    return build_controller(paper, reference=reference_fn(), mode="implicit")


def raw_paper():
    return tomllib.loads(example_path("paper").read_text())


def spec_with(**sections):
    raw = raw_paper()
    for sec, values in sections.items():
        raw[sec].update(values)
    return load_spec(raw)


@pytest.fixture(scope="module")
def spec_model():
    """The paper with nn.yd_derivative = "model"."""
    return spec_with(nn={"yd_derivative": "model"})


@pytest.fixture(scope="module")
def implicit_model(spec_model):
    return build_controller(spec_model, reference=reference_fn(), mode="implicit")


# ------------------------------------------------------------------------------- numpy reference
def numpy_controller(c, spec, xc, y, eta, taps, u_now, law):
    """Eqs. (18), (24), (25), (35), (37), (40), (47), Lemmas 1-2 written out in numpy."""
    nn = spec.nn
    lay = c.state_layout
    fL, fad, fT = (c.filters[k] for k in ("u_L", "G_ad", "Tinv"))
    m, nz, nT = nn.hidden, c.n_zeta, fT.order
    a_ad, a_R = law
    yd = K * eta
    e = yd - y

    def lin(f, x, s):
        A, B, C = (np.asarray(v, float) for v in (f.A, f.B, f.C))
        return A @ x + B * s, C @ x + f.D * s

    xL_dot, u_L = lin(fL, xc[lay["u_L"]], e)
    xad_dot, et = lin(fad, xc[lay["G_ad"]], e)
    ny = nn.n1 - 1
    u0 = u_now if c.mode == "implicit" else taps[ny]
    zeta = np.concatenate([[1.0, y], taps[:ny], [u0], taps[ny + 1:]])
    w, V, phi = xc[lay["w"]], xc[lay["V"]].reshape((nz, m), order="F"), xc[lay["phi"]][0]
    a = V.T @ zeta
    sig, ds = np.tanh(a), 1 - np.tanh(a) ** 2
    u_ad = w @ sig
    psi, Psi = sig - ds * a, np.outer(zeta, w * ds)
    g = (2 + np.linalg.norm(V, "fro") + np.linalg.norm(w)) * (1 + np.linalg.norm(zeta)) + abs(phi)
    u_R = -g * phi * np.tanh(et / nn.epsilon)
    F, gv = spec.plant.F[0, 0], spec.plant.g[0]
    yd_r = 0.0 if nn.yd_derivative == "none" else K * F * (F * eta + gv * y)  # r = 2, y frozen
    v = yd_r + u_L + a_ad * u_ad - a_R * u_R

    A, B, C = (np.asarray(v_, float) for v_ in (fT.A, fT.B, fT.C))
    A, B, C = A.reshape(nT, nT), B.reshape(nT, 1), C.reshape(1, nT)

    def filt(x, s):
        X = x.reshape((nT, s.size), order="F")
        return (A @ X + B @ s.reshape(1, -1)).ravel(order="F"), (C @ X).ravel() + fT.D * s

    psi_dot, psi_f = filt(xc[lay["psi_f"]], psi)
    Psi_dot, Psi_f = filt(xc[lay["Psi_f"]], Psi.ravel(order="F"))
    g_dot, tg = filt(xc[lay["Tinv_g"]], np.array([g]))
    w_dot = a_ad * nn.gamma_w * et * psi_f                  # eq. (47) with psi_f (erratum 3)
    V_dot = a_ad * nn.gamma_v * et * Psi_f
    phi_dot = a_R * nn.gamma_phi * abs(et) * tg
    xc_dot = np.concatenate([xL_dot, xad_dot, w_dot, V_dot, phi_dot, psi_dot, Psi_dot, g_dot])
    u = v  # bhat(y, u) = u
    signals = dict(e=e, e_tilde=et, y_d=yd, yd_r=yd_r, v=v, u_L=u_L, u_ad=u_ad, u_R=u_R, g=g,
                   norm_w=np.linalg.norm(w), norm_V=np.linalg.norm(V, "fro"), phi=phi,
                   bhat_residual=0.0)
    return xc_dot, u, signals


def random_point(c, rng, scale=0.3, phi_scale=1.0):
    xc = c.xc0 + scale * rng.normal(size=c.n_xc)
    xc[c.state_layout["phi"]] = phi_scale * abs(rng.normal())
    y, eta = rng.uniform(-1, 1), rng.uniform(-0.5, 0.5)
    taps = np.concatenate([rng.uniform(-1, 1, c.n_y_taps), rng.uniform(-5, 5, c.n_u_taps)])
    return xc, y, eta, taps, rng.uniform(-5, 5)


def evaluate(c, *args):
    xc_dot, u, sig = c.function(*args)
    return np.array(xc_dot, float).ravel(), float(u), c.signals_dict(sig)


# ------------------------------------------------------------------------------- contract
def test_function_follows_the_interface_contract(ctrl):
    f = ctrl.function
    assert f.name() == "controller"
    assert tuple(f.name_in()) == INPUT_NAMES == ("xc", "y", "eta", "taps", "u_now", "law")
    assert tuple(f.name_out()) == OUTPUT_NAMES == ("xc_dot", "u", "signals")
    assert ctrl.n_xc == 2 + 2 + 20 + 140 + 1 + 20 + 140 + 1 == 326
    assert (ctrl.mode, ctrl.Td, ctrl.n1, ctrl.r, ctrl.n_y_taps, ctrl.n_u_taps) == \
        ("delayed", 0.01, 4, 2, 3, 2)
    assert [f.numel_in(i) for i in range(6)] == [326, 1, 1, 5, 1, 2]
    assert f.numel_out(2) == len(ctrl.signal_names) == len(SIGNAL_NAMES)
    required = {"e", "e_tilde", "y_d", "v", "u_L", "u_ad", "u_R", "norm_w", "norm_V", "phi"}
    assert required <= set(ctrl.signal_names)
    # the layout tiles xc exactly, in the documented order
    slices = list(ctrl.state_layout.values())
    assert list(ctrl.state_layout) == ["u_L", "G_ad", "w", "V", "phi", "psi_f", "Psi_f", "Tinv_g"]
    assert slices[0].start == 0 and slices[-1].stop == ctrl.n_xc
    assert all(a.stop == b.start for a, b in zip(slices, slices[1:]))
    for name, vec in (("L", [0, 0]), ("L+ad", [1, 0]), ("L+ad-R", [1, 1])):
        np.testing.assert_array_equal(ctrl.law_vector(name), vec)
    with pytest.raises(InputError):
        law_vector("L+R")
    parts = ctrl.unpack(ctrl.xc0)
    np.testing.assert_array_equal(parts["w"], ctrl.w0)
    np.testing.assert_array_equal(parts["V"], ctrl.V0)
    assert ctrl.bhat_check.holds and ctrl.bhat_check.method == "proved"
    assert ctrl.to_dict()["state_layout"]["V"] == [24, 164]


@pytest.mark.parametrize("which", ["N_L/D_L", "N_ad/D_ad"])
def test_linear_parts_are_realised_exactly(paper, which):
    lin = paper.linear
    num, den = (lin.N_L, lin.D_L) if which == "N_L/D_L" else (lin.N_ad, lin.D_ad)
    f = realize(num, den, which)
    assert f.order == 2
    ss = control.ss(np.asarray(f.A), np.asarray(f.B).reshape(-1, 1), np.asarray(f.C).reshape(1, -1), f.D)
    for s in (0.5j, 3.0j, 1 + 2j, 40j):
        assert complex(ss(s)) == pytest.approx(np.polyval(num, s) / np.polyval(den, s), rel=1e-12)
    with pytest.raises(InputError):
        realize([1, 0, 0], [1, 1], "improper")


# ------------------------------------------------------------------------------- numpy reference
@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), law_name=st.sampled_from(["L", "L+ad", "L+ad-R"]))
def test_delayed_controller_equals_the_numpy_formulas(ctrl, paper, seed, law_name):
    c = ctrl
    rng = np.random.default_rng(seed)
    xc, y, eta, taps, u_now = random_point(c, rng)
    law = law_vector(law_name)
    xd, u, sig = evaluate(c, xc, y, eta, taps, u_now, law)
    rxd, ru, rsig = numpy_controller(c, paper, xc, y, eta, taps, u_now, law)
    np.testing.assert_allclose(xd, rxd, rtol=1e-10, atol=1e-12)
    assert u == pytest.approx(ru, rel=1e-11, abs=1e-12)
    for name, value in rsig.items():
        assert sig[name] == pytest.approx(value, rel=1e-10, abs=1e-12), name


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_implicit_controller_and_the_model_derivative_equal_the_numpy_formulas(spec_model, implicit_model,
                                                                                 seed):
    spec, c = spec_model, implicit_model
    rng = np.random.default_rng(seed)
    xc, y, eta, taps, u_now = random_point(c, rng)
    law = law_vector("L+ad-R")
    xd, u, sig = evaluate(c, xc, y, eta, taps, u_now, law)
    rxd, ru, rsig = numpy_controller(c, spec, xc, y, eta, taps, u_now, law)
    np.testing.assert_allclose(xd, rxd, rtol=1e-10, atol=1e-12)
    assert u == pytest.approx(ru, rel=1e-11, abs=1e-12)
    assert sig["yd_r"] == pytest.approx(K * 0.8 * (0.8 * eta + y), rel=1e-12, abs=1e-14)
    for name, value in rsig.items():
        assert sig[name] == pytest.approx(value, rel=1e-10, abs=1e-12), name


# ------------------------------------------------------------------------------- three laws
def test_the_three_laws_of_fig2(ctrl):
    rng = np.random.default_rng(7)
    xc, y, eta, taps, u_now = random_point(ctrl, rng)
    lay = ctrl.state_layout
    out = {name: evaluate(ctrl, xc, y, eta, taps, u_now, law_vector(name))
           for name in ("L", "L+ad", "L+ad-R")}
    s = {k: v[2] for k, v in out.items()}
    assert abs(s["L+ad"]["u_ad"]) > 1e-3 and abs(s["L+ad-R"]["u_R"]) > 1e-3
    # v = u_L (law L), u_L + u_ad, u_L + u_ad - u_R  (yd_derivative = none)
    assert s["L"]["v"] == pytest.approx(s["L"]["u_L"], rel=1e-14)
    assert s["L+ad"]["v"] == pytest.approx(s["L+ad"]["u_L"] + s["L+ad"]["u_ad"], rel=1e-13)
    assert s["L+ad-R"]["v"] == pytest.approx(s["L+ad-R"]["u_L"] + s["L+ad-R"]["u_ad"]
                                             - s["L+ad-R"]["u_R"], rel=1e-13)
    for name in ("L", "L+ad", "L+ad-R"):
        assert out[name][1] == pytest.approx(s[name]["v"], rel=1e-14)  # u = bhat^-1(y, v) = v
    # adaptation: frozen under L; w, V adapt under L+ad with phi frozen; all adapt under L+ad-R
    xd = {k: v[0] for k, v in out.items()}
    for key in ("w", "V", "phi"):
        assert np.all(xd["L"][lay[key]] == 0)
    assert np.any(xd["L+ad"][lay["w"]] != 0) and np.any(xd["L+ad"][lay["V"]] != 0)
    assert np.all(xd["L+ad"][lay["phi"]] == 0)
    assert xd["L+ad-R"][lay["phi"]][0] > 0
    # the linear part and the filters do not depend on the law
    for key in ("u_L", "G_ad", "psi_f", "Psi_f", "Tinv_g"):
        np.testing.assert_array_equal(xd["L"][lay[key]], xd["L+ad-R"][lay[key]])


def test_filters_start_at_their_steady_state(ctrl, paper):
    y0 = paper.simulation.x0["z1"]
    taps = ctrl.initial_taps(y0)
    xd, u, sig = evaluate(ctrl, ctrl.xc0, y0, 0.1, taps, 0.0, law_vector("L"))
    lay = ctrl.state_layout
    for key in ("psi_f", "Psi_f", "Tinv_g"):
        np.testing.assert_allclose(xd[lay[key]], 0.0, atol=1e-13)
    # T^{-1}(0) = 1: the filtered signals equal the raw ones at steady state (Lemma 2's g <= T^{-1}g/λ)
    tinv_g = float(np.asarray(ctrl.filters["Tinv"].C) @ ctrl.xc0[lay["Tinv_g"]])
    assert tinv_g == pytest.approx(sig["g"], rel=1e-13)
    np.testing.assert_array_equal(ctrl.initial_state(y0), ctrl.xc0)
    assert not np.array_equal(ctrl.initial_state(-0.7), ctrl.xc0)


# ------------------------------------------------------------------------------- implicit loop (20)
def test_implicit_mode_solves_the_fixed_point_to_tolerance(ctrl_implicit):
    rng = np.random.default_rng(3)
    xc, y, eta, taps, _ = random_point(ctrl_implicit, rng, scale=0.1, phi_scale=0.05)
    law = law_vector("L+ad-R")
    res = ctrl_implicit.solve_feedthrough(xc, y, eta, taps, law, tolerance=1e-12)
    assert res.holds and res.converged and res.residual <= 1e-12 and res.loop_gain < 1
    _, u, sig = evaluate(ctrl_implicit, xc, y, eta, taps, res.u, law)
    assert u == pytest.approx(res.u, abs=1e-11)
    assert sig["loop_gain"] == pytest.approx(res.loop_gain, rel=1e-8)
    u_f, gain_f, resid_f = (float(v) for v in ctrl_implicit.feedthrough_function(xc, y, eta, taps,
                                                                                  law, taps[3]))
    assert u_f == pytest.approx(res.u, abs=1e-10) and abs(resid_f) <= 1e-10


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_loop_gain_signal_equals_the_hand_derived_sensitivity(implicit_model, spec_model, seed):
    """∂v/∂u(t) = Σ_j w_j σ′_j V[u,j] + φ·tanh(ẽ/ε)·(2 + ‖V‖_F + ‖w‖)·u(t)/‖ζ‖ (b̂ = u).

    The second term comes from g of Lemma 2, which contains ‖ζ‖ and hence u(t): in the implicit
    mode the robust term alone breaks the contraction once φ(2 + ‖V‖_F + ‖w‖) ≳ 1."""
    c, spec = implicit_model, spec_model
    rng = np.random.default_rng(seed)
    xc, y, eta, taps, u_now = random_point(c, rng)
    _, _, sig = evaluate(c, xc, y, eta, taps, u_now, law_vector("L+ad-R"))
    p = c.unpack(xc)
    zeta = np.concatenate([[1.0, y], taps[:3], [u_now], taps[4:]])
    ds = 1 - np.tanh(p["V"].T @ zeta) ** 2
    d_ad = np.sum(p["w"] * ds * p["V"][5])
    d_R = p["phi"][0] * np.tanh(sig["e_tilde"] / spec.nn.epsilon) * \
        (2 + np.linalg.norm(p["V"]) + np.linalg.norm(p["w"])) * u_now / np.linalg.norm(zeta)
    assert sig["loop_gain"] == pytest.approx(abs(d_ad + d_R), rel=1e-9, abs=1e-13)


def test_implicit_mode_reports_loss_of_contraction(paper):
    """u_ad = 3 tanh(u(t)) through one neuron: the loop u = u_L + 3 tanh(u) has gain 3 at u = 0."""
    w, V = np.zeros(20), np.zeros((7, 20))
    w[0], V[5, 0] = 3.0, 1.0               # row 5 of V multiplies the u(t) entry of zeta
    c = build_controller(paper, reference=reference_fn(), mode="implicit", weights={"w": w, "V": V})
    eta = 0.1
    y = K * eta                            # e = 0, compensator at rest: u_L = 0, e_tilde = 0
    xc = c.initial_state(y)
    xc[c.state_layout["u_L"]] = 0.0
    taps = c.initial_taps(y)
    res = c.solve_feedthrough(xc, y, eta, taps, law_vector("L+ad"))
    assert res.converged and res.u == pytest.approx(0.0, abs=1e-12)
    assert res.loop_gain == pytest.approx(3.0, rel=1e-12)
    assert not res.holds and not res.is_contraction and "loss of contraction" in res.reason
    _, _, sig = evaluate(c, xc, y, eta, taps, 0.0, law_vector("L+ad"))
    assert sig["loop_gain"] == pytest.approx(3.0, rel=1e-12)
    # with a gain of 0.5 on the same neuron the loop is a contraction again
    w[0] = 0.5
    c2 = build_controller(paper, reference=reference_fn(), mode="implicit", weights={"w": w, "V": V})
    xc2 = c2.initial_state(y)          # the weights live in the state
    xc2[c2.state_layout["u_L"]] = 0.0
    res2 = c2.solve_feedthrough(xc2, y, eta, taps, law_vector("L+ad"))
    assert res2.holds and res2.loop_gain == pytest.approx(0.5, rel=1e-12)


# ------------------------------------------------------------------------------- rootfinder inverse
@pytest.fixture(scope="module")
def cubic():
    raw = raw_paper()
    raw["model"] = {"bhat": "u + 0.2*u^3"}
    spec = load_spec(raw)
    return spec, build_controller(spec, reference=reference_fn())


def test_bhat_inverse_by_rootfinder_when_no_closed_form(cubic):
    spec, c = cubic
    assert c.inverse_method == "rootfinder" and c.bhat_check.holds
    rng = np.random.default_rng(11)
    for _ in range(5):
        xc, y, eta, taps, u_now = random_point(c, rng)
        _, u, sig = evaluate(c, xc, y, eta, taps, u_now, law_vector("L+ad-R"))
        assert u + 0.2 * u ** 3 == pytest.approx(sig["v"], rel=1e-10, abs=1e-10)
        assert abs(sig["bhat_residual"]) < 1e-9
        _, u_step, sig_step, _ = c.step_function(xc, y, eta, taps, law_vector("L+ad-R"))
        assert float(u_step) == pytest.approx(u, rel=1e-10, abs=1e-10)   # unrolled Newton


def test_rootfinder_failure_shows_in_the_residual_signal():
    """b̂ = tanh(u) is invertible on the box (∂b̂/∂u > 0) but never reaches |v| ≥ 1: Newton fails,
    and the failure is the signal bhat_residual = b̂(y, u) − v, not a silent wrong u."""
    raw = raw_paper()
    raw["model"] = {"bhat": "tanh(u)"}
    c = build_controller(load_spec(raw), reference=reference_fn())
    y, eta = 0.9, -0.5                  # e = 0.75 - 0.9, v = u_L = 18 e = -2.7
    xc, taps = c.initial_state(y), c.initial_taps(y)
    _, u, sig = evaluate(c, xc, y, eta, taps, 0.0, law_vector("L"))
    assert sig["v"] == pytest.approx(-2.7, rel=1e-12)
    # Newton diverges (u = NaN or a huge iterate): the residual is NaN or |tanh(u) + 2.7| ≥ 1.7
    assert not abs(sig["bhat_residual"]) <= 1.6
    if np.isfinite(u):
        assert sig["bhat_residual"] == pytest.approx(np.tanh(u) + 2.7, rel=1e-9)
    step_sig = c.signals_dict(c.step_function(xc, y, eta, taps, law_vector("L"))[2])
    assert not abs(step_sig["bhat_residual"]) <= 1.6


# ------------------------------------------------------------------------------- discrete step
def test_step_function_integrates_the_continuous_controller_over_Td(ctrl, paper):
    """RK4 over Td against DOP853 at tight tolerance: 4th-order convergence in the substeps."""
    rng = np.random.default_rng(5)
    xc, y, eta, taps, _ = random_point(ctrl, rng, scale=0.1)
    law = law_vector("L+ad-R")
    xn, u, sig, taps_next = (np.array(v, float).ravel() for v in ctrl.step_function(xc, y, eta, taps, law))
    sol = solve_ivp(lambda t, x: np.array(ctrl.function(x, y, eta, taps, 0.0, law)[0]).ravel(),
                    (0, ctrl.Td), xc, rtol=1e-12, atol=1e-13, method="DOP853")
    err1 = np.max(np.abs(xn - sol.y[:, -1]))
    fine = build_controller(paper, reference=reference_fn(), substeps=4)
    err4 = np.max(np.abs(np.array(fine.step_function(xc, y, eta, taps, law)[0]).ravel() - sol.y[:, -1]))
    assert err1 < 1e-4 * np.max(np.abs(xc)) and err4 < 1e-7
    assert 100 < err1 / err4 < 400          # 4^4 = 256
    _, u_c, sig_c = evaluate(ctrl, xc, y, eta, taps, 123.0, law)
    assert float(u[0]) == pytest.approx(u_c, rel=1e-13)
    np.testing.assert_allclose(taps_next, ctrl.delay_line.shift(taps, y, u_c), rtol=0)
    assert ctrl.step_function.name() == "controller_step"
    assert tuple(ctrl.step_function.name_out()) == ("xc_next", "u", "signals", "taps_next")


# ------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("weights, parameter", [
    ({"w": np.zeros(21), "V": np.zeros((7, 20))}, "weights.w"),
    ({"w": np.zeros(20), "V": np.zeros((6, 20))}, "weights.V"),
    ({"w": np.zeros(20), "V": np.zeros(140)}, "weights.V"),
])
def test_wrong_initial_weight_sizes_are_rejected(paper, weights, parameter):
    with pytest.raises(InputError) as exc:
        build_controller(paper, reference=reference_fn(), weights=weights)
    assert exc.value.parameter == parameter and "shape" in str(exc.value)


@pytest.mark.parametrize("key, value", [("gamma_w", 0.0), ("gamma_v", -0.1), ("gamma_phi", 0.0),
                                        ("Td", 0.0), ("Td", -0.01), ("n1", 2)])
def test_bad_nn_parameters_are_rejected_by_the_spec_and_by_the_builder(paper, key, value):
    raw = raw_paper()
    raw["nn"][key] = value
    with pytest.raises(SpecError) as exc:
        load_spec(raw)
    assert exc.value.parameter == f"nn.{key}"
    bad = dataclasses.replace(paper, nn=dataclasses.replace(paper.nn, **{key: value}))
    with pytest.raises(InputError) as exc:
        build_controller(bad, reference=reference_fn())
    assert exc.value.parameter == f"nn.{key}"
    if key == "n1":
        assert "r + 1 = 3" in str(exc.value)


@pytest.mark.parametrize("bhat, where", [("y*u", "y = 0"), ("u^3", "u = 0"),
                                         ("u - 2*y*u", "y = 1/2"), ("y", "everywhere")])
def test_bhat_with_vanishing_derivative_on_the_box_is_rejected(bhat, where):
    raw = raw_paper()
    raw["model"] = {"bhat": bhat}
    spec = load_spec(raw)
    check = check_bhat(spec)
    assert not check.holds and check.witness is not None
    with pytest.raises(InputError) as exc:
        build_controller(spec, reference=reference_fn())
    assert exc.value.parameter == "model.bhat" and "not invertible" in str(exc.value)


def test_bhat_check_proves_a_good_model():
    raw = raw_paper()
    raw["model"] = {"bhat": "u + 0.2*u^3 + 0.1*y"}
    check = check_bhat(load_spec(raw))
    assert check.holds and check.method == "proved" and check.min_abs > 0.99


def test_bad_reference_and_mode_are_rejected(paper):
    with pytest.raises(InputError) as exc:
        build_controller(paper, reference=reference_fn(2))
    assert exc.value.parameter == "reference"
    with pytest.raises(InputError) as exc:
        build_controller(paper, reference=lambda eta: eta)
    assert exc.value.parameter == "reference"
    with pytest.raises(InputError) as exc:
        build_controller(paper, reference=reference_fn(), mode="explicit")
    assert exc.value.parameter == "mode"
    with pytest.raises(InputError) as exc:
        build_controller(paper, reference=reference_fn(), substeps=0)
    assert exc.value.parameter == "substeps"


def test_non_hurwitz_T_is_rejected():
    raw = raw_paper()
    raw["error_dynamics"]["T"] = [0.5, -1.0]
    with pytest.raises(InputError) as exc:
        build_controller(load_spec(raw), reference=reference_fn())
    assert exc.value.parameter == "T"


def test_the_design_sessions_controller_tracks_the_internal_designs_reference(paper):
    c = design("paper").controller()
    gain = float(design("paper").internal.y_d_gain[0])
    _, _, sig = evaluate(c, c.xc0, 0.2, 0.1, c.initial_taps(0.2), 0.0, law_vector("L"))
    assert sig["y_d"] == pytest.approx(gain * 0.1, rel=1e-12)
    assert sig["e"] == pytest.approx(gain * 0.1 - 0.2, rel=1e-12)


def test_delayed_loop_gain_is_the_sensitivity_to_the_newest_u_sample(ctrl):
    rng = np.random.default_rng(21)
    xc, y, eta, taps, _ = random_point(ctrl, rng)
    law = law_vector("L+ad-R")
    _, _, sig = evaluate(ctrl, xc, y, eta, taps, 0.0, law)
    h = 1e-6
    up, down = taps.copy(), taps.copy()
    up[3] += h
    down[3] -= h
    fd = (float(ctrl.step_function(xc, y, eta, up, law)[1]) -
          float(ctrl.step_function(xc, y, eta, down, law)[1])) / (2 * h)
    assert sig["loop_gain"] == pytest.approx(abs(fd), rel=1e-6)


def test_implicit_loop_with_a_rootfinder_inverse(cubic):
    spec, _ = cubic
    c = build_controller(spec, reference=reference_fn(), mode="implicit")
    rng = np.random.default_rng(2)
    xc, y, eta, taps, _ = random_point(c, rng, scale=0.1, phi_scale=0.05)
    res = c.solve_feedthrough(xc, y, eta, taps, law_vector("L+ad-R"))
    assert res.converged and res.residual <= 1e-12
    _, u, sig = evaluate(c, xc, y, eta, taps, res.u, law_vector("L+ad-R"))
    assert u == pytest.approx(res.u, abs=1e-10) and u + 0.2 * u ** 3 == pytest.approx(sig["v"], rel=1e-9)
