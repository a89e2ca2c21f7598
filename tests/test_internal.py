"""Section 3 (eqs. 2, 5–14): gain k, sector fit, P1 LMI, k_c bounds, y_d(η).

Hand derivations for the paper example (F = 0.8, g = 1, Δη = 0.1 z1² + η²,
box z1 ∈ [−1, 1], η ∈ [−0.5, 0.5], k = −1.5) are in the comments.
"""

import copy
import json
import math

import numpy as np
import pytest
import scipy.linalg
from helpers import example_spec
from hypothesis import given, settings
from hypothesis import strategies as st

from nmpnn_design.core.errors import AssumptionError, InputError
from nmpnn_design.model.spec import load_spec
from nmpnn_design.proofs.exact import exactly_positive_definite
from nmpnn_design.section3.isps import _thetas, admissible_kappa, chain_decay, chain_decays, chain_matrices
from nmpnn_design.section3.reference import (
    LQR_WEIGHTS_R,
    design_gain,
    design_internal,
    design_lyapunov,
    fit_sector,
    kc_bounds,
)

FAST = dict(n_random=4000)


def paper_spec(**internal):
    raw = copy.deepcopy(example_spec("paper").raw)
    raw["internal"].update(internal)
    return load_spec(raw)


# -- the paper example, by hand ---------------------------------------------------------
def test_paper_example_matches_hand_derivation():
    d = design_internal(paper_spec(), certify=False, **FAST)
    # A = F + g k = 0.8 − 1.5 = −0.7.  LMI: max μ s.t. −2(−0.7)P = Q ⪰ μ, P ≤ 1  ->  P1 = 1, Q1 = 1.4.
    assert d.gain.method == "user" and d.gain.eigenvalues[0].real == pytest.approx(-0.7)
    assert d.P1[0, 0] == pytest.approx(1.0, abs=1e-6)
    assert d.Q1[0, 0] == pytest.approx(1.4, abs=1e-6)
    # Sector LP: |Δη| ≤ 0.1|z1| + 0.5|η| because |z1| ≤ 1 and |η| ≤ 0.5; it is tight at (±1, 0)
    # (c0 + c1 ≥ 0.1) and (0, ±0.5) (c0 + c2/2 ≥ 0.25), and with the sample-mean objective
    # c0 + c1·mean|z1| + c2·mean|η| (means ≈ 0.5, 0.25) moving weight to c0 costs more -> (0, 0.1, 0.5).
    np.testing.assert_allclose(d.sector.c_lp, [0.0, 0.1, 0.5], atol=1e-6)
    assert d.sector.method == "proved" and d.sector.assumption1
    c0, c1, c2 = d.sector.c
    # (8): β1 = c2 + c1‖k‖ = 0.5 + 0.1·1.5 = 0.65, β2 = c1/‖g‖ = 0.1.
    assert d.beta1 == pytest.approx(c2 + 1.5 * c1) and d.beta1 == pytest.approx(0.65, abs=1e-3)
    assert d.beta2 == pytest.approx(c1) and d.beta2 == pytest.approx(0.1, abs=1e-3)
    # Corrected (13), scalar, p = P1 = 1, |a| = 0.7 > β1: m(κ) = (|a| − β1)p − |κ|(1 + β2)g²p² for κ < 0,
    # so κ > −(0.7 − 0.65)/1.1, and k_c = κ g²(1 − β2 p) = 0.9 κ  ->  k_c > −0.05·0.9/1.1 = −0.0409091.
    # (with the proved, slightly inflated constants: the same formula in d.beta1, d.beta2)
    b1, b2 = d.beta1, d.beta2
    assert d.kc_lower_bound == pytest.approx(-(0.7 - b1) * (1 - b2) / (1 + b2), rel=1e-6)
    assert d.kc_lower_bound == pytest.approx(-0.05 * 0.9 / 1.1, abs=1e-3)
    assert d.kc_bound.scalar_closed_form == pytest.approx(d.kc_lower_bound, rel=1e-6)
    assert d.kc_bound.intervals[-1][1] == math.inf
    # Printed (13): Q1m + σ_min(k_c − β1) − 2 > 0  ->  k_c > 0.65 + (2 − 1.4)/1 = 1.25.
    assert d.kc_lower_bound_paper == pytest.approx(b1 + 0.6, rel=1e-6)
    assert d.kc_lower_bound_paper == pytest.approx(1.25, abs=2e-3)
    # y_d(η) = (−1.5 − κ)η must stay in [−1, 1] for |η| ≤ 0.5: −3.5 < κ < 0.5, k_c = 0.9κ ∈ (−3.15, 0.45).
    np.testing.assert_allclose(d.kc_bound.operating_interval, [-3.5 * 0.9, 0.5 * 0.9], rtol=2e-3)
    # The paper's k_c = −4 is below the bound: a verdict, not an error.
    assert d.k_c == -4.0 and not d.kc_choice.holds
    assert "NOT admissible" in d.kc_choice.reason


def test_papers_kc_minus_4_destabilises_the_internal_dynamics():
    d = design_internal(paper_spec(), **FAST)
    # κ = k_c/(g²(1 − β2σ_min)) = −4/0.9; y_d = (k − κ g P1)η = (−1.5 + 4.444)η = 2.944η  (P1 = 1).
    p = d.P1[0, 0]
    kappa = -4 / (1 - d.beta2 * p)
    assert d.kappa == pytest.approx(kappa, rel=1e-12) and kappa == pytest.approx(-4 / 0.9, rel=1e-3)
    gain = -1.5 - kappa * p
    assert float(d.reference_function(0.3)) == pytest.approx(gain * 0.3, rel=1e-12)
    # Linearisation of (6) at 0 (Δη is quadratic): F + g(k − κ g P1) = 0.8 + 2.944 = 3.744 > 0.
    cert = d.isps
    assert cert.holds is False and cert.a is None
    assert cert.linearization_eigenvalues[0].real == pytest.approx(0.8 + gain, rel=1e-12)
    assert cert.linearization_eigenvalues[0].real == pytest.approx(3.744, abs=2e-3)
    assert "unstable" in cert.reason
    # Printed (13) fails too: a = 1.4 + 1·(−4 − 0.65) − 2 < 0, the chain claims nothing.
    assert cert.paper_chain.condition13 is False
    # What η does (e = 0), with an independent formula: η̇ = 0.8η + z1 + 0.1 z1² + η², z1 = 2.944η.
    from scipy.integrate import solve_ivp

    def rhs(t, x):
        z1 = gain * x[0]
        return [0.8 * x[0] + z1 + 0.1 * z1 ** 2 + x[0] ** 2]

    for x0 in (0.01, -0.01):
        ours = float(d.closed_loop_function([x0], 0.0))
        assert ours == pytest.approx(rhs(0, [x0])[0], rel=1e-12)
        sol = solve_ivp(rhs, (0, 5), [x0], events=lambda t, x: abs(x[0]) - 0.5, rtol=1e-9)
        assert sol.t_events[0].size == 1          # leaves the η-box [−0.5, 0.5] within 5 s


def test_auto_kc_for_the_paper_example_and_its_certificate():
    d = design_internal(paper_spec(k_c="auto"), **FAST)
    # Hand: with c0 ≈ 0, p = 1, κ ≥ 0: m(κ) = 0.05 + 0.9κ, L = ‖g‖ + c1 = 1.1, r_box = 0.5.
    # z1 = y_d − e stays in [−1, 1] iff |e| ≤ E(κ) = 1 − 0.5(1.5 + κ); the chain tolerates
    # |e| < 0.5 m(κ)/L.  min(E, chain) is maximal where 0.25 − 0.5κ = (0.025 + 0.45κ)/1.1,
    # i.e. κ = 0.25, k_c = 0.9·0.25 = 0.225, tolerable |e| = 0.125.
    # The same crossing with the proved (slightly inflated) constants and p = P1 ≈ 1:
    p, (c0, c1, _), b1, b2 = d.P1[0, 0], d.sector.c, d.beta1, d.beta2
    kappa = (0.25 * (1 + c1) - 0.5 * (0.7 - b1) + c0) / (0.5 * p * (1 + c1) + 0.5 * (1 - b2) * p)
    assert d.kappa == pytest.approx(kappa, rel=1e-6) and kappa == pytest.approx(0.25, abs=1e-3)
    assert d.k_c == pytest.approx(kappa * (1 - b2 * p), rel=1e-6)
    assert d.kc_choice.holds
    assert d.kc_choice.predicted_tolerable_error == pytest.approx(0.25 - 0.5 * p * kappa, rel=1e-6)
    cert = d.isps
    assert cert.holds is True and cert.method == "proved" and cert.a > 0
    assert cert.e_range == pytest.approx((-(0.25 - 0.5 * p * kappa), 0.25 - 0.5 * p * kappa), rel=1e-6)
    assert cert.level_ultimate < cert.level_box == pytest.approx(0.125)
    # Independent re-check of dL1/dt ≤ −aη² + b e² + d with a hand-coded closed loop.
    rng = np.random.default_rng(7)
    eta = rng.uniform(-0.5, 0.5, 50000)
    e = rng.uniform(*cert.e_range, 50000)
    p, gain = d.P1[0, 0], -1.5 - d.kappa * d.P1[0, 0]
    z1 = gain * eta - e
    eta_dot = 0.8 * eta + z1 + 0.1 * z1 ** 2 + eta ** 2
    assert np.all(-cert.a * eta ** 2 + cert.b * e ** 2 + cert.d - p * eta * eta_dot >= 0)
    # eq. (14) and the small-gain form (54)
    assert cert.ultimate_bound(0.1) < 0.5 and cert.ultimate_bound(1.0) is None
    sg = cert.small_gain_form()
    assert sg["k11"] == cert.a and sg["gamma11"] == cert.b and sg["offset"] == cert.d
    json.dumps(d.to_dict())


def test_user_q1_gives_p1_from_the_lyapunov_equation_and_scaled_bounds():
    d = design_internal(paper_spec(Q1=[[0.7]]), certify=False, **FAST)
    # 2(−0.7)P1 = −0.7  ->  P1 = 0.5.  Corrected bound at p = 0.5: −0.05(1 − 0.05)/(1.1·0.5);
    # printed: 0.65 + (2 − 0.7)/0.5 = 3.25.
    assert d.lyapunov.construction == "lyapunov" and d.P1[0, 0] == pytest.approx(0.5, rel=1e-12)
    assert d.kc_lower_bound == pytest.approx(-(0.7 - d.beta1) * (1 - 0.5 * d.beta2) / ((1 + d.beta2) * 0.5),
                                             rel=1e-6)
    assert d.kc_lower_bound_paper == pytest.approx(d.beta1 + 1.3 / 0.5, rel=1e-9)


def test_kc_minus_4_is_admissible_only_for_a_tiny_p1_scale():
    # P1 = p = 0.01 (Q1 = 1.4p): bound −(0.7 − β1)(1 − β2p)/((1 + β2)p) ≈ −0.05·0.999/0.011 = −4.54 < −4.
    d = design_internal(paper_spec(Q1=[[0.014]]), certify=False, **FAST)
    assert d.P1[0, 0] == pytest.approx(0.01, rel=1e-12)
    assert d.kc_lower_bound == pytest.approx(-(0.7 - d.beta1) * (1 - 0.01 * d.beta2) / ((1 + d.beta2) * 0.01),
                                             rel=1e-6)
    assert d.kc_lower_bound < -4 and d.kc_choice.holds


# -- k_c bound: scalar closed form vs the general computation --------------------------------
@settings(max_examples=25, deadline=None)
@given(a=st.floats(0.1, 3.0), p=st.floats(0.1, 3.0), beta1=st.floats(0.0, 4.0),
       ratio=st.one_of(st.just(0.0), st.floats(1e-6, 0.9)),
       g=st.floats(0.5, 2.0))
def test_scalar_kc_bound_closed_form(a, p, beta1, ratio, g):
    c1 = ratio * g                      # Assumption 1: c1 < ‖g‖
    beta2 = c1 / g
    if beta2 * p >= 1:                  # hidden condition of (9)
        return
    P1, Q1 = np.array([[p]]), np.array([[2 * a * p]])
    bound = kc_bounds(np.array([[-a]]), P1, Q1, [g], beta1, beta2, c1)
    assert bound.lower == pytest.approx(bound.scalar_closed_form, rel=1e-6, abs=1e-9)
    # κ just above / below the bound: the chain's decay m changes sign (m is exact in 1-D).
    kap = bound.lower / bound.factor
    step = 1e-4 * (1 + abs(kap))
    assert chain_decay(P1, Q1, [g], beta1, c1, kap + step)[0] > 0
    assert chain_decay(P1, Q1, [g], beta1, c1, kap - step)[0] < 0


def test_chain_decays_is_chain_decay_at_every_kappa():
    # Reference: chain_matrices at each θ of the grid, one κ at a time, λ_min by scipy; the vectorised
    # search over κ (used by k_c = auto) must give the same m(κ) and θ(κ), for κ of both signs and 0.
    import scipy.linalg
    rng = np.random.default_rng(7)
    for n in (1, 2, 3):
        M = rng.normal(size=(n, n))
        P1 = M @ M.T + n * np.eye(n)
        Q1 = 4 * P1 + np.eye(n)
        g = rng.normal(size=n)
        c1, beta1 = 0.3 * float(np.linalg.norm(g)), 0.2
        kappas = np.concatenate([-np.logspace(-3, 2, 7), [0.0], np.logspace(-3, 2, 7)])
        ms, thetas = chain_decays(P1, Q1, g, beta1, c1, kappas)
        for kappa, m, theta in zip(kappas, ms, thetas):
            best = (-np.inf, None)
            for th in _thetas(c1, float(np.linalg.norm(g))):
                m0, m_plus, m_minus = chain_matrices(P1, Q1, g, beta1, c1, th)
                mat = m0 + kappa * m_plus if kappa >= 0 else m0 + abs(kappa) * m_minus
                lam = scipy.linalg.eigvalsh(mat)[0]
                if lam > best[0]:
                    best = (lam, th)
            assert m == pytest.approx(best[0], rel=1e-12, abs=1e-12)
            assert chain_decay(P1, Q1, g, beta1, c1, kappa) == (float(m), float(theta))
    # Scalar hand check: n = 1, c1 = 0 → θ = 0, m(κ) = ½q − β1p + κ(±1)(pg)² for κ ≷ 0.
    ms, _ = chain_decays([[2.0]], [[3.0]], [0.5], 0.25, 0.0, [-1.0, 0.0, 2.0])
    assert ms.tolist() == pytest.approx([1.5 - 0.5 - 1.0, 1.0, 1.0 + 2.0])


# -- P1 vs scipy -----------------------------------------------------------------------------
def random_hurwitz(rng, n):
    M = rng.normal(size=(n, n))
    return M - (np.max(np.linalg.eigvals(M).real) + rng.uniform(0.1, 1.0)) * np.eye(n)


@pytest.mark.parametrize("seed", range(6))
def test_lyapunov_against_scipy_and_kronecker(seed):
    rng = np.random.default_rng(seed)
    n = 1 + seed % 4
    A = random_hurwitz(rng, n)
    R = rng.normal(size=(n, n))
    Q = R @ R.T + 0.5 * np.eye(n)
    res = design_lyapunov(A, Q1=Q)
    assert res.holds and res.exact_pd and res.residual < 1e-10
    np.testing.assert_allclose(res.P1, scipy.linalg.solve_continuous_lyapunov(A.T, -Q), rtol=1e-9, atol=1e-12)
    # independent: vec(AᵀP + PA) = (I⊗Aᵀ + Aᵀ⊗I) vec(P)
    K = np.kron(np.eye(n), A.T) + np.kron(A.T, np.eye(n))
    np.testing.assert_allclose(res.P1, np.linalg.solve(K, -Q.ravel()).reshape(n, n), rtol=1e-8, atol=1e-10)
    # LMI: its P1 solves (7) with its own Q1, and λ_min(Q1) is at least that of the scipy
    # solution for Q = I rescaled to σ_max = 1 (a feasible point of the LMI).
    lmi = design_lyapunov(A)
    assert lmi.holds and lmi.status == "optimal" and lmi.exact_pd
    np.testing.assert_allclose(lmi.P1, scipy.linalg.solve_continuous_lyapunov(A.T, -lmi.Q1), rtol=1e-7,
                               atol=1e-9)
    assert lmi.sigma_max <= 1 + 1e-7 and np.all(lmi.eig_Q1 > 0) and np.all(lmi.eig_P1 > 0)
    P_ref = scipy.linalg.solve_continuous_lyapunov(A.T, -np.eye(n))
    assert lmi.eig_Q1.min() >= 1.0 / np.linalg.eigvalsh(P_ref).max() * (1 - 1e-5)


def test_exact_positive_definiteness():
    assert exactly_positive_definite([[2.0, 1.0], [1.0, 2.0]])
    assert not exactly_positive_definite([[1.0, 1.0], [1.0, 1.0]])      # singular
    assert not exactly_positive_definite([[1.0, 2.0], [2.0, 1.0]])
    assert not exactly_positive_definite([[1.0, 0.5], [0.5000001, 1.0]])  # not symmetric


# -- gains -----------------------------------------------------------------------------------
def test_lqr_gain_matches_scipy_care_and_place_puts_poles():
    F = np.array([[0.0, 1.0], [2.0, -1.0]])
    g = np.array([0.0, 1.0])
    lqr = design_gain(F, g, "lqr")
    X = scipy.linalg.solve_continuous_are(F, g.reshape(2, 1), np.eye(2), np.eye(1))
    np.testing.assert_allclose(lqr.k, -(g @ X), rtol=1e-8)
    assert lqr.method == "lqr" and lqr.hurwitz
    placed = design_gain(F, g, "place", poles=[-1.0, -2.0])
    np.testing.assert_allclose(np.sort(placed.eigenvalues.real), [-2.0, -1.0], atol=1e-9)


# -- 2-D η: the printed step of Theorem 1 fails --------------------------------------------
def two_dim_spec(k_c):
    # η̇1 = 0.5η1 + z1 + 0.025 z1² + 0.5η1η2, η̇2 = −0.5η2 + 0.2η1²; g = (1, 0) cannot act on η2.
    return load_spec({
        "name": "two-dim",
        "plant": {"relative_degree": 1, "b": "u", "F": [[0.5, 0.0], [0.0, -0.5]], "g": [1.0, 0.0],
                  "delta_eta": ["0.025*z1^2 + 0.5*eta1*eta2", "0.2*eta1^2"]},
        "sets": {"z1": [-4.0, 4.0], "eta1": [-0.5, 0.5], "eta2": [-0.5, 0.5], "u": [-5.0, 5.0]},
        "model": {"bhat": "u"},
        "internal": {"k": [-1.5, 0.0], "Q1": [[2.0, 0.0], [0.0, 1.0]], "k_c": k_c},
        "error_dynamics": {"N_L": [1.0], "D_L": [1.0], "N_ad": [1.0], "D_ad": [1.0], "T": [1.0]},
    })


@pytest.mark.slow
def test_two_dimensional_eta_printed_chain_refuted_weaker_bound_proved():
    d = design_internal(two_dim_spec(3.0), **FAST)
    np.testing.assert_allclose(d.P1, np.eye(2), atol=1e-12)      # A = diag(−1, −0.5), Q1 = diag(2, 1)
    cert = d.isps
    paper = cert.paper_chain
    # Printed (13) holds (a = Q1m + σ_min(k_c − β1) − 2 = 1 + 3 − β1 − 2 > 0) but (12) is false:
    assert paper.condition13 and paper.a == pytest.approx(2 - d.beta1)
    assert paper.holds is False and paper.witness is not None
    w = paper.witness
    # independent check at the witness: with P1 = I, dL1/dt = η1 η̇1 + η2 η̇2
    gain1 = -1.5 - d.kappa
    z1 = gain1 * w["eta1"] - w["e"]
    e1 = 0.5 * w["eta1"] + z1 + 0.025 * z1 ** 2 + 0.5 * w["eta1"] * w["eta2"]
    e2 = -0.5 * w["eta2"] + 0.2 * w["eta1"] ** 2
    dl1 = w["eta1"] * e1 + w["eta2"] * e2
    n2 = w["eta1"] ** 2 + w["eta2"] ** 2
    assert -paper.a * n2 + paper.b * w["e"] ** 2 + paper.d - dl1 < 0
    assert any("dim η > 1" in n for n in cert.notes) and any("printed (12)" in n for n in cert.notes)
    # ... while a weaker, true certificate is proved (a below the printed one) and not vacuous.
    assert cert.holds is True and cert.method == "proved"
    assert 0 < cert.a < paper.a and cert.chain.holds and cert.chain.m < paper.a
    assert cert.level_ultimate < cert.level_box
    rng = np.random.default_rng(11)
    n1, n2 = rng.uniform(-0.5, 0.5, (2, 40000))
    e = rng.uniform(*cert.e_range, 40000)
    z1 = gain1 * n1 - e
    dl1 = n1 * (0.5 * n1 + z1 + 0.025 * z1 ** 2 + 0.5 * n1 * n2) + n2 * (-0.5 * n2 + 0.2 * n1 ** 2)
    assert np.all(-cert.a * (n1 ** 2 + n2 ** 2) + cert.b * e ** 2 + cert.d - dl1 >= 0)
    # "k_c large enough" is false in 2-D: the corrected admissible set is bounded above.
    upper = d.kc_bound.intervals[-1][1]
    assert math.isfinite(upper)
    big = design_internal(two_dim_spec(2 * upper), certify=False, **FAST)
    assert not big.kc_choice.holds
    # y_d is a named Function of η ∈ R²
    f = d.reference_function
    assert (f.name(), f.name_in(), f.name_out()) == ("y_d", ["eta"], ["y_d"])
    x = np.array([0.2, -0.3])
    assert float(f(x)) == pytest.approx(float((d.k - d.kappa * d.P1 @ d.g) @ x))


# -- bad input -------------------------------------------------------------------------------
def test_non_stabilizable_pair_is_an_assumption_error():
    with pytest.raises(AssumptionError) as info:
        design_gain(np.diag([1.0, 2.0]), [1.0, 0.0], "lqr")
    assert info.value.parameter == "F, g"


def test_user_k_that_does_not_stabilise_names_internal_k():
    with pytest.raises(AssumptionError) as info:
        design_internal(paper_spec(k=[-0.5]), certify=False, **FAST)
    assert info.value.parameter == "internal.k" and "0.3" in str(info.value)


def test_c1_not_below_norm_g_is_an_assumption_error():
    raw = copy.deepcopy(example_spec("paper").raw)
    raw["plant"] = {"relative_degree": 2, "b": raw["plant"]["b"], "F": [[0.8]], "g": [0.2],
                    "delta_eta": ["0.5*z1"]}
    raw["internal"]["k"] = [-10.0]                 # F + gk = 0.8 − 2 = −1.2
    spec = load_spec(raw)
    fit = fit_sector(spec.plant, (-1.0, 1.0), spec.sets.eta, n_random=2000)
    assert fit.c1 >= 0.5 and not fit.assumption1 and "Assumption 1 fails" in fit.reason
    with pytest.raises(AssumptionError) as info:
        design_internal(spec, certify=False, **FAST)
    assert info.value.parameter == "plant.delta_eta"


def test_sector_objectives_and_independent_check():
    spec = paper_spec()
    lex = fit_sector(spec.plant, (-1.0, 1.0), spec.sets.eta, objective=["c1", "c2"], n_random=2000)
    # c1 = 0 first, then c2 = 0: |Δη| ≤ c0 needs c0 = 0.1 + 0.25 = 0.35.
    np.testing.assert_allclose(lex.c_lp, [0.35, 0.0, 0.0], atol=1e-6)
    assert lex.method == "proved"
    rng = np.random.default_rng(3)
    z1, eta = rng.uniform(-1, 1, 20000), rng.uniform(-0.5, 0.5, 20000)
    for fit in (lex, fit_sector(spec.plant, (-1.0, 1.0), spec.sets.eta, objective={"c0": 1.0, "c2": 1.0},
                                n_random=2000)):
        assert np.all(fit.c0 + fit.c1 * abs(z1) + fit.c2 * abs(eta) >= abs(0.1 * z1 ** 2 + eta ** 2))
    with pytest.raises(InputError) as info:
        fit_sector(spec.plant, (-1.0, 1.0), spec.sets.eta, objective="max")
    assert info.value.parameter == "objective"


@pytest.mark.filterwarnings("ignore:Solution may be inaccurate")
def test_infeasible_lmi_and_non_optimal_status_are_not_feasible():
    bad = design_lyapunov(np.array([[0.3, 1.0], [0.0, -1.0]]))       # not Hurwitz
    assert not bad.holds and "infeasible" in bad.status and bad.P1 is None
    capped = design_lyapunov(random_hurwitz(np.random.default_rng(1), 3), solver_options={"max_iter": 1})
    assert capped.status != "optimal" and not capped.holds
    with pytest.raises(InputError) as info:
        design_lyapunov(np.array([[-1.0]]), Q1=[[-1.0]])
    assert info.value.parameter == "internal.Q1"


def test_hidden_condition_of_eq9_is_enforced():
    # Q1 = 28 -> P1 = 20, β2σ_min(P1) = 2 ≥ 1: the factor of (9) would be negative.
    with pytest.raises(AssumptionError) as info:
        design_internal(paper_spec(Q1=[[28.0]]), certify=False, **FAST)
    assert info.value.parameter == "internal.Q1" and "hidden condition" in str(info.value)


def test_admissible_kappa_empty_when_chain_cannot_work():
    # β1 huge and c1 close to ‖g‖: no κ makes M ≻ 0 in 2-D (η2 is not reachable through g).
    P1, Q1 = np.eye(2), np.diag([2.0, 1.0])
    assert admissible_kappa(P1, Q1, [1.0, 0.0], 5.0, 0.5) == []
    bound = kc_bounds(-0.5 * Q1, P1, Q1, [1.0, 0.0], 5.0, 0.5, 0.5)
    assert bound.lower is None and "no k_c" in bound.reason


@pytest.mark.parametrize("seed", range(3))
def test_random_scalar_plants_lqr_auto_certificate_is_sound(seed):
    # η̇ = Fη + g z1 + α z1² + β η|η| with random data; k by LQR, k_c auto.  The certificate is
    # re-checked with a hand-coded closed loop at fresh random points.
    rng = np.random.default_rng(100 + seed)
    F, g = rng.uniform(-0.5, 1.0), rng.uniform(0.5, 2.0)
    alpha, beta = rng.uniform(-0.2, 0.2), rng.uniform(-0.5, 0.5)
    spec = load_spec({
        "plant": {"relative_degree": 1, "b": "u", "F": [[F]], "g": [g],
                  "delta_eta": [f"{alpha!r}*z1^2 + {beta!r}*eta*abs(eta)"]},
        "sets": {"z1": [-2.0, 2.0], "eta": [-0.5, 0.5], "u": [-5.0, 5.0]},
        "model": {"bhat": "u"}, "internal": {"k": "lqr", "k_c": "auto"},
        "error_dynamics": {"N_L": [1.0], "D_L": [1.0], "N_ad": [1.0], "D_ad": [1.0], "T": [1.0]},
    })
    d = design_internal(spec, **FAST)
    # LQR with Q = 1 and the family's R (scalar CARE 2FX − g²X²/R + 1 = 0): k = −(F + sqrt(F² + g²/R))/g
    R = d.gain.lqr_R
    assert R in LQR_WEIGHTS_R and d.kc_choice.holds
    assert d.k[0] == pytest.approx(-(F + math.sqrt(F ** 2 + g ** 2 / R)) / g, rel=1e-8)
    assert d.lyapunov.holds and d.lyapunov.exact_pd and d.P1[0, 0] == pytest.approx(1.0, abs=1e-6)
    cert = d.isps
    assert cert.holds is True and cert.method == "proved"
    eta = rng.uniform(-0.5, 0.5, 30000)
    e = rng.uniform(*cert.e_range, 30000)
    z1 = float(d.y_d_gain[0]) * eta - e
    eta_dot = F * eta + g * z1 + alpha * z1 ** 2 + beta * eta * abs(eta)
    assert np.all(-cert.a * eta ** 2 + cert.b * e ** 2 + cert.d - d.P1[0, 0] * eta * eta_dot >= 0)
    assert cert.level_ultimate < cert.level_box
