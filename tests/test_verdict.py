"""The verdict protocol: every result with a verdict has holds / method / reason / witness,
a one-line repr, an HTML repr, a JSON-able to_dict, and is a frozen keyword-only dataclass.

Each verdict is checked against an independent truth (a hand derivation, numpy, scipy or
python-control), on the built-in examples and on hand-made cases whose answer is "fails".
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from concurrent.futures import ThreadPoolExecutor

import casadi as ca
import control
import numpy as np
import pytest
import scipy.signal
from helpers import example_spec, linear_controller, linear_plant

from nmpnn_design.closed_loop.basins import grid_initial_conditions, sweep
from nmpnn_design.closed_loop.options import SimulationOptions
from nmpnn_design.closed_loop.simulate import Simulator
from nmpnn_design.closed_loop.smallgain import error_dynamics_bound, small_gain_condition
from nmpnn_design.controller.build import check_bhat
from nmpnn_design.controller.nn import solve_feedthrough
from nmpnn_design.core.jsonable import to_jsonable
from nmpnn_design.core.sets import Box
from nmpnn_design.core.verdict import METHODS
from nmpnn_design.error_dynamics.linear import check_filter, companion_realization, error_dynamics
from nmpnn_design.error_dynamics.polynomials import hurwitz_test
from nmpnn_design.error_dynamics.spr.decision import spr_test
from nmpnn_design.error_dynamics.spr.kyp import kyp_certificate
from nmpnn_design.error_dynamics.spr.synthesis import synthesize_spr
from nmpnn_design.model.contraction import check_contraction, find_valid_range
from nmpnn_design.model.plant import check_stabilizability
from nmpnn_design.model.spec import load_spec
from nmpnn_design.section3.reference import design_lyapunov

WORDS = {True: "holds", False: "fails", None: "undecided"}


def assert_protocol(result, holds):
    """Every protocol property of one result whose right verdict is ``holds``."""
    assert result.holds is holds
    assert result.verdict_word == WORDS[holds]
    assert result.method in METHODS
    assert isinstance(result.reason, str) and result.reason.strip()
    assert result.witness is None or isinstance(result.witness, dict)
    text = repr(result)
    assert "\n" not in text and len(text) < 200 and WORDS[holds] in text
    assert text.startswith(f"<{type(result).__name__}: ")
    assert WORDS[holds] in result._repr_html_()
    d = result.to_dict()
    assert {"holds", "method", "reason", "witness"} <= set(d)
    assert d["holds"] is holds and d["method"] == result.method and d["reason"] == result.reason
    json.dumps(to_jsonable(d), allow_nan=False)
    assert_frozen_keyword_only(result)


def assert_brief(obj):
    text = repr(obj)
    assert "\n" not in text and len(text) < 200 and text.startswith(f"<{type(obj).__name__}")


def assert_frozen_keyword_only(obj):
    fields = dataclasses.fields(obj)
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(obj, fields[0].name, None)
    with pytest.raises(TypeError):
        type(obj)(*[getattr(obj, f.name) for f in fields])


# -- shared designs (expensive: once per module) -----------------------------------------------
@pytest.fixture(scope="module")
def paper(paper_spec):
    return paper_spec


@pytest.fixture(scope="module")
def internal_paper(paper_design):
    return paper_design.internal                   # design_internal(paper), once per session


@pytest.fixture(scope="module")
def internal_repaired(repaired_design):
    return repaired_design.internal


# -- plant: Assumptions 1 and 2 ------------------------------------------------------------------
def test_stabilizability_against_the_controllability_matrix():
    F, g = [[0.0, 1.0], [-2.0, -3.0]], [0.0, 1.0]
    assert np.linalg.matrix_rank(control.ctrb(F, np.reshape(g, (2, 1)))) == 2   # controllable
    assert_protocol(check_stabilizability(F, g), True)
    # λ = 1 (unstable) is not reachable from g: PBH rank [F − I, g] = 1 < 2, by hand
    res = check_stabilizability([[1.0, 0.0], [0.0, -1.0]], [0.0, 1.0])
    assert_protocol(res, False)
    assert res.witness_eigenvalue == pytest.approx(1.0) and res.method == "numeric"


def test_input_sign_on_both_readings_of_the_paper(paper):
    # non-affine reading: ∂b/∂u = 1 + z1² e^{−z1² u} > 0 everywhere (erratum 1)
    res = paper.plant.check_input_sign(paper.sets.full)
    assert_protocol(res, True)
    # printed (affine) reading: ∂b/∂u = 1 − e^{−z1²} = 0 at z1 = 0
    affine = example_spec("paper_affine")
    res = affine.plant.check_input_sign(affine.sets.full)
    assert_protocol(res, False)
    assert res.witness["z1"] == 0.0


# -- contraction (23) ---------------------------------------------------------------------------
def _contraction_inputs(b_of, box):
    z1, u = ca.SX.sym("z1"), ca.SX.sym("u")
    return b_of(z1, u), u, z1, box


def test_contraction_hand_cases():
    box = Box.from_ranges({"z1": (-1, 1), "u": (-1, 1)})
    z1, u = ca.SX.sym("z1"), ca.SX.sym("u")
    # b_u = 1.5, b̂_u = 1: |1 − 1.5| = 0.5 < 1 holds; b_u = 3: |1 − 3| = 2 fails
    good = check_contraction(1.5 * u + z1, u, u, box)
    assert_protocol(good, True)
    assert good.verdict == "proved" and good.contraction_bound == pytest.approx(0.5, abs=1e-6)
    bad = check_contraction(3 * u + z1, u, u, box)
    assert_protocol(bad, False)
    assert bad.verdict == "refuted"


def test_valid_range_hand_cases():
    z1, u = ca.SX.sym("z1"), ca.SX.sym("u")
    box = Box.from_ranges({"z1": (-2.0, 0.5), "u": (-1, 1)})
    # b_u/b̂_u = 1 + z1 must lie in (0, 2): z1 > −1 on this box
    res = find_valid_range((1 + z1) * u, u, u, box, axis="z1", mode="lower", tolerance=1e-2,
                           max_boxes=50_000)
    assert_protocol(res, True)
    assert res.proved_range[0] > -1.0 and res.proved_range[0] < -1.0 + 0.05
    # b_u = −1, b̂_u = 1: opposite signs on every sub-box
    res = find_valid_range(-u + z1, u, u, box, axis="z1", mode="lower", tolerance=0.1,
                           max_boxes=50_000)
    assert_protocol(res, False)


# -- Section 3 ----------------------------------------------------------------------------------
def test_internal_design_of_the_printed_paper(paper, internal_paper):
    d = internal_paper
    assert_brief(d)
    assert_brief(d.gain)
    assert_frozen_keyword_only(d)
    # sector bound: a sampled check of the constants, and c1 < ‖g‖ (Assumption 1)
    s = d.sector
    pts = paper.sets.z.select(["z1"]).product(paper.sets.eta).sample(2000, 7)
    delta = np.array([float(paper.plant.delta_eta_function(p[0], p[1:])) for p in pts])
    assert np.all(np.abs(delta) <= s.c0 + s.c1 * np.abs(pts[:, 0]) + s.c2 * np.abs(pts[:, 1]) + 1e-12)
    assert s.c1 < np.linalg.norm(paper.plant.g)
    assert_protocol(s, True)
    # P1, Q1: A = F + gk = −0.7 (scalar), so Q1 = −2 A P1 = 1.4 P1 > 0 for P1 > 0
    A = paper.plant.F + np.outer(paper.plant.g, d.k)
    assert A[0, 0] == pytest.approx(-0.7)
    assert d.Q1[0, 0] == pytest.approx(-2 * A[0, 0] * d.P1[0, 0]) and d.P1[0, 0] > 0
    assert_protocol(d.lyapunov, True)
    # corrected (13), scalar: |a| = 0.7 > β1 = 0.65, p = 1, β2 = 0.1 gives
    # k_c > −(|a| − β1)(1 − β2 p)/((1 + β2) p) = −0.05·0.9/1.1: some k_c is admissible ...
    lower = -(0.7 - d.beta1) * (1 - d.beta2 * d.P1[0, 0]) / ((1 + d.beta2) * d.P1[0, 0])
    assert d.beta1 == pytest.approx(0.65) and d.kc_bound.lower == pytest.approx(lower)
    assert_protocol(d.kc_bound, True)
    # ... but not the printed k_c = −4 (erratum 2)
    assert d.k_c == -4 < lower
    assert_protocol(d.kc_choice, False)
    assert d.kc_choice.holds is False
    # printed (13): a = λ(Q1) + σ(P1)(k_c − β1) − 2 ≤ 0, so the printed chain claims nothing
    a_printed = d.Q1[0, 0] + d.P1[0, 0] * (d.k_c - d.beta1) - 2
    assert a_printed < 0
    assert_protocol(d.isps.paper_chain, None)
    assert d.isps.paper_chain.holds is None
    # ISPS: the linearisation of η̇ = f_η(y_d(η), η) at 0 (central differences) is unstable
    gain = float(d.y_d_gain[0])
    f = lambda eta: float(paper.plant.f_eta_function(gain * eta, eta))
    slope = (f(1e-6) - f(-1e-6)) / 2e-6
    assert slope > 0
    assert_protocol(d.isps, False)
    assert d.isps.witness["unstable_eigenvalue"].real == pytest.approx(slope, rel=1e-5)
    # the chain cannot apply: y_d(Ω_η) leaves the z1 box already for e = 0
    corners = paper.sets.eta.corners() @ d.y_d_gain
    z_lo, z_hi = paper.sets.z.range_of("z1")
    assert min(z_hi - corners.max(), corners.min() - z_lo) < 0
    assert_protocol(d.isps.chain, False)
    assert d.isps.chain.holds is False


def test_internal_design_of_the_repaired_example(internal_repaired):
    d = internal_repaired
    assert d.k_c > d.kc_bound.lower
    assert_protocol(d.kc_choice, True)
    assert_protocol(d.isps, True)
    assert d.isps.a > 0 and d.isps.method == "proved"


def test_lyapunov_of_an_unstable_matrix_fails():
    # A = 1: AᵀP + PA = 2P = −Q has no solution with P, Q ≻ 0
    res = design_lyapunov([[1.0]], Q1=[[1.0]])
    assert_protocol(res, False)
    assert res.holds is False and res.construction == "lyapunov" and res.method == "numeric"


# -- Section 4.2 --------------------------------------------------------------------------------
def test_hurwitz_against_numpy_roots():
    for poly in ([1, 3, 2], [1, -1, 2], [1, 2, 3, 10]):
        truth = bool(np.all(np.roots(poly).real < 0))
        res = hurwitz_test(poly)
        assert_protocol(res, truth)
        assert res.holds is truth
        if not truth:
            z = res.witness["root"]
            assert z.real >= 0 and np.min(np.abs(np.roots(poly) - z)) < 1e-9


def test_filter_check_against_scipy_step_responses():
    # T = 2s + 1: T^{-1} is a first-order lag, |T(jw)| ≥ 1, monotone step response
    res = check_filter([2, 1])
    t, y = scipy.signal.step(scipy.signal.lti([1.0], [2.0, 1.0]), T=np.linspace(0, 40, 2000))
    assert np.all(np.diff(y) >= -1e-12) and y.max() <= 1 + 1e-9
    assert_protocol(res, True)
    assert res.no_overshoot == "holds"
    # T = s² + 0.2 s + 1: ζ = 0.1, |T(j1)| = 0.2 < 1 and an overshoot of e^{−πζ/√(1−ζ²)}
    res = check_filter([1, 0.2, 1])
    t, y = scipy.signal.step(scipy.signal.lti([1.0], [1.0, 0.2, 1.0]), T=np.linspace(0, 60, 6000))
    assert y.max() - 1 == pytest.approx(math.exp(-math.pi * 0.1 / math.sqrt(0.99)), rel=1e-3)
    assert_protocol(res, False)
    assert res.no_overshoot == "fails" and res.witness["overshoot"] == pytest.approx(y.max() - 1, rel=1e-3)


def test_error_dynamics_structure(paper, paper_design):
    ed = paper_design.error_dynamics               # error_dynamics_from_spec(paper)
    lin = paper.linear
    cl = np.polyadd(np.polymul([1] + [0] * paper.plant.r, lin.D_L), lin.N_L)
    assert np.all(np.roots(cl).real < 0) and lin.N_ad[-1] != 0
    assert_protocol(ed, True)
    assert_brief(ed.Gbar)
    assert_brief(ed.realization)
    assert_protocol(ed.closed_loop, True)
    assert_protocol(ed.filter, True)
    # r = 1, L = 1/s: s·s + 1 = s² + 1 has the roots ±j, not Hurwitz
    bad = error_dynamics(1, ([1], [1, 0]), ([1], [1, 1]), [1])
    assert_protocol(bad, False)
    assert "closed_loop_hurwitz" in bad.witness["failed"]


def test_spr_against_python_control(paper_design):
    # G = s²/(s + 1)²: Re G(jw) = −w²(1 − w²)/(1 + w²)² < 0 for 0 < w < 1
    res = spr_test([1, 0, 0], [1, 2, 1])
    assert_protocol(res, False)
    w = res.witness["omega"]
    assert 0 < w < 1 and np.real(control.tf([1, 0, 0], [1, 2, 1])(1j * w)) < 0
    # G = 1/(s + 2): Hurwitz, Re G = 2/(4 + w²) > 0, w² Re G → 2 > 0
    assert_protocol(spr_test([1], [1, 2]), True)
    # the paper's Gbar fails at w ≈ 0.309 (python-control evaluates Re Gbar there)
    ed = paper_design.error_dynamics
    res = spr_test(ed.Gbar)
    assert_protocol(res, False)
    assert res.holds is False
    assert np.real(ed.Gbar.to_control()(1j * res.witness["omega"])) < 0
    assert res.witness["omega"] == pytest.approx(0.30899, abs=1e-4)


def test_kyp_verdicts():
    # 1/(s + 2): SPR, so P = 1/... exists (P b = c with b = c = 1 gives P = 1, Q = 4)
    res = kyp_certificate([1], [1, 2])
    assert_protocol(res, True)
    assert res.status == "certified" and res.Q[0, 0] == pytest.approx(4.0)
    # relative degree 2: c^T b = 0, impossible for P ≻ 0 (by hand)
    res = kyp_certificate([1], [1, 2, 1])
    assert_protocol(res, False)
    assert res.status == "infeasible"
    # relative degree 0: (33)–(34) do not apply
    res = kyp_certificate([1, 1], [1, 2])
    assert_protocol(res, None)
    assert res.status == "not_applicable"


def test_synthesis_verdicts():
    res = synthesize_spr(1, ([4], [1, 1]), [1, 5], dc_gain=1.0, tau_grid=[1.0])
    assert_protocol(res, True)
    D_L, N_L, D_ad, T, N_ad = (np.array([float(c) for c in p])
                               for p in (res.D_L, res.N_L, res.D_ad, res.T, res.N_ad))
    num = np.polymul(D_L, np.polymul(T, N_ad))
    den = np.polymul(D_ad, np.polyadd(np.polymul([1, 0], D_L), N_L))
    w = np.logspace(-3, 3, 2000)
    assert np.all(np.real(control.tf(num, den)(1j * w)) > 0)
    # D_L(0) = 0 (integral action): G(0) = 0, so Re Gbar(j0) = 0 for every N_ad, T
    res = synthesize_spr(2, ([18, 16, 12], [1, 7, 0]), [1, 30, 200], dc_gain=1.5, remedy=False)
    assert_protocol(res, False)
    assert res.holds is False


# -- Theorem 3 ----------------------------------------------------------------------------------
def test_small_gain_by_hand():
    # ratio = γ11γ21/(k11k21): 0.5 < 1 holds, 2 ≥ 1 fails
    assert_protocol(small_gain_condition(1.0, 0.5, 1.0, 1.0), True)
    res = small_gain_condition(1.0, 2.0, 1.0, 1.0)
    assert_protocol(res, False)
    assert res.witness == {"ratio": 2.0}
    assert_brief(error_dynamics_bound(np.eye(1), 2 * np.eye(1), [1.0], 1.0))


# -- controller ---------------------------------------------------------------------------------
def test_bhat_check(paper):
    assert_protocol(check_bhat(paper), True)
    raw = copy.deepcopy(paper.raw)
    raw["model"] = {"bhat": "u^3"}            # ∂b̂/∂u = 3u² vanishes at u = 0
    res = check_bhat(load_spec(raw))
    assert_protocol(res, False)
    assert res.witness["u"] == 0.0


def test_feedthrough_by_hand():
    x = ca.SX.sym("u")
    # u = 0.5u + 1: u = 2, |h'| = 0.5 < 1
    res = solve_feedthrough(ca.Function("h", [x], [0.5 * x + 1]))
    assert_protocol(res, True)
    assert res.u == pytest.approx(2.0) and res.loop_gain == pytest.approx(0.5)
    # u = 2u + 1: u = −1, |h'| = 2 ≥ 1 (contraction lost)
    res = solve_feedthrough(ca.Function("h", [x], [2 * x + 1]))
    assert_protocol(res, False)
    assert res.u == pytest.approx(-1.0) and res.witness["loop_gain"] == pytest.approx(2.0)


def test_controller_and_spec_reprs(paper, paper_design):
    assert_brief(paper)
    ctrl = paper_design.controller()               # build_controller(paper, reference=y_d of the design)
    assert_brief(ctrl)
    assert_frozen_keyword_only(ctrl)


# -- runs ---------------------------------------------------------------------------------------
def test_simulation_and_basin_reprs():
    sim = Simulator(linear_plant(), linear_controller(), SimulationOptions())
    res = sim.run({"z1": 0.1, "eta": 0.0}, "L", 1.0)
    assert_brief(res)
    assert_brief(sim.closed_loop)
    assert res.status in repr(res)
    assert_frozen_keyword_only(res)
    ics = grid_initial_conditions(sim.closed_loop.state_names, {"z1": (-0.1, 0.1)}, 2)
    with ThreadPoolExecutor(max_workers=1) as ex:
        basins = sweep(sim, ics, laws=("L",), t_final=1.0, executor=ex, progress=False)
    assert_brief(basins)
    assert_frozen_keyword_only(basins)


def test_method_is_validated():
    res = check_filter([2, 1])
    with pytest.raises(ValueError, match="method"):
        dataclasses.replace(res, method="guessed")


def test_realization_repr_and_keywords():
    real = companion_realization(spr_test([1], [1, 2]).reduced)
    assert_brief(real)
    assert_frozen_keyword_only(real)
