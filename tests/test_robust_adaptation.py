"""Robust adaptive laws beyond the paper (issue 23 item 5; docs/robust-adaptation.md).

References: each law written out by hand on chosen values (σ- and e-modification: (47) minus the leakage;
the smooth projection: untouched inside 0.9 M, the outward part removed on ‖θ‖ = M, half of it half-way
through the layer; the dead zone: ẽ − clip(ẽ, −δ, δ)); the spec's validation naming the parameter; the controller
Function's weight derivatives against (47) minus the leakage; long runs of paper_repaired (drifting under (47),
every parameter settled under σ = 5); the certificate's hypothesis failing with the constants as witness."""

import casadi as ca
import numpy as np
import pytest
from helpers import variant

import nmpnn_design as nd
from nmpnn_design.controller.nn import PROJECTION_LAYER, RobustAdaptation, adaptation_laws
from nmpnn_design.core.errors import InputError, SpecError
from nmpnn_design.model.spec import NNSpec

GAMMA = dict(gamma_w=0.1, gamma_v=0.2, gamma_phi=0.05)


def laws(robust, e, theta, theta0, psi=(0.3, -0.4), Psi=(0.1, 0.2, -0.3, 0.4), g=2.0, a=(1.0, 1.0)):
    """(ẇ, V̇, φ̇) of :func:`adaptation_laws` at numbers (w, vec V, φ = theta; their initial values theta0)."""
    e_s = ca.SX.sym("e")
    w, V, phi = ca.SX.sym("w", 2), ca.SX.sym("V", 4), ca.SX.sym("phi")
    out = adaptation_laws(e_s, ca.DM(psi), ca.DM(Psi), g, **GAMMA, a_ad=a[0], a_R=a[1], robust=robust,
                          state=(w, V, phi), anchor=tuple(ca.DM(np.atleast_1d(t)) for t in theta0))
    f = ca.Function("laws", [e_s, w, V, phi], list(out))
    return [np.asarray(v.full()).ravel() for v in f(e, *theta)]


THETA = (np.array([0.5, -0.2]), np.array([0.1, 0.0, 0.3, -0.1]), 0.7)
THETA0 = (np.array([0.1, 0.1]), np.array([0.0, 0.0, 0.0, 0.0]), 0.0)


def paper_rates(e):
    return [GAMMA["gamma_w"] * e * np.array([0.3, -0.4]), GAMMA["gamma_v"] * e * np.array([0.1, 0.2, -0.3, 0.4]),
            np.array([GAMMA["gamma_phi"] * abs(e) * 2.0])]


def test_sigma_and_e_modification_are_47_minus_their_leakage():
    e = 0.2
    for robust, k in ((RobustAdaptation(NNSpec(robust="sigma", sigma=0.5)), 0.5), (RobustAdaptation(NNSpec(robust="e-mod", nu=3.0)), 3.0 * e)):
        got = laws(robust, e, THETA, THETA0)
        for rate, value, start, base, gamma in zip(got, THETA, THETA0, paper_rates(e), GAMMA.values()):
            np.testing.assert_allclose(rate, base - gamma * k * (np.atleast_1d(value) - np.atleast_1d(start)),
                                       rtol=1e-14, atol=1e-15)
    for rate, base in zip(laws(RobustAdaptation(), e, THETA, THETA0), paper_rates(e)):   # "none" is (47)
        np.testing.assert_allclose(rate, base, rtol=1e-14)
    frozen = laws(RobustAdaptation(NNSpec(robust="sigma", sigma=0.5)), e, THETA, THETA0, a=(0.0, 0.0))  # law L freezes all
    assert all(np.all(r == 0) for r in frozen)


def test_projection_removes_the_outward_part_on_the_boundary_layer_only():
    robust = RobustAdaptation(NNSpec(robust="projection", bound_w=1.0, bound_V=1.0, bound_phi=1.0))
    e = 0.5
    w_rate = paper_rates(e)[0]
    inside = laws(robust, e, (np.array([0.5, 0.0]), THETA[1], 0.3), THETA0)[0]
    np.testing.assert_allclose(inside, w_rate, rtol=1e-14)                       # ‖w‖ = 0.5 < 0.9: (47)
    w = np.array([1.0, 0.0])                                                      # on the bound: tangential only
    on = laws(robust, e, (w, THETA[1], 0.3), THETA0)[0]
    np.testing.assert_allclose(on, w_rate - max(w @ w_rate, 0) * w, atol=1e-15)
    assert on @ w <= 1e-15
    r = np.sqrt((PROJECTION_LAYER ** 2 + 1.0) / 2)                                # c = 1/2 half-way (in ‖w‖²)
    half = laws(robust, e, (np.array([r, 0.0]), THETA[1], 0.3), THETA0)[0]
    np.testing.assert_allclose(half, w_rate - 0.5 * max(w_rate[0], 0) * np.array([1.0, 0.0]), atol=1e-15)
    inward = laws(robust, -e, (w, THETA[1], 0.3), THETA0)[0]                      # inward: untouched
    np.testing.assert_allclose(inward, paper_rates(-e)[0], rtol=1e-14)
    phi_rate = paper_rates(e)[2]
    assert laws(robust, e, (THETA[0], THETA[1], 1.0), THETA0)[2] == pytest.approx(0.0, abs=1e-15)
    assert laws(robust, e, (THETA[0], THETA[1], 0.5), THETA0)[2] == pytest.approx(phi_rate[0], rel=1e-14)


def test_the_dead_zone_adapts_on_the_error_beyond_it():
    robust = RobustAdaptation(NNSpec(dead_zone=0.1))
    assert all(np.all(r == 0) for r in laws(robust, 0.08, THETA, THETA0))
    for rate, base in zip(laws(robust, 0.25, THETA, THETA0), paper_rates(0.15)):
        np.testing.assert_allclose(rate, base, rtol=1e-12)
    for rate, base in zip(laws(robust, -0.25, THETA, THETA0), paper_rates(-0.15)):
        np.testing.assert_allclose(rate, base, rtol=1e-12)
    assert not robust.is_paper and RobustAdaptation().is_paper


@pytest.mark.parametrize("changes, parameter", [
    ({"nn.robust": "leaky"}, "nn.robust"),
    ({"nn.robust": "sigma"}, "nn.sigma"),                                 # its constant is needed
    ({"nn.robust": "sigma", "nn.sigma": 1.0, "nn.nu": 2.0}, "nn.nu"),     # another law's constant is refused
    ({"nn.robust": "projection", "nn.bound_w": 1.0, "nn.bound_V": 1.0}, "nn.bound_phi"),
    ({"nn.dead_zone": -0.1}, "nn.dead_zone"),
    ({"nn.sigma": 0.5}, "nn.sigma"),                                      # robust = "none" takes no σ
])
def test_the_spec_refuses_a_robust_law_without_its_constants_or_with_foreign_ones(changes, parameter):
    with pytest.raises(SpecError) as raised:
        nd.load_spec(variant("paper_repaired", **changes))
    assert raised.value.parameter == parameter


def test_a_projection_must_start_inside_its_layer():
    spec = nd.load_spec(variant("paper_repaired", **{"nn.robust": "projection", "nn.bound_w": 0.01,
                                                     "nn.bound_V": 5.0, "nn.bound_phi": 1.0}))
    with pytest.raises(InputError, match="bound_w"):
        nd.Design(spec).controller()


def test_the_controller_function_carries_the_leakage():
    """The assembled controller's ẇ, V̇ and φ̇ with σ-modification are those of (47) minus γσ(θ − θ0), at a random
    controller state (the same spec otherwise)."""
    plain = nd.Design("paper_repaired").controller()
    leaky = nd.Design(nd.load_spec(variant("paper_repaired", **{"nn.robust": "sigma", "nn.sigma": 2.0}))).controller()
    rng = np.random.default_rng(3)
    xc = rng.uniform(-0.5, 0.5, plain.n_xc)
    args = [xc, 0.1, np.array([0.05]), rng.uniform(-0.1, 0.1, plain.n_taps), 0.2, [1.0, 1.0]]
    difference = np.asarray(leaky.function(*args)[0]).ravel() - np.asarray(plain.function(*args)[0]).ravel()
    start = np.asarray(plain.initial_state_function(0.0, np.zeros(plain.n_taps), 0.0)).ravel()   # w0, V0, φ0
    nn = nd.Design("paper_repaired").spec.nn
    layout = plain.state_layout
    for name, gamma in (("w", nn.gamma_w), ("V", nn.gamma_v), ("phi", nn.gamma_phi)):
        block = layout[name]
        np.testing.assert_allclose(difference[block], -gamma * 2.0 * (xc[block] - start[block]), rtol=1e-9, atol=1e-12)
    others = np.ones(plain.n_xc, bool)
    for name in ("w", "V", "phi"):
        others[layout[name]] = False
    assert np.all(difference[others] == 0)


@pytest.mark.slow
def test_sigma_modification_removes_paper_repaireds_drift_at_the_cost_of_a_steady_error():
    """docs/robust-adaptation.md: over 400 s from x0, (47) drifts (φ keeps growing, |e| still decaying at 0.027);
    σ = 5 settles every parameter (φ ≈ 0.11) and leaves a steady |e| ≈ 0.06."""
    from nmpnn_design.closed_loop.long_run import long_run_behaviour
    from nmpnn_design.closed_loop.options import SimulationOptions

    runs = {}
    for label, changes in (("paper", {}), ("sigma", {"nn.robust": "sigma", "nn.sigma": 5.0})):
        d = nd.Design(nd.load_spec(variant("paper_repaired", **changes)))
        run = d.simulator(options=SimulationOptions(wall_time=None)).run(d.spec.simulation.x0, "L+ad-R", 400.0)
        runs[label] = (run, long_run_behaviour(run))
    (paper, paper_class), (sigma, sigma_class) = runs["paper"], runs["sigma"]
    assert paper_class.label == "drifting" and not paper_class.drift["phi"]["settled"]
    assert sigma_class.label != "drifting" and all(d["settled"] for d in sigma_class.drift.values())
    assert sigma.signals["phi"][-1] < 0.2 < paper.signals["phi"][-1]
    tail = sigma.t > 360
    assert 0.03 < np.max(np.abs(sigma.signals["e"][tail])) < 0.1                       # the price: a steady error


@pytest.mark.slow
def test_the_certificate_says_the_law_is_beyond_the_paper():
    d = nd.Design(nd.load_spec(variant("paper_repaired", **{"nn.robust": "sigma", "nn.sigma": 5.0})))
    report = d.report
    law = report["section43.adaptive_law"]
    assert law.holds is False and law.witness == {"sigma": 5.0} and "beyond the paper" in law.reason
    assert report["theorem2.tracking"].holds is False and report["theorem3.small_gain"].holds is False
    assert report["closed_loop.verdict"].numbers["paper_contradicted"] == 0
    # the leakage decides the weights and φ: an isolated equilibrium with the steady error, locally stable
    local = report["closed_loop.local_stability"]
    assert local.holds is True and local.numbers["manifold_dimension"] == 0
    assert 0.03 < local.numbers["x_star"][0] < 0.1 and "phi_grid" not in local.numbers
    # the leakage removes the drift, not the finite escape from the corner (−0.5, 2, 0.25) (issue 29): the runs
    # decide the verdict, and a law beyond the paper contradicts nothing
    runs = report["closed_loop.long_runs"]
    assert runs.holds is False and [runs.witness[k] for k in ("z1", "z2", "eta")] == [-0.5, 2.0, 0.25]
    assert report["closed_loop.verdict"].holds is False
    assert nd.verify_certificate(d.certificate()).passed
    assert nd.Design("paper_repaired").report["section43.adaptive_law"].holds is True


def test_the_exported_controller_carries_the_leakage(tmp_path):
    """The σ-modified controller's ``controller.casadi`` (and C) export: the serialized Function, loaded back,
    gives the in-memory controller's xc_dot, which differs from (47)'s by the leakage."""
    import casadi as ca

    from nmpnn_design.controller.export import export_controller

    leaky = nd.Design(nd.load_spec(variant("paper_repaired", **{"nn.robust": "sigma", "nn.sigma": 2.0}))).controller()
    result = export_controller(leaky, tmp_path, n_vectors=2, driver=False, mex=False, sfunction=False)
    loaded = ca.Function.load(result.files["controller"])
    rng = np.random.default_rng(5)
    args = [rng.uniform(-0.5, 0.5, leaky.n_xc), 0.1, np.array([0.05]), rng.uniform(-0.1, 0.1, leaky.n_taps), 0.2,
            [1.0, 1.0]]
    exported = np.asarray(loaded(*args)[0]).ravel()
    np.testing.assert_array_equal(exported, np.asarray(leaky.function(*args)[0]).ravel())
    plain = np.asarray(nd.Design("paper_repaired").controller().function(*args)[0]).ravel()
    assert np.max(np.abs((exported - plain)[leaky.state_layout["w"]])) > 1e-3        # the leakage is in the file
