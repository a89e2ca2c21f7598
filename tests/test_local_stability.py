"""Local stability of the sampled-data loop (nmpnn_design.closed_loop.local_stability, docs/local-stability.md).

References, all independent of the module:

* the stand-in linear controller of ``helpers`` (its taps feed back through u_ad): the one-period
  transition matrix written out by hand from the gains (plant, compensator, ZOH taps, shift) and
  ``scipy.linalg.expm``; a gain choice that destabilises it is a "fails" case;
* the paper's controller with law L on a linear plant: the spectrum derived from the controller's
  equations: e^{Td·eig(A_cl)} of plant + N_L/D_L (python-control ``tf2ss``), e^{Td·roots D_ad}
  of the (dead-end) error filter, e^{Td·roots T} for every T⁻¹ channel, 1 for every frozen
  weight and φ, 0 for the taps (a shift register);
* long simulations (``Simulator.run``) from the equilibrium plus a small perturbation: they
  converge where the verdict is "stable" and grow at the predicted rate log|λ|/Td where it is
  "unstable" (the relative-degree-3 plant of issue 12);
* the manifold of fixed points counted by hand: m + n_ζ·m + 1 weights and φ, minus the one
  constraint u_ad(W) = v* when adaptation is on;
* a plant with no equilibrium (b ≥ 1 whenever z2 = 0): a result, not an exception.
"""

from __future__ import annotations

import functools
import json

import casadi as ca
import control
import numpy as np
import pytest
import scipy.linalg
from helpers import LinearGains, design, linear_controller, linear_plant, variant
from scipy.optimize import linear_sum_assignment

import nmpnn_design as nd
from nmpnn_design.closed_loop.local_stability import local_stability, local_stability_of_design, state_labels
from nmpnn_design.closed_loop.options import SimulationOptions
from nmpnn_design.closed_loop.simulate import Simulator
from nmpnn_design.model.plant import NormalFormPlant, NormalFormSymbols

TIGHT = SimulationOptions(rtol=1e-10, atol=1e-12)


def matched_distance(a, b) -> float:
    """Largest distance of the best one-to-one matching of two multisets of complex numbers."""
    a, b = np.asarray(a, complex), np.asarray(b, complex)
    assert a.size == b.size
    cost = np.abs(a[:, None] - b[None, :])
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].max())


# ---------------------------------------------------------------------------------------
# (a) hand-derived transition matrices
# ---------------------------------------------------------------------------------------
def stand_in_transition(gains: LinearGains, law, Td, mode="delayed") -> np.ndarray:
    """M of the stand-in loop (helpers.linear_controller, n1 = 3, r = 2) by hand.

    X = (z1, z2, η, q), taps T = (y(t_{k-1}), y(t_{k-2}), u(t_k^-)).  On [t_k, t_{k+1}):
    u = −(k_y z1 + k_q q + k_η η) + a_ad (c0 T0 + c1 T1 + c2 T2 + κ u(t)) − a_R ρ z1 with
    u(t) = T2 (delayed) or u itself (implicit: divide by 1 − a_ad κ), so Ẋ = A X + B T with
    ż2 = a0 z1 + a1 z2 + c η + u, η̇ = F η + g z1, q̇ = z1 − λ q (helpers.PLANT).
    [[E, Γ], [0, I]] = expm([[A, B], [0, 0]] Td); T0⁺ = z1(t_k), T1⁺ = T0, T2⁺ = u(t_{k+1}^-).
    """
    p = dict(a0=-1.0, a1=-3.0, c=0.4, F=0.8, g=1.0)
    a_ad, a_R = law
    K_X = np.array([-gains.k_y - a_R * gains.rho, 0.0, -gains.k_eta, -gains.k_q])
    K_T = a_ad * np.array([gains.c[0], gains.c[1], gains.c[2]])
    if mode == "delayed":
        K_T[2] += a_ad * gains.kappa
    else:
        K_X, K_T = K_X / (1 - a_ad * gains.kappa), K_T / (1 - a_ad * gains.kappa)
    A = np.array([[0.0, 1.0, 0.0, 0.0],
                  [p["a0"], p["a1"], p["c"], 0.0],
                  [p["g"], 0.0, p["F"], 0.0],
                  [1.0, 0.0, 0.0, -gains.lam]])
    e2 = np.array([0.0, 1.0, 0.0, 0.0])
    A = A + np.outer(e2, K_X)
    B = np.outer(e2, K_T)
    big = np.zeros((7, 7))
    big[:4, :4], big[:4, 4:] = A * Td, B * Td
    E = scipy.linalg.expm(big)
    M = np.zeros((7, 7))
    M[:4] = E[:4]
    M[4, 0] = 1.0
    M[5, 4] = 1.0
    M[6] = K_X @ E[:4] + np.concatenate([np.zeros(4), K_T])
    return M


@pytest.mark.parametrize("mode", ["delayed", "implicit"])
@pytest.mark.parametrize("law", ["L", "L+ad", "L+ad-R"])
def test_stand_in_loop_against_hand_derived_transition_matrix(law, mode):
    """Taps feed back through u_ad: the module's spectrum equals the hand-built ZOH matrix's;
    the equilibrium is the origin with u* = 0 and there are no manifold directions."""
    gains = LinearGains()
    sim = Simulator(linear_plant(), linear_controller(mode, Td=0.05, gains=gains), TIGHT)
    res = local_stability(sim, law)
    assert res.mode == mode
    vec = sim.closed_loop.laws[law]
    expected = np.linalg.eigvals(stand_in_transition(gains, vec, 0.05, mode))
    assert matched_distance(res.eigenvalues, expected) < 1e-8
    assert res.equilibrium["u"] == pytest.approx(0.0, abs=1e-12)
    assert res.manifold_dimension == 0 and res.frozen_states == 0
    rho = float(np.max(np.abs(expected)))
    assert res.transverse_spectral_radius == pytest.approx(rho, abs=1e-9)
    assert res.holds is (rho < 1)


def test_stand_in_loop_unstable_gain_fails_with_the_eigenvalue():
    """k_y = −2 (positive feedback on y): the hand matrix has |λ| > 1 and the module says
    "fails" with that eigenvalue, its continuous rate and a mode named by state."""
    gains = LinearGains(k_y=-2.0)
    sim = Simulator(linear_plant(), linear_controller("delayed", Td=0.05, gains=gains), TIGHT)
    res = local_stability(sim, "L")
    expected = np.linalg.eigvals(stand_in_transition(gains, (0.0, 0.0), 0.05))
    worst = expected[np.argmax(np.abs(expected))]
    assert abs(worst) > 1
    assert res.holds is False and res.method == "numeric"
    lam = complex(*res.witness["eigenvalue"])
    assert abs(lam - worst) < 1e-8 or abs(lam - worst.conjugate()) < 1e-8
    assert res.witness["rate"] == pytest.approx(np.log(abs(worst)) / 0.05, rel=1e-8)
    assert set(res.witness["mode"]) <= set(res.state_names)
    assert "unstable" in res.reason
    d = json.loads(json.dumps(res.to_dict()))
    assert d["holds"] is False and d["eigenvalues"][0] == [res.eigenvalues[0].real,
                                                          res.eigenvalues[0].imag]
    assert d["witness"]["eigenvalue"] == res.witness["eigenvalue"] and "fixed_point" not in d


def test_equilibrium_is_found_not_assumed():
    """b = ... + u − 1 on the stand-in plant: the equilibrium has u* ≠ 0 (b(0, 0, u*) = 0 gives
    u* = 1 at the origin; the stand-in's u_L = −k·x then needs x* ≠ 0): hand-solved linear
    equations."""
    s = NormalFormSymbols(2, 1)
    b = -1.0 * s.z[0] - 3.0 * s.z[1] + 0.4 * s.eta[0] + s.u - 1.0
    plant = NormalFormPlant.from_linear_part(s, b, [[0.8]], [1.0], [0.0])
    gains = LinearGains()
    sim = Simulator(plant, linear_controller("delayed", Td=0.05, gains=gains), TIGHT)
    res = local_stability(sim, "L")
    # z2 = 0; −z1 + 0.4 η + u = 1; η̇ = 0.8 η + z1 = 0; q = z1/λ; u = −(k_y z1 + k_q q + k_η η)
    G = gains
    A = np.array([[-1.0, 0.4, 1.0], [1.0, 0.8, 0.0],
                  [G.k_y + G.k_q / G.lam, G.k_eta, 1.0]])
    z1, eta, u = np.linalg.solve(A, [1.0, 0.0, 0.0])
    assert res.equilibrium["z1"] == pytest.approx(z1, abs=1e-10)
    assert res.equilibrium["eta"] == pytest.approx(eta, abs=1e-10)
    assert res.equilibrium["u"] == pytest.approx(u, abs=1e-10) and abs(u) > 0.1
    assert res.residual < 1e-10


def test_no_equilibrium_is_a_result():
    """b = z2 + 2 + tanh(u) ≥ 1 whenever z2 = 0: no equilibrium exists; undecided, with the
    reason, no exception."""
    s = NormalFormSymbols(2, 1)
    plant = NormalFormPlant.from_linear_part(s, s.z[1] + 2 + ca.tanh(s.u), [[0.8]], [1.0], [0.0])
    sim = Simulator(plant, linear_controller("delayed", Td=0.05), TIGHT)
    res = local_stability(sim, "L", max_iter=20)
    assert res.holds is None
    assert res.reason.startswith("no equilibrium found")
    assert res.equilibrium is None and res.eigenvalues.size == 0
    assert res.to_dict()["eigenvalues"] == []


def test_bad_input_names_the_parameter():
    sim = Simulator(linear_plant(), linear_controller("delayed", Td=0.05), TIGHT)
    with pytest.raises(nd.InputError, match="tol"):
        local_stability(sim, "L", tol=-1.0)
    with pytest.raises(nd.InputError, match="pin"):
        local_stability(sim, "L", pin=("nope",))
    with pytest.raises(nd.InputError, match="simulator"):
        local_stability(object(), "L")
    with pytest.raises(nd.InputError, match="law"):
        local_stability(sim, "L+R")


def test_state_labels_name_the_controller_layout():
    sim = Simulator(linear_plant(), linear_controller("delayed", Td=0.05), TIGHT)
    assert state_labels(sim.closed_loop, {"q": slice(0, 1)}) == \
        ("z1", "z2", "eta", "q", "y_tap_1", "y_tap_2", "u_tap_1")


# ---------------------------------------------------------------------------------------
# the paper's controller
# ---------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def linear_design() -> nd.Design:
    """paper_repaired with a linear plant: b = −z1 − 3 z2 + 0.4 η + u, f_η = z1 − 0.5 η."""
    return nd.Design(nd.load_spec(variant("paper_repaired", **{
        "plant.b": "-1.0*z1 + -3.0*z2 + 0.4*eta + u", "plant.f_eta": ["z1 - 0.5*eta"]})))


#: The relative-degree-3 plant of issue 12: every paper claim holds, yet the loop diverges.
RD3 = {"plant.relative_degree": 3, "plant.b": "z2 + z3 + eta + (2 + tanh(z1))*u",
       "plant.f_eta": ["-z1 + 0.3*eta + 0.2*z1*eta"], "model.bhat": "2*u",
       "model.bhat_inverse": "v/2", "internal.k": [1.5], "nn.n1": 4,
       "sets.z1": [-0.5, 0.5], "sets.z2": [-2.0, 2.0], "sets.z3": [-2.0, 2.0],
       "sets.eta": [-0.5, 0.5], "simulation.x0": {"z1": 0.0, "z2": 0.0, "z3": 0.0, "eta": 0.0},
       "error_dynamics.N_L": [10.0, 5.0, 1.0], "error_dynamics.D_L": [1.0, 5.0, 10.0],
       "error_dynamics.N_ad": [50.0, 300.0, 300.0], "error_dynamics.D_ad": [1.0, 30.0, 200.0],
       "error_dynamics.T": [0.25, 1.0, 1.0]}


@functools.lru_cache(maxsize=None)
def rd3_design() -> nd.Design:
    return nd.Design(nd.load_spec(variant("paper_repaired", **RD3)))


@functools.lru_cache(maxsize=None)
def verdict(which: str, law: str):
    return local_stability_of_design({"linear": linear_design, "rd3": rd3_design}[which](), law)


@pytest.mark.slow
def test_law_L_on_a_linear_plant_against_the_derived_spectrum():
    """Law L, linear plant: v = u_L = (N_L/D_L) e, e = K η − z1 (y_d linear, K = y_d(1)), u = v;
    the NN, the T⁻¹ filters and G_ad are dead ends, the weights frozen, the taps a shift
    register.  Spectrum e^{Td eig A_cl} ∪ e^{Td roots D_ad} ∪ e^{Td root T}×161 ∪ 1×161 ∪ 0×5."""
    d = linear_design()
    spec, ctrl = d.spec, d.controller()
    K = float(d.internal.reference_function(1.0))
    assert float(d.internal.reference_function(-0.5)) == pytest.approx(-0.5 * K, rel=1e-12)
    Ap = np.array([[0.0, 1.0, 0.0], [-1.0, -3.0, 0.4], [1.0, 0.0, -0.5]])
    Bp = np.array([[0.0], [1.0], [0.0]])
    Ce = np.array([[-1.0, 0.0, K]])
    Ac, Bc, Cc, Dc = (np.asarray(m, float) for m in control.ssdata(
        control.tf2ss(spec.linear.N_L, spec.linear.D_L)))
    A_cl = np.block([[Ap + Bp @ Dc @ Ce, Bp @ Cc], [Bc @ Ce, Ac]])
    Td, m, n_zeta = ctrl.Td, ctrl.mlp.m, ctrl.n_zeta
    channels = m + n_zeta * m + 1                  # ψ_f, Ψ_f, T⁻¹g; also w, V, φ
    (t_root,) = np.roots(spec.linear.T)            # T = 0.5 s + 1
    expected = np.concatenate([
        np.exp(Td * np.linalg.eigvals(A_cl)), np.exp(Td * np.roots(spec.linear.D_ad)),
        np.full(channels, np.exp(Td * t_root)), np.ones(channels),
        np.zeros(ctrl.n_taps)])
    res = verdict("linear", "L")
    # the taps form nilpotent Jordan chains (length 3): their eigenvalues scatter like eps^(1/3)
    assert matched_distance(res.eigenvalues, expected) < 1e-4
    nonzero = np.abs(res.eigenvalues) > 1e-3
    assert matched_distance(np.sort_complex(res.eigenvalues[nonzero]),
                            np.sort_complex(expected[np.abs(expected) > 1e-3])) < 1e-8
    stable = bool(np.all(np.linalg.eigvals(A_cl).real < 0))
    assert stable and res.holds is True
    assert res.manifold_dimension == res.frozen_states == channels
    assert res.transverse_spectral_radius == pytest.approx(
        max(np.max(np.abs(np.exp(Td * np.linalg.eigvals(A_cl)))), np.exp(Td * t_root)), abs=1e-9)


@pytest.mark.slow
def test_stable_verdict_agrees_with_a_long_simulation():
    """Linear plant, law L: "stable"; a 20 s run from the equilibrium plus 0.01 in z1 and η
    returns to it at the rate of the transverse spectral radius (bound e^{rate·t} × 20)."""
    res = verdict("linear", "L")
    assert res.holds is True, res.reason
    sim = linear_design().simulator(None, TIGHT)
    cl = sim.closed_loop
    S = res.fixed_point
    run = sim.run(S[:cl.n_x] + np.array([0.01, 0.0, 0.01]), "L", 20.0,
                  xc0=S[cl.n_x:cl.n_x + cl.n_xc])
    assert run.ok
    rate = np.log(res.transverse_spectral_radius) / res.Td
    deviation = np.max(np.abs(run.x - S[:cl.n_x]), axis=1)
    late = run.t > 10
    assert np.all(deviation[late] <= 20 * 0.01 * np.exp(rate * run.t[late]))
    assert deviation[-1] < 0.05 * deviation[0]


@pytest.mark.slow
def test_slow_adaptation_mode_is_resolved():
    """Linear plant, law L+ad, equilibrium at the origin: ζ* = (1, 0, …, 0), so only the bias
    row of V moves u_ad and the adaptation mode transverse to the manifold has |λ| = 1 − 7.2e-8
    (a time constant of 1.6 days).  The AD and expm spectra agree on it far below that
    distance, so it is decided: stable, k = 160 (one constraint u_ad(W) = v* on 161)."""
    res = verdict("linear", "L+ad")
    assert res.holds is True, res.reason
    assert 1 - 1e-6 < res.transverse_spectral_radius < 1 - 1e-8
    assert res.manifold_dimension == 160 and res.manifold_check["passed"]
    slow = res.eigenvalues[np.argmin(np.abs(np.abs(res.eigenvalues) - res.transverse_spectral_radius))]
    reference = np.linalg.eigvals(_expm_matrix(linear_design(), res))
    assert np.min(np.abs(reference - slow)) < 1e-8


def _expm_matrix(d, res) -> np.ndarray:
    from nmpnn_design.closed_loop.equilibrium import equations_of

    sim = d.simulator(None, TIGHT)
    return equations_of(sim).expm_transition(res.fixed_point, res.equilibrium["u"],
                                      sim.closed_loop.laws[res.law], res.Td)[0]


@pytest.mark.slow
@pytest.mark.parametrize("law", ["L", "L+ad", "L+ad-R"])
def test_relative_degree_3_plant_is_unstable(law):
    """Issue 12: every paper claim holds on this plant, yet the runs diverge.  The verdict is
    "fails" for every law with the same oscillatory mode (|λ| = 1.01088 at Td = 0.01: 1.08 /s,
    0.84 rad/s) in z3, z2, z1 and the taps; the equilibrium is the origin with u* = 0."""
    res = verdict("rd3", law)
    assert res.holds is False, res.reason
    assert abs(res.equilibrium["u"]) < 1e-10 and abs(res.equilibrium["y"]) < 1e-10
    assert res.witness["rate"] == pytest.approx(1.082, abs=2e-3)
    assert abs(res.witness["frequency"]) == pytest.approx(0.839, abs=2e-3)
    assert {"z1", "z2", "z3"} <= set(res.witness["mode"])
    assert res.jacobian_mismatch < 1e-8 and res.spectrum_mismatch < 1e-6


@pytest.mark.slow
def test_unstable_mode_grows_at_the_predicted_rate_in_a_long_simulation():
    """L+ad from S* + 1e-6·Re(mode): |y| grows by e^{rate·Δt} between the windows [4, 8] s and
    [12, 16] s (rate = log|λ|/Td of the witness), within 10 %."""
    res = verdict("rd3", "L+ad")
    sim = rd3_design().simulator(None, TIGHT)
    cl = sim.closed_loop
    M_mode = _mode_vector(sim, res)
    S = res.fixed_point + 1e-6 * M_mode / np.max(np.abs(M_mode[:cl.n_x]))
    run = sim.run(S[:cl.n_x], "L+ad", 16.0, xc0=S[cl.n_x:cl.n_x + cl.n_xc])
    assert run.ok
    early = np.max(np.abs(run.y[(run.t >= 4) & (run.t < 8)]))
    late = np.max(np.abs(run.y[(run.t >= 12) & (run.t < 16)]))
    observed = np.log(late / early) / 8.0
    assert observed == pytest.approx(res.witness["rate"], rel=0.1)


def _mode_vector(sim, res) -> np.ndarray:
    """Re of the eigenvector of the witness eigenvalue (the full vector, by inverse iteration
    on the transition matrix that the result's eigenvalues come from)."""
    from nmpnn_design.closed_loop.equilibrium import equations_of

    M = equations_of(sim).jacobian(res.fixed_point, sim.closed_loop.laws[res.law]).full()
    lam = complex(*res.witness["eigenvalue"])
    v = np.linalg.solve(M - (lam + 1e-9) * np.eye(M.shape[0]), np.ones(M.shape[0]))
    return np.real(v / v[np.argmax(np.abs(v))])


@pytest.mark.slow
def test_manifold_of_fixed_points_with_adaptation():
    """L+ad on the rd3 plant: k = m + n_ζ m + 1 − 1 = 140 (w, V, φ free, one constraint
    u_ad(W) = v*), confirmed by the re-solve test (distance O(ε²)); law L: k = 141 = the frozen
    weights and φ, and nothing else (the leaky D_L makes no integrator direction)."""
    ctrl = rd3_design().controller()
    free = ctrl.mlp.m + ctrl.n_zeta * ctrl.mlp.m + 1
    adaptive, frozen = verdict("rd3", "L+ad"), verdict("rd3", "L")
    assert adaptive.manifold_dimension == free - 1
    assert adaptive.manifold_check["passed"] and adaptive.manifold_check["order"] > 1.8
    assert frozen.manifold_dimension == frozen.frozen_states == free
    assert frozen.manifold_check["passed"]


# ---------------------------------------------------------------------------------------
# (c) the equilibrium found robustly, and the manifold of equilibria from the equations
# ---------------------------------------------------------------------------------------
def _plant_origin_input(spec):
    """u0 with b(0, 0, u0) = 0 by scipy's brentq on the spec's U (None when b(0, 0, ·) has no sign change
    there, ``"any"`` when it vanishes on U), and whether f_η(0, 0) = 0: the origin is then an exact equilibrium of the plant, found here
    without the toolbox's rootfinder."""
    from scipy.optimize import brentq

    plant = spec.plant
    z0, eta0 = np.zeros(plant.r), np.zeros(plant.n - plant.r)
    lo, hi = spec.sets.u.lower[0], spec.sets.u.upper[0]
    b = lambda u: float(plant.b_function(z0, eta0, u))                      # noqa: E731
    f_eta = np.asarray(plant.f_eta_function(0.0, eta0)).ravel()
    if all(b(u) == 0 for u in np.linspace(lo, hi, 11)):
        return "any", bool(np.all(f_eta == 0))       # paper_affine: b(0, 0, u) = u − u, the printed typo
    if np.sign(b(lo)) == np.sign(b(hi)):
        return None, False
    return brentq(b, lo, hi, xtol=1e-15, rtol=1e-15), bool(np.all(f_eta == 0))


@pytest.mark.slow
@pytest.mark.parametrize("name", nd.EXAMPLES)
def test_every_built_in_plant_has_its_equilibrium_found(name):
    """Item 1 of issue 23: the origin of every built-in plant is an exact equilibrium (u0 from brentq, f_η(0, 0) = 0);
    the loop's equilibrium under the paper's law is found there, x* = 0 and u* = u0, accepted by the scaled residual
    and confirmed by the one-period map — including relative_degree_4, where the scaled Gauss–Newton alone stalls at a
    scaled residual of 1.5e-10 and the committed v5 certificate said "no equilibrium"."""
    from nmpnn_design.closed_loop.equilibrium import SCALED_RESIDUAL_LIMIT

    res = design(name).local_stability
    u0, origin = _plant_origin_input(design(name).spec)
    assert u0 is not None and origin, "every built-in plant has its origin as an equilibrium"
    assert res.equilibrium is not None, res.reason
    assert res.scaled_residual <= SCALED_RESIDUAL_LIMIT and res.residual <= 1e-12
    x_star = np.array([res.equilibrium[n] for n in design(name).spec.plant.state_names])
    assert np.max(np.abs(x_star)) < 1e-9
    assert u0 == "any" or res.equilibrium["u"] == pytest.approx(u0, abs=1e-9)
    assert res.holds is not None, res.reason           # decided on every built-in plant


def test_polish_finishes_where_gauss_newton_stalls():
    """relative_degree_4: the scaled Gauss–Newton's line search stalls at a scaled residual of 1.5e-10 (a slow
    transverse direction: the step that removes it is 10⁵ times larger); the Newton polish reaches rounding."""
    from nmpnn_design.claims.theorem3 import STABILITY_OPTIONS
    from nmpnn_design.closed_loop import equilibrium as eq

    d = design("relative_degree_4")
    sim = d.simulator(options=STABILITY_OPTIONS)
    equations, law = eq.equations_of(sim), sim.closed_loop.laws["L+ad-R"]
    names = state_labels(sim.closed_loop, d.controller().state_layout)
    Z0 = eq.nominal_start(equations, law)
    pinned = equations.frozen(Z0, law) | np.isin(np.array(names), ["phi"])
    free = np.append(~pinned, True)
    Z, _, stop = eq._gauss_newton(equations, Z0.copy(), law, free, 60, 1e4)
    assert stop == "the line search stalled" and eq.scaled_residual(*equations.evaluate(Z, law), Z) > 1e-11
    root = eq.solve_equilibrium(equations, Z0, law, max_iter=60, bound=1e4, pinned=pinned)
    assert root.converged and root.scaled_residual < 1e-15


def test_no_equilibrium_reports_the_landscape_of_the_box():
    """b = z2 + 2 + tanh(u) ≥ 1 whenever z2 = 0: no root anywhere; from the box's centre and its 8 corners the
    rootfinder ends with scaled residuals bounded away from 0, and the reason says so."""
    s = NormalFormSymbols(2, 1)
    plant = NormalFormPlant.from_linear_part(s, s.z[1] + 2 + ca.tanh(s.u), [[0.8]], [1.0], [0.0])
    sim = Simulator(plant, linear_controller("delayed", Td=0.05), TIGHT)
    box = [[-0.5, 0.5], [-1.0, 1.0], [-0.5, 0.5]]
    res = local_stability(sim, "L", max_iter=20, box=box)
    assert res.holds is None and res.equilibrium is None
    assert len(res.landscape) == 9 and not any(entry["converged"] for entry in res.landscape)
    assert min(entry["scaled_residual"] for entry in res.landscape) > 1e-3
    assert "none converged" in res.reason and "least scaled residual" in res.reason
    assert json.loads(json.dumps(res.to_dict()))["landscape"][0]["start"] == res.landscape[0]["start"]
    with pytest.raises(nd.InputError, match="box"):
        local_stability(sim, "L", box=[[1.0, 0.0], [0, 1], [0, 1]])


@pytest.mark.slow
def test_manifold_is_the_null_space_of_the_equations_not_eigenvalues_near_one():
    """Item 2: van_de_vusse has a transverse eigenvalue 1 − 4.7e-8 (the adaptation's own mode along the normal of
    u_ad(W) = v*).  An analysis that counts eigenvalues near 1 may take it for a manifold direction (an independent
    one did, and reported 0.99754); the equations say it is not: the algebraic Jacobian's singular value along it is
    1.8e-8 of the largest (``transverse_singular_value``), 10⁹ times the null ones, and re-solving from S* + εv along it moves the point O(ε) (a
    transverse direction), while along the tangent space O(ε²)."""
    from nmpnn_design.claims.theorem3 import STABILITY_OPTIONS
    from nmpnn_design.closed_loop import equilibrium as eq

    d = design("van_de_vusse")
    res = d.local_stability
    assert res.holds is True and 1 - 1e-7 < res.transverse_spectral_radius < 1 - 1e-8
    assert 1e-9 < res.transverse_singular_value < 1e-7 and res.invariance < 1e-10      # 1e8 times the null ones
    sim = d.simulator(options=STABILITY_OPTIONS)
    equations, law = eq.equations_of(sim), sim.closed_loop.laws["L+ad-R"]
    Z = np.append(res.fixed_point, res.equilibrium["u"])
    tangent = eq.tangent_space(equations.evaluate(Z, law)[1])
    assert tangent.dimension == res.manifold_dimension
    M = equations.jacobian(res.fixed_point, law).full()
    lam, vec = np.linalg.eig(tangent.complement.T @ M @ tangent.complement)
    slow = tangent.complement @ vec[:, np.argmax(np.abs(lam))].real
    slow /= np.linalg.norm(slow)
    names = res.state_names
    weights = [i for i, n in enumerate(names) if n.startswith(("w[", "V["))]
    assert np.linalg.norm(slow[weights]) > 0.9                  # a direction in weight space
    pinned = equations.frozen(Z, law) | np.isin(np.array(names), ["phi"])

    def distance(v, eps):
        start = Z.copy()
        start[:-1] += eps * v
        start[-1] = equations.consistent_u(start, law)
        root = eq.solve_equilibrium(equations, start, law, max_iter=60, bound=1e4, pinned=pinned)
        assert root.converged
        return np.linalg.norm(root.Z[:-1] - start[:-1])
    for eps in (1e-4, 1e-5, 1e-6):
        assert distance(slow, eps) >= 0.9 * eps           # moved back by the whole offset: O(ε), not on the manifold
    along = tangent.basis @ np.random.default_rng(1).standard_normal(tangent.dimension)
    along /= np.linalg.norm(along)
    assert distance(along, 1e-4) < 1e-7                 # O(ε²) along the tangent space
