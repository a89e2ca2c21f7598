"""Automatic choices of Section 3 as constrained optimisations (issue 12, items 6 and 7).

The feasible set of k_c is K = {corrected (13): m(κ) > 0} ∩ {y_d(Ω_η) ⊂ z1 box} ∩ {the chain's
tolerable |e| > 0}.  Every interval is recomputed here by hand: the operating interval from the
η-box corners, and, for c1 = 0 (these plants' Δη does not depend on z1), the corrected (13) in
closed form: M(κ) = N + κ hhᵀ with N = ½Q1 − β1σ̄(P1) I, h = P1 g, so for κ < 0 m(κ) > 0 iff
|κ| < 1/(hᵀN⁻¹h) (rank-one update), checked against numpy eigenvalues.  (The sector LP returns
c1 ≈ 1e-16 rather than 0; the design's chain then uses Young's θ ≥ 1e-4, hence rel = 1e-3 below.)
"""

import copy
import math
import time

import numpy as np
import pytest
import scipy.linalg
from helpers import example_spec, variant

import nmpnn_design as nd
from nmpnn_design.core import format as _format
from nmpnn_design.section3.isps import level_in_box
from nmpnn_design.section3.reference import FALLBACK_RULE, LQR_WEIGHTS_R, choose_kc, design_internal

#: Linearised cart–pendulum in normal form: output the cart position z1 = x, p = x + lθ, η = (p, ṗ),
#: l = 0.5 so g/l = 19.62 (zeros ±4.43), M = 1, m = 0.1; Δη = 0, c1 = 0.
CART_PENDULUM = {
    "name": "cart_pendulum",
    "plant": {"relative_degree": 2, "b": "u - 1.962*(eta1 - z1)", "f_eta": ["eta2", "19.62*(eta1 - z1)"]},
    "sets": {"z1": [-0.5, 0.5], "z2": [-2.0, 2.0], "eta1": [-0.5, 0.5], "eta2": [-2.0, 2.0], "u": [-20.0, 20.0]},
    "model": {"bhat": "u"},
    "internal": {"k": "lqr", "k_c": "auto"},
    "error_dynamics": copy.deepcopy(example_spec("paper_repaired").raw["error_dynamics"]),
}


def operating_interval_by_hand(d, eta_box, z1_range):
    """k_c with z1_lo < (k − κh)·η < z1_hi at every corner of the η-box, κ = k_c/factor."""
    h = d.P1 @ d.g
    lo, hi = -math.inf, math.inf
    for corner in eta_box.corners():
        alpha, beta = d.k @ corner, h @ corner          # y_d(corner) = alpha − κ beta
        ends = sorted([(alpha - z1_range[1]) / beta, (alpha - z1_range[0]) / beta])
        lo, hi = max(lo, ends[0]), min(hi, ends[1])
    return (lo * d.kc_bound.factor, hi * d.kc_bound.factor) if lo < hi else None


def kc_lower_bound_by_hand(d):
    """c1 = 0: m(κ) = λ_min(N + κ hhᵀ) > 0 for κ ∈ (−1/(hᵀN⁻¹h), ∞), in k_c units."""
    assert d.sector.c1 < 1e-12
    N = 0.5 * d.Q1 - d.beta1 * np.linalg.eigvalsh(d.P1).max() * np.eye(len(d.g))
    h = d.P1 @ d.g
    kappa_lo = -1.0 / (h @ np.linalg.solve(N, h))
    for kappa, positive in ((kappa_lo * 0.999, True), (kappa_lo * 1.001, False)):
        assert bool(np.linalg.eigvalsh(N + kappa * np.outer(h, h)).min() > 0) is positive
    return kappa_lo * d.kc_bound.factor


def tolerable_by_hand(d, kappa, eta_box, z1_range):
    """min(E(κ), (m(κ) r_box − D)/L) with c1 = 0 (θ = 0), from the definitions."""
    P1, g = d.P1, d.g
    s_max = np.linalg.eigvalsh(P1).max()
    values = eta_box.corners() @ (d.k - kappa * P1 @ g)
    E = min(z1_range[1] - values.max(), values.min() - z1_range[0])
    N = 0.5 * d.Q1 - d.beta1 * s_max * np.eye(len(g))
    m = np.linalg.eigvalsh(N + kappa * np.outer(P1 @ g, P1 @ g)).min()
    r_box = math.sqrt(2 * level_in_box(P1, eta_box) / s_max)
    D, L = d.sector.c0 * s_max, np.linalg.norm(P1 @ g)
    return min(E, (m * r_box - D) / L)


@pytest.mark.slow
def test_two_internal_states_conflict_is_named_and_nothing_holds():
    """LQR gains (every R of the family) need y_d(Ω_η) ⊂ [−0.5, 0.5] for k_c far below the corrected
    (13)'s lower bound: K is empty, the choice fails and says why, and ISPS is not claimed."""
    spec = example_spec("two_internal_states")
    d = design_internal(spec)
    z1_range, eta_box = spec.sets.z.range_of("z1"), spec.sets.eta
    lower = kc_lower_bound_by_hand(d)
    op = operating_interval_by_hand(d, eta_box, z1_range)
    assert d.kc_bound.lower == pytest.approx(lower, rel=1e-3)
    np.testing.assert_allclose(d.kc_bound.operating_interval, op, rtol=1e-9)
    assert op[1] < lower                                   # disjoint
    choice = d.kc_choice
    assert choice.holds is False and choice.predicted_tolerable_error is None
    assert "disjoint" in choice.reason and f"{op[1]:.6g}" in choice.reason
    assert f"corrected (13) needs k_c ∈ ({d.kc_bound.lower:.6g}, inf)" in choice.reason
    assert choice.tolerable_error < 0
    assert choice.tolerable_error == pytest.approx(tolerable_by_hand(d, d.kappa, eta_box, z1_range), rel=1e-3)
    # no R of the family helps: the plain LQR gain (R = 1, scipy's CARE) is kept, and says so
    X = scipy.linalg.solve_continuous_are(spec.plant.F, d.g.reshape(-1, 1), np.eye(2), np.eye(1))
    np.testing.assert_allclose(d.k, -(d.g @ X), rtol=1e-8)
    assert d.gain.lqr_R == 1.0 and "no R of the LQR family" in d.gain.reason
    assert all(f"R = {R:g}:" in d.gain.reason for R in LQR_WEIGHTS_R)
    # ISPS is not shown: y_d(Ω_η) leaves the z1 box, nothing is searched
    assert d.isps.holds is False and "leaves the z1 box" in d.isps.reason


@pytest.mark.slow
def test_wider_z1_box_gives_a_feasible_kc_inside_every_constraint():
    """z1 ∈ [−1, 1]: K is non-empty; the chosen k_c lies inside the hand-computed corrected (13) and
    operating interval, its tolerable |e| is positive and no nearby k_c tolerates more."""
    raw = variant("two_internal_states")
    raw["sets"]["z1"] = [-1.0, 1.0]
    spec = nd.load_spec(raw)
    d = design_internal(spec, certify=False)
    z1_range, eta_box = spec.sets.z.range_of("z1"), spec.sets.eta
    lower = kc_lower_bound_by_hand(d)
    op = operating_interval_by_hand(d, eta_box, z1_range)
    assert max(lower, op[0]) < d.k_c < op[1]
    tol = tolerable_by_hand(d, d.kappa, eta_box, z1_range)
    assert tol > 0 and d.kc_choice.holds and d.kc_choice.tolerable_error == pytest.approx(tol, rel=1e-3)
    for step in (1e-2, 1e-1):
        for kc in (d.k_c * (1 - step), d.k_c * (1 + step)):
            assert tolerable_by_hand(d, kc / d.kc_bound.factor, eta_box, z1_range) < tol
    assert "maximises the chain's tolerable |e|" in d.kc_choice.reason
    # the LQR family: the chosen R has K non-empty and the largest tolerable |e| among R's that work
    assert d.gain.lqr_R in LQR_WEIGHTS_R and "chosen for the largest tolerable |e|" in d.gain.reason


def test_tiny_z1_box_makes_k_empty_and_a_user_kc_names_the_failed_constraint():
    """paper_repaired with z1 ∈ [−0.05, 0.05]: y_d = (−1.5 − κP1)η ∈ (−0.05, 0.05) on |η| ≤ 0.25
    needs κP1 ∈ (−1.7, −1.3), far below the corrected (13)'s bound k_c > −(|a| − β1)(1 − β2)/(1 + β2)."""
    spec = nd.load_spec(variant("paper_repaired", **{"sets.z1": [-0.05, 0.05]}))
    d = design_internal(spec, certify=False)
    p, factor = d.P1[0, 0], d.kc_bound.factor
    np.testing.assert_allclose(d.kc_bound.operating_interval, [-1.7 / p * factor, -1.3 / p * factor], rtol=1e-9)
    assert d.kc_bound.lower == pytest.approx(-(0.7 - d.beta1) * (1 - d.beta2 * p) / ((1 + d.beta2) * p), rel=1e-6)
    assert d.kc_bound.lower > -1.3 / p * factor
    assert d.kc_choice.holds is False and "disjoint" in d.kc_choice.reason
    # the value y_d is built with is labelled a fallback, with the rule that picked it (issue 28)
    assert d.kc_choice.source == "fallback" and "FALLBACK (rule: " + FALLBACK_RULE in d.kc_choice.reason
    assert _format.kc("auto", d.k_c, source=d.kc_choice.source).endswith("(auto FALLBACK: no admissible k_c)")
    # a user k_c inside the operating interval is refused for the corrected (13), and only for it
    user = choose_kc(-1.5 / p * factor, d.kc_bound, k=d.k, P1=d.P1, Q1=d.Q1, g=d.g, beta1=d.beta1, c=d.sector.c,
                     eta_box=spec.sets.eta, z1_range=spec.sets.z.range_of("z1"))
    assert user.holds is False and user.source == "user"
    assert "corrected (13) needs" in user.reason and "leaves the z1 box" not in user.reason


@pytest.mark.slow
def test_linearised_cart_pendulum_fails_with_the_conflict_named():
    """Keeping the pendulum up needs y_d's η1-gain above 1 (F + g G Hurwitz needs G1 > 1), so
    |y_d| > 0.5 at η = (0.5, 0): no k_c keeps y_d(Ω_η) in the z1 box, for any gain of the family."""
    spec = nd.load_spec(CART_PENDULUM)
    start = time.perf_counter()
    d = design_internal(spec)
    print(f"cart–pendulum Section 3: {time.perf_counter() - start:.2f} s")
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(spec.plant.F).real), [-math.sqrt(19.62), math.sqrt(19.62)])
    assert operating_interval_by_hand(d, spec.sets.eta, spec.sets.z.range_of("z1")) is None
    assert d.kc_bound.operating_interval is None
    assert d.kc_choice.holds is False and "y_d(Ω_η) ⊂ z1 box holds for no k_c" in d.kc_choice.reason
    assert d.kc_choice.tolerable_error < 0
    assert d.gain.lqr_R == 1.0 and "no R of the LQR family" in d.gain.reason
    assert d.isps.holds is False


@pytest.mark.slow
def test_paper_repaired_region_is_stated_and_progress_is_reported():
    messages = []
    d = nd.Design("paper_repaired", progress=lambda *event: messages.append(event))
    cert = d.internal.isps
    assert cert.holds is True
    E = cert.e_range[1]
    assert f"region Ω_η × |e| ≤ {E:.4g} (1 × the z1-box e-range" in cert.reason
    assert cert.tolerable_error == pytest.approx(E) and E > 0
    # the one protocol (stage, done, total): design_internal's stages as fractions of Section 3
    stages = [(stage, done) for stage, done, total in messages if stage.startswith("Section 3: ") and total == 1.0]
    assert stages[0] == ("Section 3: sector bound (2)", 0.0) and stages[-1] == ("Section 3: done", 1.0)
    assert any(s.startswith("Section 3: ISPS certificate: |e| ≤ 1·E, candidate 1 (chain)") for s, _ in stages)
    fractions = [done for _, done in stages]
    assert fractions == sorted(fractions) and all(0 <= f <= 1 for f in fractions)
    assert d.report["theorem1.kc"].holds and d.report["theorem1.isps"].holds
