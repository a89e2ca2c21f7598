"""Closed-loop simulation (nmpnn_design.closed_loop.simulate) against independent references.

* a linear plant + linear controller in the contract form (tests/helpers.py): the sampled closed
  loop is linear between samples, so its exact solution is a matrix
  exponential of the augmented system (taps held), written here by hand;
* scipy ``solve_ivp`` (:func:`simulate_reference`, own delay-line bookkeeping);
* failures (divergence, finite-time escape, too much work, timeout, loss of
  contraction) are results with a partial trajectory;
* implicit vs delayed modes as Td → 0;
* the paper's controller (when ``nmpnn_design.controller.build`` is available).
"""

from __future__ import annotations

import json
import pickle

import casadi as ca
import numpy as np
import pytest
from helpers import (
    LAW_VECTORS,
    PLANT,
    SIGNALS,
    LinearGains,
    StandInController,
    design,
    example_spec,
    linear_controller,
    linear_plant,
)
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

import nmpnn_design as nd
from nmpnn_design.closed_loop.loop import ClosedLoop
from nmpnn_design.closed_loop.options import SimulationOptions
from nmpnn_design.closed_loop.reference import simulate_reference
from nmpnn_design.closed_loop.result import SimulationResult
from nmpnn_design.closed_loop.simulate import Simulator
from nmpnn_design.core.errors import InputError
from nmpnn_design.model.plant import NormalFormPlant, NormalFormSymbols
from nmpnn_design.model.spec import spec_with


def closed_form(x0, law, t_final, mode, Td, n1=3, r=2, gains=LinearGains()):
    """Exact samples of the linear sampled-data loop, X = [z1, z2, η, q], by hand."""
    a_ad, a_R = LAW_VECTORS[law]
    ny, nu = n1 - 1, n1 - r
    p = PLANT
    A0 = np.array([[0, 1, 0, 0],
                   [p["a0"], p["a1"], p["c"], 0],
                   [p["g"], 0, p["F"], 0],
                   [1, 0, 0, -gains.lam]])
    Bu = np.array([0, 1, 0, 0.0])
    Cx = np.array([-gains.k_y - a_R * gains.rho, 0, -gains.k_eta, -gains.k_q])
    Ct = a_ad * np.array(gains.c[:ny + nu])
    if mode == "delayed":
        Ct = Ct + a_ad * gains.kappa * np.eye(ny + nu)[ny]
    else:  # u = Cx X + Ct T + a_ad kappa u  =>  divide by (1 − a_ad kappa)
        Cx, Ct = Cx / (1 - a_ad * gains.kappa), Ct / (1 - a_ad * gains.kappa)
    A = A0 + np.outer(Bu, Cx)
    B = np.outer(Bu, Ct)
    M = np.zeros((4 + ny + nu, 4 + ny + nu))
    M[:4, :4], M[:4, 4:] = A, B
    E = expm(M * Td)
    Phi, Gam = E[:4, :4], E[:4, 4:]
    X = np.concatenate([x0, [0.0]])
    T = np.concatenate([np.full(ny, x0[0]), np.zeros(nu)])
    xs, us = [X.copy()], [Cx @ X + Ct @ T]
    for _ in range(int(round(t_final / Td))):
        Xn = Phi @ X + Gam @ T
        u_minus = Cx @ Xn + Ct @ T
        T = np.concatenate([[X[0]], T[:ny - 1], [u_minus], T[ny:ny + nu - 1]])
        X = Xn
        xs.append(X.copy())
        us.append(Cx @ X + Ct @ T)
    return np.array(xs), np.array(us)


TIGHT = SimulationOptions(rtol=1e-12, atol=1e-14, max_num_steps=100000)
X0 = {"z1": 0.2, "z2": -0.1, "eta": 0.1}
X0_VEC = np.array([0.2, -0.1, 0.1])


@pytest.fixture(scope="module")
def plant():
    return linear_plant()


# ---------------------------------------------------------------------------------------
# closed form
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["delayed", "implicit"])
@pytest.mark.parametrize("law", ["L", "L+ad", "L+ad-R"])
def test_linear_loop_matches_matrix_exponential(plant, mode, law):
    sim = Simulator(plant, linear_controller(mode), TIGHT)
    res = sim.run(X0, law, 3.0)
    assert res.status == "ok", res.reason
    xs, us = closed_form(X0_VEC, law, 3.0, mode, 0.01)
    assert res.x.shape == (301, 3) and np.allclose(res.t, np.arange(301) * 0.01)
    scale = max(1.0, np.max(np.abs(xs)))
    assert np.max(np.abs(res.x - xs[:, :3])) <= 1e-8 * scale
    assert np.max(np.abs(res.u - us)) <= 1e-8 * max(1.0, np.max(np.abs(us)))
    # the loop must be non-trivial: the taps matter (the answer differs without them)
    assert np.max(np.abs(xs[:, 0])) > 0.05


@settings(max_examples=8, deadline=None)
@given(z1=st.floats(-1, 1), eta=st.floats(-0.5, 0.5), Td=st.sampled_from([0.005, 0.01, 0.02]),
       mode=st.sampled_from(["delayed", "implicit"]), law=st.sampled_from(list(LAW_VECTORS)))
@example(z1=1.0, eta=0.0, Td=0.02, mode="implicit", law="L+ad")     # IDACalcIC once failed here
@example(z1=0.25, eta=0.5, Td=0.02, mode="implicit", law="L+ad-R")
def test_linear_loop_closed_form_property(z1, eta, Td, mode, law):
    plant = linear_plant()
    res = Simulator(plant, linear_controller(mode, Td=Td), TIGHT).run({"z1": z1, "eta": eta}, law, 1.0)
    xs, us = closed_form(np.array([z1, 0.0, eta]), law, 1.0, mode, Td)
    assert res.status == "ok"
    assert np.max(np.abs(res.x - xs[:, :3])) <= 1e-8 * max(1.0, np.max(np.abs(xs)))
    assert np.max(np.abs(res.u - us)) <= 1e-8 * max(1.0, np.max(np.abs(us)))


def test_closed_form_is_sensitive_to_tap_semantics(plant):
    """A one-sample error in the bookkeeping would be visible: the closed form with
    Td = 0.02 differs from Td = 0.01 by far more than the tolerance used above."""
    a, _ = closed_form(X0_VEC, "L+ad", 2.0, "delayed", 0.01)
    b, _ = closed_form(X0_VEC, "L+ad", 2.0, "delayed", 0.02)
    assert np.max(np.abs(a[::2] - b)) > 1e-4


def test_fast_and_stepwise_paths_agree(plant):
    sim = Simulator(plant, linear_controller(), SimulationOptions(chunk=37, integrator="cvodes"))
    fast = sim.run(X0, "L+ad-R", 2.0)
    slow = sim.run(X0, "L+ad-R", 2.0, fast=False)
    assert fast.status == slow.status == "ok"
    assert np.array_equal(fast.x, slow.x) and np.array_equal(fast.u, slow.u)
    for name in SIGNALS:
        assert np.array_equal(fast.signals[name], slow.signals[name])


# ---------------------------------------------------------------------------------------
# scipy reference
# ---------------------------------------------------------------------------------------
def test_matches_scipy_reference_linear(plant):
    opts = SimulationOptions(rtol=1e-10, atol=1e-12)
    sim = Simulator(plant, linear_controller(), opts)
    res = sim.run(X0, "L+ad-R", 3.0)
    ref = simulate_reference(sim.closed_loop, X0_VEC, "L+ad-R", 3.0, rtol=1e-10, atol=1e-12,
                             method="DOP853")
    assert np.max(np.abs(res.x - ref["x"])) < 1e-7
    assert np.max(np.abs(res.u - ref["u"])) < 1e-7


def nonlinear_plant():
    """Non-affine in u, internal dynamics of the paper (η̇ = 0.8η + z1 + 0.1z1² + η²)."""
    s = NormalFormSymbols(2, 1)
    z1, z2, eta, u = s.z[0], s.z[1], s.eta[0], s.u
    b = -z1 - 3 * z2 + 0.4 * eta + u + 0.2 * ca.sin(z1) * u + 0.1 * ca.tanh(u) * z2
    return NormalFormPlant.from_linear_part(s, b, [[0.8]], [1.0], [0.1 * z1 ** 2 + eta ** 2])


def test_matches_scipy_reference_nonlinear_plant():
    """Nonlinear plant, stand-in controller with a nonlinear state equation."""
    plant = nonlinear_plant()
    ctrl = linear_controller(xc_dot=lambda xc, y, eta: y - 0.5 * xc[0] + 0.2 * ca.sin(xc[0]) * eta[0])
    opts = SimulationOptions(rtol=1e-10, atol=1e-12)
    sim = Simulator(plant, ctrl, opts)
    res = sim.run(X0, "L+ad-R", 3.0)
    assert res.status == "ok", res.reason
    ref = simulate_reference(sim.closed_loop, X0_VEC, "L+ad-R", 3.0, rtol=1e-10, atol=1e-12,
                             method="DOP853")
    assert np.max(np.abs(res.x - ref["x"])) < 1e-7


# ---------------------------------------------------------------------------------------
# failures are results
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("integrator", ["cvodes", "dopri5"])
def test_unstable_loop_diverges_with_partial_trajectory(plant, integrator):
    weak = LinearGains(k_y=0.0, k_q=0.0, k_eta=0.0)   # open loop: η̇ = 0.8 η + z1 grows
    sim = Simulator(plant, linear_controller(gains=weak), SimulationOptions(bound=1e3, wall_time=20,
                                                                           integrator=integrator))
    res = sim.run(X0, "L", 60.0)
    assert res.status == "diverged" and "exceeds the bound" in res.reason
    assert 0 < res.t_stop < 60.0 and res.t[-1] == pytest.approx(res.t_stop)
    assert np.max(np.abs(res.x[-1])) > 1e3 and np.all(np.max(np.abs(res.x[:-1]), axis=1) <= 1e3)
    # same stop time on the stepwise path
    slow = sim.run(X0, "L", 60.0, fast=False)
    assert slow.status == "diverged" and slow.t_stop == pytest.approx(res.t_stop)
    assert np.allclose(slow.x, res.x, rtol=1e-5 if integrator == "cvodes" else 1e-4)
    assert res.wall_time < 20


def test_finite_time_escape_inside_an_interval_is_diverged():
    """η̇ = 0.8η + η² from η(0) = 300 escapes at t ≈ 3.3 ms < Td: the state is frozen
    once past the bound inside the interval, and the run ends as diverged at t_1."""
    sim = Simulator(nonlinear_plant(), linear_controller(), SimulationOptions(wall_time=20))
    res = sim.run({"eta": 300.0}, "L", 1.0)
    assert res.status == "diverged" and "|eta|" in res.reason, res.reason
    assert res.t_stop == pytest.approx(0.01) and res.x.shape == (2, 3)
    assert res.x[0, 2] == 300.0 and res.x[1, 2] > 1e4


def test_escape_after_some_intervals_keeps_the_trajectory():
    """Escape at t ≈ 1/η0 ≈ 0.25 s: the fast chunk raises, the stepwise fallback keeps
    every sample before the failing interval."""
    sim = Simulator(nonlinear_plant(), linear_controller(gains=LinearGains(k_eta=0.0)),
                    SimulationOptions(bound=1e12, wall_time=20))
    res = sim.run({"eta": 4.0}, "L", 2.0)
    assert res.status in ("solver_error", "diverged"), res.reason
    assert 0.1 < res.t_stop < 0.4 and len(res.t) == int(round(res.t_stop / 0.01)) + 1
    assert np.all(np.isfinite(res.x))


def test_too_much_work_is_a_solver_error(plant):
    sim = Simulator(plant, linear_controller(), SimulationOptions(max_num_steps=2, rtol=1e-12,
                                                                  atol=1e-14, integrator="cvodes"))
    res = sim.run(X0, "L", 1.0)
    assert res.status == "solver_error" and "TOO_MUCH_WORK" in res.reason and res.integrator == "cvodes"


def test_compiled_stepper_falls_back_to_cvodes_and_records_it(plant):
    """One step per interval is not enough at rtol 1e-13: the stepper gives up on the first interval,
    CVODES (20 steps allowed) gives up too, and the result says both."""
    sim = Simulator(plant, linear_controller(), SimulationOptions(max_num_steps=1, rtol=1e-13, atol=1e-15,
                                                                  integrator="dopri5"))
    res = sim.run(X0, "L", 1.0)
    assert res.integrator == "dopri5" and res.status == "solver_error"
    assert "TOO_MUCH_WORK" in res.reason and "more than max_num_steps steps" in res.reason
    assert res.integrator_stats["fallbacks"] == [[0.0, "more than max_num_steps steps in the interval"]]
    # with room for CVODES (20 steps) but not for the stepper, every interval falls back and the
    # run equals the CVODES run with the same budget
    sim = Simulator(plant, linear_controller(), SimulationOptions(max_num_steps=1, rtol=1e-11, atol=1e-13,
                                                                  integrator="dopri5"))
    res = sim.run(X0, "L", 0.2)
    ref = Simulator(plant, linear_controller(), SimulationOptions(max_num_steps=20, rtol=1e-11, atol=1e-13,
                                                                  integrator="cvodes")).run(X0, "L", 0.2)
    assert res.status == ref.status == "ok" and len(res.integrator_stats["fallbacks"]) == 20
    assert np.array_equal(res.x, ref.x) and np.array_equal(res.u, ref.u)


def test_wall_clock_budget_is_honoured(plant):
    sim = Simulator(plant, linear_controller(), SimulationOptions(wall_time=0.05, chunk=10,
                                                                  rtol=1e-12, atol=1e-14))
    res = sim.run(X0, "L+ad", 1e4)
    assert res.status == "timeout" and "budget" in res.reason
    assert 0 < res.t_stop < 1e4 and res.wall_time < 2.0
    assert len(res.t) == int(round(res.t_stop / 0.01)) + 1


def test_loss_of_contraction_is_reported(plant):
    ctrl = linear_controller("implicit", gains=LinearGains(kappa=1.5))
    res = Simulator(plant, ctrl).run(X0, "L+ad", 1.0)
    assert res.status == "solver_error" and "contraction" in res.reason
    assert res.contraction[-1] == pytest.approx(1.5)
    ok = Simulator(plant, linear_controller("implicit")).run(X0, "L+ad", 0.5)
    assert ok.status == "ok" and np.allclose(ok.contraction, 0.25)


# ---------------------------------------------------------------------------------------
# implicit vs delayed
# ---------------------------------------------------------------------------------------
def test_implicit_and_delayed_agree_as_td_shrinks():
    """Nonlinear plant; the modes differ only in u(t) vs u(t_k^-) inside ζ, an O(Td)
    difference that must shrink with Td."""
    plant = nonlinear_plant()
    diffs = []
    for Td in (0.02, 0.005, 0.00125):
        runs = [Simulator(plant, linear_controller(mode, Td=Td), SimulationOptions(rtol=1e-9, atol=1e-11))
                .run(X0, "L+ad", 1.0) for mode in ("delayed", "implicit")]
        assert all(r.status == "ok" for r in runs)
        diffs.append(np.max(np.abs(runs[0].x - runs[1].x)))
    # first order in Td: each 4x smaller Td gives a ~4x smaller difference
    assert diffs[1] < 0.3 * diffs[0] and diffs[2] < 0.3 * diffs[1]
    assert diffs[2] < 5e-3


# ---------------------------------------------------------------------------------------
# result object, input errors, pickling
# ---------------------------------------------------------------------------------------
def test_result_exports(plant, tmp_path):
    res = Simulator(plant, linear_controller(), SimulationOptions(store_controller_state=True)) \
        .run(X0, "L+ad-R", 0.5)
    assert isinstance(res, SimulationResult) and res.ok
    path = res.to_csv(tmp_path / "run.csv")
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    header = path.read_text().splitlines()[0].split(",")
    assert header[:5] == ["t", "z1", "z2", "eta", "u"] and "u_ad" in header
    assert np.array_equal(data, res.table())
    npz = np.load(res.to_npz(tmp_path / "run.npz"))
    assert np.array_equal(npz["z1"], res.y) and npz["xc"].shape == (51, 1)
    summary = json.loads(str(npz["summary"]))
    assert summary["status"] == "ok" and summary["law"] == "L+ad-R"
    d = res.to_dict()
    json.dumps(d)
    assert d["columns"]["z1"]["final"] == pytest.approx(res.y[-1])
    assert res["u_L"].shape == (51,) and res.eta.shape == (51, 1)
    with pytest.raises(KeyError):
        res["nope"]


def test_bad_inputs_raise_input_error(plant):
    sim = Simulator(plant, linear_controller())
    with pytest.raises(InputError, match="x0"):
        sim.run({"zz": 1.0})
    with pytest.raises(InputError, match="x0"):
        sim.run([0.0, np.nan, 0.0])
    with pytest.raises(InputError, match="law"):
        sim.run(X0, "L+R")
    with pytest.raises(InputError, match="t_final"):
        sim.run(X0, "L", -1.0)
    with pytest.raises(InputError, match="rtol"):
        SimulationOptions(rtol=0.0)
    with pytest.raises(InputError, match="controller"):
        Simulator(plant, object())
    bad = linear_controller()
    a = ca.SX.sym("a")
    fn = ca.Function("controller", [a], [a])
    with pytest.raises(InputError, match="controller"):
        Simulator(plant, StandInController(fn, bad.xc0, "delayed", 0.01, 3, 2, 2, 1))


def test_simulator_pickles(plant):
    sim = Simulator(plant, linear_controller())
    clone = pickle.loads(pickle.dumps(sim))
    a, b = sim.run(X0, "L+ad", 0.3), clone.run(X0, "L+ad", 0.3)
    assert np.array_equal(a.x, b.x)


def test_law_as_vector(plant):
    sim = Simulator(plant, linear_controller())
    assert sim.run(X0, [1.0, 1.0], 0.1).law == "L+ad-R"
    assert sim.run(X0, [0.5, 0.0], 0.1).law == "[0.5, 0]"


# ---------------------------------------------------------------------------------------
# the paper's controller
# ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def paper_auto():
    """The paper's example with the corrected k_c ("auto"; the printed k_c = −4
    destabilises the η-subsystem, erratum 2) and its y_d(η): the reference build_controller
    uses by default (design_internal(spec, certify=False)), designed once for the module
    rather than once per controller.  Section 3 does not read [nn], so it is also the
    reference of every spec_with(spec, Td=...)."""
    from nmpnn_design.model.spec import spec_with
    from nmpnn_design.section3.reference import design_internal

    spec = spec_with(example_spec("paper"), k_c="auto")
    return spec, design_internal(spec, certify=False).reference_function


@pytest.fixture(scope="module")
def paper(paper_auto):
    """That spec and its (delayed) controller."""
    from nmpnn_design.controller.build import build_controller

    spec, reference = paper_auto
    return spec, build_controller(spec, reference=reference)


def test_paper_stable_law_matches_scipy_reference(paper):
    spec, ctrl = paper
    sim = Simulator(spec.plant, ctrl, SimulationOptions(rtol=1e-10, atol=1e-12))
    x0 = [spec.simulation.x0[n] for n in spec.plant.state_names]
    res = sim.run(x0, "L+ad-R", 3.0)
    assert res.status == "ok", res.reason
    ref = simulate_reference(sim.closed_loop, x0, "L+ad-R", 3.0, rtol=1e-10, atol=1e-12,
                             method="DOP853")
    # the loop has a high gain from x to u (G_ad = 50 (s²+6s+6)/…): compare u relatively
    assert np.max(np.abs(res.x - ref["x"])) < 1e-6
    assert np.max(np.abs(res.u - ref["u"])) < 1e-6 * np.max(np.abs(ref["u"]))


@pytest.mark.slow
def test_paper_implicit_and_delayed_agree_for_small_td(paper_auto):
    """Law L+ad, whose algebraic loop is a strong contraction (|∂u/∂u_now| ≈ 2e-4).
    (With u_R the factor grows with φ and the implicit loop loses contraction: see
    test_paper_implicit_robust_law_reports_loss_of_contraction.)"""
    from nmpnn_design.controller.build import build_controller
    from nmpnn_design.model.spec import spec_with

    spec, reference = paper_auto
    x0 = [spec.simulation.x0[n] for n in spec.plant.state_names]
    diffs = []
    for Td in (0.01, 0.0025):
        small = spec_with(spec, Td=Td)
        runs = {m: Simulator(small.plant, build_controller(small, reference=reference, mode=m),
                             SimulationOptions(rtol=1e-9, atol=1e-11)).run(x0, "L+ad", 0.5)
                for m in ("delayed", "implicit")}
        assert all(r.status == "ok" for r in runs.values()), {m: r.reason for m, r in runs.items()}
        assert np.all(runs["implicit"].contraction < 1e-2)
        diffs.append(np.max(np.abs(runs["delayed"].x - runs["implicit"].x)))
    assert diffs[1] < 0.4 * diffs[0] and diffs[1] < 1e-5


def test_paper_implicit_robust_law_reports_loss_of_contraction(paper_auto):
    """u_R = −gφ tanh(ẽ/ε) depends on u(t) through ‖ζ‖ in g (Lemma 2): as φ adapts the
    fixed-point map of the implicit loop stops being a contraction and IDAS fails;
    the result says so (status, time, contraction factor) instead of hanging."""
    from nmpnn_design.controller.build import build_controller

    spec, reference = paper_auto
    res = Simulator(spec.plant, build_controller(spec, reference=reference, mode="implicit"),
                    SimulationOptions(wall_time=60)).run(spec.simulation.x0, "L+ad-R", 1.0)
    assert res.status == "solver_error" and 0 < res.t_stop < 1.0
    assert "contraction" in res.reason and res.contraction[-1] > 0.5


def test_paper_printed_gains_diverge_with_partial_trajectory():
    """The printed k_c = −4 makes y_d(η) ≈ +2.9η, so η̇ ≈ 3.7η: every law diverges
    (erratum 2).  Law L: a partial trajectory, status "diverged", a time, quickly."""
    from nmpnn_design.model.spec import spec_with

    spec = spec_with(example_spec("paper"), k_c=-4.0)
    sim = nd.Design(spec).simulator(options=SimulationOptions(wall_time=30))
    res = sim.run(spec.simulation.x0, "L", 20.0)
    assert res.status == "diverged" and "exceeds the bound" in res.reason
    assert 0.5 < res.t_stop < 5.0 and len(res.t) == int(round(res.t_stop / 0.01)) + 1
    assert res.wall_time < 30
    # η grows monotonically to the bound: an exponential escape, not an oscillation
    assert np.all(np.diff(res.eta[-50:, 0]) > 0)


# ---------------------------------------------------------------------------------------
# plots, Fig. 2 in one call, CLI
# ---------------------------------------------------------------------------------------
def test_plots_return_figures(plant, tmp_path):
    from nmpnn_design.closed_loop.plots import plot_fig2, plot_run

    sim = Simulator(plant, linear_controller())
    results = {law: sim.run(X0, law, 1.0) for law in ("L", "L+ad", "L+ad-R")}
    fig = plot_fig2(results, title="stand-in")
    assert len(fig.axes) == 4
    titles = [ax.get_title(loc="left") for ax in fig.axes]
    assert titles[0].startswith("(a)") and titles[3].startswith("(d)")
    styles = {line.get_label(): line.get_linestyle() for line in fig.axes[0].lines}
    assert styles == {r"$u_L$": "-.", r"$u_L + u_{ad}$": ":", r"$u_L + u_{ad} - u_R$": "-"}
    fig.savefig(tmp_path / "fig2.png")
    assert (tmp_path / "fig2.png").stat().st_size > 1000
    assert len(plot_run(results["L+ad-R"]).axes) == 6


def test_reproduce_fig2_on_the_paper(paper, tmp_path):
    from nmpnn_design.closed_loop.plots import reproduce_fig2

    spec, ctrl = paper
    out = reproduce_fig2(spec, Simulator(spec.plant, ctrl), t_final=3.0, path=tmp_path / "fig2.png")
    assert set(out.results) == {"L", "L+ad", "L+ad-R"}
    assert all(r.status == "ok" for r in out.results.values())
    assert out.verdicts["L+ad-R"] in ("converged", "bounded")
    assert (tmp_path / "fig2.png").exists() and "L+ad-R" in out.summary()
    json.dumps(out.to_dict())


@pytest.mark.slow
def test_cli_simulate(tmp_path):
    from nmpnn_design.cli import main

    out, fig = tmp_path / "runs.json", tmp_path / "fig.png"
    assert main(["simulate", "paper", "--law", "all", "--tf", "1", "--k-c", "auto",
                 "--json", str(out), "--plot", str(fig)]) == 0
    data = json.loads(out.read_text())
    assert set(data["runs"]) == {"L", "L+ad", "L+ad-R"} and data["k_c_spec"] == "auto"
    # the number "auto" chose, not the word: the one of the Section 3 design of that spec
    assert data["k_c"] == pytest.approx(nd.Design(spec_with(example_spec("paper"), k_c="auto")).internal.k_c,
                                        rel=1e-12)
    assert all(r["status"] == "ok" for r in data["runs"].values()) and fig.exists()
    # printed gains: the law diverges, the command still succeeds and says so
    assert main(["simulate", "paper", "--law", "L", "--tf", "5", "--k-c=-4", "--json", str(out),
                 "--csv", str(tmp_path / "run")]) == 0
    run = json.loads(out.read_text())["runs"]["L"]
    assert run["status"] == "diverged" and run["verdict"] == "diverged" and run["t_stop"] < 5
    assert (tmp_path / "run_L.csv").exists()
    assert main(["simulate", "paper", "--x0", "z9=1"]) == 2


def test_tap_shift_and_history_by_hand(plant):
    """n1 = 4, r = 2: taps = [y(t_{k-1}), y(t_{k-2}), y(t_{k-3}), u(t_k^-), u(t_{k-1}^-)]."""
    cl = ClosedLoop.from_parts(plant, linear_controller(n1=4))
    assert (cl.n_y_taps, cl.n_u_taps) == (3, 2)
    assert np.array_equal(cl.initial_taps(0.7), [0.7, 0.7, 0.7, 0.0, 0.0])
    taps = np.array([1.0, 2.0, 3.0, 10.0, 20.0])
    assert np.array_equal(cl.shift_taps(taps, 0.5, 30.0), [0.5, 1.0, 2.0, 30.0, 10.0])
    assert np.array_equal(cl.initial_controller_state(0.7), [0.0])  # no initial_state_function


def test_simulate_laws_runs_each_law_from_one_state_with_the_given_simulator(paper):
    from nmpnn_design.closed_loop.simulate import simulate_laws

    spec, ctrl = paper
    sim = Simulator(spec.plant, ctrl)
    runs = simulate_laws(sim, "all", x0=spec.simulation.x0, t_final=0.5)
    assert tuple(runs) == ("L", "L+ad", "L+ad-R") and all(r.status == "ok" for r in runs.values())
    assert runs["L"].x[0].tolist() == [spec.simulation.x0[n] for n in spec.plant.state_names]
    np.testing.assert_array_equal(runs["L"].x, sim.run(spec.simulation.x0, "L", 0.5).x)
    with pytest.raises(InputError, match="law"):
        simulate_laws(sim, "L+R", x0=spec.simulation.x0, t_final=0.5)


@pytest.mark.slow
def test_fig2_title_shows_the_numeric_kc_and_no_python_reprs(tmp_path):
    """Design.fig2 of a spec with k_c = "auto": the chosen number in the title and in to_dict, the
    initial state written as (z1 = 0.2, ...) rather than a dict repr."""
    d = nd.Design("paper_repaired")
    out = d.fig2(t_final=0.5)
    title = out.figure._suptitle.get_text()
    assert f"k_c = {d.internal.k_c:.4g} (auto)" in title and "{" not in title and "'" not in title
    assert "z1 = 0.2" in title and "t ∈ [0, 0.5] s" in title          # the horizon is stated
    data = out.to_dict()
    assert data["k_c"] == d.internal.k_c and data["k_c_spec"] == "auto"
    assert f"k_c = {d.internal.k_c:.4g} (auto)" in out.summary()


@pytest.mark.slow
def test_fig2_shows_the_norm_of_several_internal_states():
    """With two internal states panel (b) is ‖η‖, labelled so, not η1 labelled η."""
    from nmpnn_design.closed_loop.plots import plot_fig2

    d = design("two_internal_states")
    res = d.simulate("L", t_final=0.2)
    fig = plot_fig2({"L": res})
    ax_eta = fig.axes[1]
    assert r"\|\eta\|" in ax_eta.get_title(loc="left") and "R^2" in ax_eta.get_title(loc="left")
    np.testing.assert_allclose(ax_eta.lines[0].get_ydata(), np.linalg.norm(res.eta, axis=1))
