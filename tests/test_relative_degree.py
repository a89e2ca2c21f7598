"""Relative degrees r = 1, 2, 3, 4 (the toolbox had only been exercised with r = 2).

One spec per r, varied from ``paper_repaired``: a nonlinear plant (r = 1: b = η + u − e^{−z1²u};
r = 2: the built-in b; r = 3, 4: b = z2 + … + zr + η + (2 + tanh z1)u, f_η of the paper) and a
*linear* plant of the same r (b linear in z, η, u; f_η = z1 − 0.5η).  The compensators make
s^r D_L + N_L Hurwitz (checked with numpy below), D_ad has the degree of D_L and T the degree
that rule (29) asks.  The design claims may fail on these plants (a verdict is a result); what is
tested is that every stage runs and agrees with an independent reference:

* the plant's ``dynamics_function`` against the normal form (1) written by hand in numpy;
* G (27), Ḡ = G·T (31), ρ (28) and p = 2 deg D_L + r against python-control's TF algebra;
* the hidden disturbance of Theorem 3 for r = 1 against a hand-written y_d' = y_d'(η) f_η;
* the delay-line lengths against eq. (35): ζ has 1 + n1 + (n1 − r) entries;
* certificate → verify passes (whatever the verdicts);
* a 1 s closed-loop run of law "L" ends "ok" or "diverged", and for the linear plant agrees with
  :func:`~nmpnn_design.closed_loop.reference.simulate_reference` (scipy ``solve_ivp``, its own tap bookkeeping;
  the plant Function it shares is itself checked against numpy by the first test);
* export writes the controller files for r = 1 and 3.
"""

from __future__ import annotations

import functools
import shutil
import subprocess

import casadi as ca
import control
import numpy as np
import pytest
from helpers import variant

import nmpnn_design as nd
from nmpnn_design.closed_loop.options import SimulationOptions
from nmpnn_design.closed_loop.reference import simulate_reference
from nmpnn_design.error_dynamics.linear import error_dynamics_from_spec
from nmpnn_design.section3.reference import design_internal

R_VALUES = (1, 2, 3, 4)

#: b(z, η, u) of the nonlinear plants, as CasADi-parsable text and as numpy.
B_TEXT = {1: "eta + u - exp(-z1^2*u)", 2: "z2 + eta + u - exp(-z1^2*u)",
          3: "z2 + z3 + eta + (2 + tanh(z1))*u", 4: "z2 + z3 + z4 + eta + (2 + tanh(z1))*u"}
B_NUMPY = {1: lambda z, eta, u: eta + u - np.exp(-z[0] ** 2 * u),
           2: lambda z, eta, u: z[1] + eta + u - np.exp(-z[0] ** 2 * u),
           3: lambda z, eta, u: z[1] + z[2] + eta + (2 + np.tanh(z[0])) * u,
           4: lambda z, eta, u: z[1] + z[2] + z[3] + eta + (2 + np.tanh(z[0])) * u}
#: the linear plants: b = a·z + 0.4η + u (z-chain closed by a stable polynomial).
A_LINEAR = {1: [-1.0], 2: [-1.0, -3.0], 3: [-1.0, -3.0, -3.0], 4: [-1.0, -4.0, -6.0, -4.0]}

#: (N_L, D_L, N_ad, D_ad, T) per r, highest power first.  r = 3, 4: s^r D_L + N_L = (s + 1)^(r+2),
#: (s + 1)^(r+3) (deg D_L ≥ r − 1 so that no coefficient is structurally 0); deg T by (29).
LINEAR_PARTS = {
    1: ([18.0, 16.0, 12.0], [1.0, 7.1, 0.7], [50.0, 300.0, 300.0], [1.0, 30.0, 200.0], [1.0]),
    2: ([18.0, 16.0, 12.0], [1.0, 7.1, 0.7], [50.0, 300.0, 300.0], [1.0, 30.0, 200.0], [0.5, 1.0]),
    3: ([10.0, 5.0, 1.0], [1.0, 5.0, 10.0], [50.0, 300.0, 300.0], [1.0, 30.0, 200.0],
        [0.25, 1.0, 1.0]),
    4: ([35.0, 21.0, 7.0, 1.0], [1.0, 7.0, 21.0, 35.0], [50.0, 550.0, 1800.0, 1500.0],
        [1.0, 60.0, 1100.0, 6000.0], [0.125, 0.75, 1.5, 1.0]),
}


def f_eta_numpy(linear: bool):
    if linear:
        return lambda z1, eta: z1 - 0.5 * eta
    return lambda z1, eta: z1 + 0.8 * eta + 0.1 * z1 ** 2 + eta ** 2


def b_numpy(r: int, linear: bool):
    if linear:
        return lambda z, eta, u: float(np.dot(A_LINEAR[r], z)) + 0.4 * eta + u
    return B_NUMPY[r]


def raw_spec(r: int, linear: bool) -> dict:
    if linear:
        b = " + ".join(f"{a}*z{i + 1}" for i, a in enumerate(A_LINEAR[r])) + " + 0.4*eta + u"
    else:
        b = B_TEXT[r]
    N_L, D_L, N_ad, D_ad, T = LINEAR_PARTS[r]
    changes = {"plant.relative_degree": r, "plant.b": b, "sets.z2": None,
               "simulation.x0": {"z1": 0.2, "eta": 0.1, **{f"z{i}": 0.0 for i in range(2, r + 1)}},
               "nn.n1": max(4, r + 1),
               "error_dynamics.N_L": N_L, "error_dynamics.D_L": D_L,
               "error_dynamics.N_ad": N_ad, "error_dynamics.D_ad": D_ad, "error_dynamics.T": T}
    if linear:
        changes["plant.f_eta"] = ["z1 - 0.5*eta"]
    for i in range(2, r + 1):
        changes[f"sets.z{i}"] = [-2.0, 2.0]
    return variant("paper_repaired", **changes)


@functools.lru_cache(maxsize=None)
def spec(r: int, linear: bool = False):
    return nd.load_spec(raw_spec(r, linear))


@functools.lru_cache(maxsize=None)
def design(r: int) -> nd.Design:
    return nd.Design(spec(r))


@pytest.mark.parametrize("r", R_VALUES)
def test_compensators_are_admissible(r):
    """The test data themselves: s^r D_L + N_L Hurwitz (numpy roots), deg D_ad = deg D_L,
    deg N_ad + deg T = deg D_L + r − 1 (29)."""
    N_L, D_L, N_ad, D_ad, T = LINEAR_PARTS[r]
    cl = np.polyadd(np.polymul([1.0] + [0.0] * r, D_L), N_L)
    assert np.all(np.roots(cl).real < 0)
    assert len(D_ad) == len(D_L)
    assert (len(N_ad) - 1) + (len(T) - 1) == (len(D_L) - 1) + r - 1


@pytest.mark.parametrize("linear", [False, True], ids=["nonlinear", "linear"])
@pytest.mark.parametrize("r", R_VALUES)
def test_dynamics_against_hand_written_normal_form(r, linear):
    """ż_i = z_{i+1} (i < r), ż_r = b, η̇ = f_η, y = z1, at random points, against numpy."""
    plant = spec(r, linear).plant
    assert plant.state_names == tuple(f"z{i + 1}" for i in range(r)) + ("eta",)
    b, f_eta = b_numpy(r, linear), f_eta_numpy(linear)
    rng = np.random.default_rng(r)
    for _ in range(20):
        x = rng.uniform(-1.0, 1.0, r + 1)
        u = rng.uniform(-2.0, 2.0)
        z, eta = x[:r], x[r]
        expected = np.concatenate([z[1:], [b(z, eta, u)], [f_eta(z[0], eta)]])
        xdot, y = plant.dynamics_function(x, u)
        xdot = np.array(xdot, dtype=float).ravel()
        assert xdot.shape == (r + 1,)
        np.testing.assert_allclose(xdot, expected, rtol=1e-12, atol=1e-12)
        assert float(y) == x[0]


def _poly(p) -> np.ndarray:
    return np.trim_zeros(np.array([float(c) for c in p]), "f")


@pytest.mark.parametrize("r", R_VALUES)
def test_error_dynamics_against_python_control(r):
    """G = D_L N_ad / (D_ad (s^r D_L + N_L)) (27), Ḡ = G T (31), ρ (28), p = 2 deg D_L + r."""
    N_L, D_L, N_ad, D_ad, T = LINEAR_PARTS[r]
    s = control.tf("s")
    G_ref = control.tf(D_L, 1) * control.tf(N_ad, 1) / (control.tf(D_ad, 1) * (s ** r * control.tf(D_L, 1)
                                                                               + control.tf(N_L, 1)))
    Gbar_ref = G_ref * control.tf(T, 1)
    ed = error_dynamics_from_spec(spec(r))
    assert ed.holds, ed.reason
    for tf, ref in ((ed.G, G_ref), (ed.Gbar, Gbar_ref)):
        num_ref, den_ref = (np.array(ref.num[0][0], dtype=float), np.array(ref.den[0][0], dtype=float))
        scale = den_ref[0]
        np.testing.assert_allclose(_poly(tf.num), num_ref / scale, rtol=1e-12)
        np.testing.assert_allclose(_poly(tf.den), den_ref / scale, rtol=1e-12)
        w = 1j * np.logspace(-2, 2, 9)
        np.testing.assert_allclose(np.polyval(_poly(tf.num), w) / np.polyval(_poly(tf.den), w),
                                   ref(w), rtol=1e-10)
    rho_ref = (len(G_ref.den[0][0]) - 1) - (len(G_ref.num[0][0]) - 1)
    assert ed.rho == ed.rho_formula == rho_ref == (len(D_L) - 1) + r - (len(N_ad) - 1)
    assert ed.p == 2 * (len(D_L) - 1) + r == len(Gbar_ref.den[0][0]) - 1
    assert ed.degree_rule_holds


def test_hidden_disturbance_r1_against_hand_derivative():
    """Theorem 3's d = y_d^{(r)} − 0 (yd_derivative "none") for r = 1: y_d' = y_d'(η) f_η(z1, η),
    by a central difference of the reference function, on the points the function samples."""
    from nmpnn_design.closed_loop.smallgain import hidden_disturbance

    sp = spec(1)
    ref = design_internal(sp, certify=False).reference_function
    n_random = 500
    sup, _gain = hidden_disturbance(sp, ref, n_random=n_random)
    box = sp.sets.z.product(sp.sets.eta)
    pts = np.vstack([box.grid(9), box.sample(n_random, 0)])
    h = 1e-6
    f = f_eta_numpy(False)
    vals = [abs((float(ref(eta + h)) - float(ref(eta - h))) / (2 * h) * f(z1, eta)) for z1, eta in pts]
    assert sup == pytest.approx(max(vals), rel=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("r", R_VALUES)
def test_delay_line_lengths_eq35(r):
    """ζ = [1, y(t), …, y(t − (n1−1)Td), u(t), …, u(t − (n1−r−1)Td)]: 1 + n1 + (n1 − r)."""
    ctrl = design(r).controller()
    n1 = spec(r).nn.n1
    assert ctrl.delay_line.n_zeta == 1 + n1 + (n1 - r)
    assert (ctrl.n_y_taps, ctrl.n_u_taps) == (n1 - 1, n1 - r)


@pytest.mark.slow
@pytest.mark.parametrize("r", R_VALUES)
def test_certificate_verifies(r):
    cert = design(r).certificate()
    result = nd.verify_certificate(cert)
    assert result.passed, result


@pytest.mark.slow
@pytest.mark.parametrize("r", R_VALUES)
def test_short_simulation_runs(r):
    res = nd.Design(spec(r)).simulate("L", t_final=1.0)
    assert res.status in ("ok", "diverged"), res.reason
    assert res.x.shape[1] == r + 1


@pytest.mark.slow
@pytest.mark.parametrize("r", R_VALUES)
def test_linear_plant_matches_scipy_reference(r):
    sp = spec(r, linear=True)
    sim = nd.Design(sp).simulator("delayed", SimulationOptions(rtol=1e-10, atol=1e-12))
    res = sim.run(sp.simulation.x0, "L", 1.0)
    assert res.status == "ok", res.reason
    x0 = [sp.simulation.x0[name] for name in sp.plant.state_names]
    ref = simulate_reference(sim.closed_loop, x0, "L", 1.0, rtol=1e-10, atol=1e-12, method="DOP853")
    assert res.x.shape == ref["x"].shape == (101, r + 1)
    assert np.max(np.abs(res.x - ref["x"])) < 1e-6
    assert np.max(np.abs(res.u - ref["u"])) < 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("r", R_VALUES)
def test_export_writes_the_controller_and_the_c_code_computes_it(r, tmp_path):
    """The serialized Function and the generated C (compiled, loaded with casadi.external) give the
    controller's outputs at random inputs; the tap count is eq. (35)'s."""
    d = design(r)
    d.export(tmp_path, allow_uncertified=True)      # (the r = 3, 4 plants contradict Theorem 3)
    for name in ("controller.casadi", "controller_step.casadi", "interface.json",
                 "nmpnn_controller.c", "nmpnn_controller.h", "README.md"):
        assert (tmp_path / name).stat().st_size > 0, name
    fn = ca.Function.load(str(tmp_path / "controller.casadi"))
    n1 = spec(r).nn.n1
    assert fn.size1_in("taps") == (n1 - 1) + (n1 - r)
    assert fn.size1_in("eta") == 1
    reference = d.controller().function
    rng = np.random.default_rng(r)
    args = [0.01 * rng.standard_normal(reference.size_in(i)) for i in range(reference.n_in())]
    expected = [np.array(v) for v in reference(*args)]
    for got in (fn(*args),) + ((_compiled(tmp_path)(*args),) if shutil.which("gcc") else ()):
        for e, g in zip(expected, got):
            np.testing.assert_allclose(np.array(g), e, rtol=1e-12, atol=1e-12)


def _compiled(directory) -> ca.Function:
    lib = directory / "libcontroller.so"
    proc = subprocess.run(["gcc", "-O0", "-shared", "-fPIC", str(directory / "nmpnn_controller.c"), "-o", str(lib),
                           "-lm"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return ca.external("controller", str(lib))


@pytest.mark.slow
@pytest.mark.parametrize("r", R_VALUES)
def test_fig2_plots_any_relative_degree(r):
    """Fig. 2 of a short run of every law: the output panel shows y = z1, the internal-state panel η, the
    input panel u, whatever r."""
    from nmpnn_design.closed_loop.plots import plot_fig2

    d = design(r)
    results = {law: d.simulate(law, t_final=0.3) for law in ("L", "L+ad", "L+ad-R")}
    fig = plot_fig2(results)
    y_panel, eta_panel = fig.axes[0], fig.axes[1]
    for line, res in zip(y_panel.lines, results.values()):
        np.testing.assert_array_equal(line.get_ydata(), res.y)
    np.testing.assert_array_equal(eta_panel.lines[0].get_ydata(), results["L"].eta[:, 0])
