"""Tests of the KYP certificate (33)-(34) and its agreement with the exact frequency test.

The certified matrices are re-checked here independently in floating point (and the
realization against python-control); the agreement test runs >= 200 seeded random
stable systems of orders 1-10.
"""

from __future__ import annotations

import collections
import json

import control
import flint
import numpy as np
import pytest

from nmpnn_design.error_dynamics.spr.decision import spr_test
from nmpnn_design.error_dynamics.spr.kyp import kyp_certificate
from nmpnn_design.proofs.exact import ldl_pivots, prove_positive_definite


def check_certificate(k, num, den):
    """Independent float re-check of a certified result."""
    A, b, c, P, Q = k.A, k.b, k.c, k.P, k.Q
    assert np.allclose(P, P.T) and np.allclose(Q, Q.T)
    assert np.linalg.eigvalsh(P)[0] > 0 and np.linalg.eigvalsh(Q)[0] > 0
    scale = np.abs(A.T @ P).max() + np.abs(Q).max()
    assert np.abs(A.T @ P + P @ A + Q).max() <= 1e-9 * scale
    assert np.linalg.norm(P @ b - c) <= 1e-9 * np.linalg.norm(c)
    T, Pf, Qf = k.T, k.P_f, k.Q_f    # the well-conditioned delivery: P_f = T^T P T
    assert np.linalg.eigvalsh(Pf)[0] > 0 and np.linalg.eigvalsh(Qf)[0] > 0 and k.realization
    np.testing.assert_allclose(Pf, T.T @ P @ T, rtol=1e-6, atol=1e-9 * np.abs(Pf).max())
    tf = control.ss2tf(control.ss(A, b[:, None], c[None, :], 0))
    w = 1j * np.array([0.05, 0.7, 3.0, 40.0])
    np.testing.assert_allclose(tf(w), np.polyval(num, w) / np.polyval(den, w), rtol=1e-7)


@pytest.mark.parametrize("num, den", [([1], [1, 1]), ([1, 2], [1, 4, 3]), ([1, 2.99], [1, 3, 2]),
                                      ([2, 1, 3], [1, 2, 3, 1])])
def test_certified_spr_cases(num, den):
    assert spr_test(num, den).holds
    k = kyp_certificate(num, den)
    assert k.status == "certified" and k.holds and k.agrees is True
    assert k.route == "riccati" or (k.solver_status == "optimal" and k.tau > 0)
    assert k.ldl_min_pivot_P > 0 and k.ldl_min_pivot_Q > 0 and k.decay_rate > 0
    check_certificate(k, num, den)
    json.dumps(k.to_dict())


def test_first_order_certificate_by_hand():
    # 1/(s+1): A = -1, b = c = 1, so P = 1 (from P b = c) and Q = 2
    k = kyp_certificate([1], [1, 1])
    assert k.P[0, 0] == 1.0 and k.Q[0, 0] == 2.0 and k.decay_rate == pytest.approx(2.0)


@pytest.mark.parametrize("num, den, proved", [
    ([1], [1, 2, 1], True),                   # relative degree 2: c^T b = 0
    ([1], [1, -1], True),                     # not Hurwitz
    ([-1, 2], [1, 4, 3], True),               # c^T b = -1 < 0
    ([1, 3.01], [1, 3, 2], False),            # lim w^2 Re G = -0.01 < 0
    ([25, 375, 1850, 3450, 2100, 0], [1, 37, 428, 1956, 4092, 3560, 2400], False),  # paper
])
def test_infeasible_cases_carry_witness(num, den, proved):
    k = kyp_certificate(num, den)
    assert k.status == "infeasible" and not k.holds and k.agrees is True
    assert k.infeasible_proved is proved
    assert k.P is None
    freq = spr_test(num, den)
    assert k.witness_omega == freq.witness_omega and k.re_at_witness == freq.re_at_witness


def test_paper_kyp_carries_frequency_witness():
    k = kyp_certificate([25, 375, 1850, 3450, 2100, 0], [1, 37, 428, 1956, 4092, 3560, 2400])
    assert k.witness_omega == pytest.approx(0.309, abs=1e-3) and k.re_at_witness < 0


def test_weak_spr_trap_is_never_certified():
    k = kyp_certificate([1, 3], [1, 3, 2])     # boundary: sup tau = 0, not attained
    assert k.status in ("undecided", "infeasible") and k.agrees is not False


def test_relative_degree_zero_not_applicable():
    k = kyp_certificate([2, 1], [1, 1])
    assert k.status == "not_applicable" and k.agrees is None


def test_bad_kappas():
    from nmpnn_design.core.errors import InputError

    with pytest.raises(InputError):
        kyp_certificate([1], [1, 1], kappas=(0.5,))


# ---------------------------------------------------------------- rigorous PD proofs

def test_ldl_pivots_by_hand():
    M = flint.fmpq_mat(2, 2, [2, 1, 1, 2])
    assert ldl_pivots(M) == [2, flint.fmpq(3, 2)]
    M = flint.fmpq_mat(2, 2, [1, 2, 2, 1])        # eigenvalues 3, -1
    assert ldl_pivots(M) == [1, -3]
    assert prove_positive_definite(M)[0] is False


@pytest.mark.parametrize("n", [6, 14])
def test_prove_positive_definite_hilbert(n):
    # Hilbert matrices are positive definite and very ill conditioned (cond ~ 1e18 at n = 14)
    H = flint.fmpq_mat(n, n, [flint.fmpq(1, i + j + 1) for i in range(n) for j in range(n)])
    ok, low, method = prove_positive_definite(H)
    assert ok and low > 0
    assert ("exact" in method) is (n <= 12)
    assert prove_positive_definite(-H)[0] is False
    # H - lambda_min-ish shift makes it indefinite
    shift = flint.fmpq_mat(n, n, [flint.fmpq(1, 10 ** 6) if i == j else 0
                                  for i in range(n) for j in range(n)])
    assert prove_positive_definite(H - shift)[0] is False


# ---------------------------------------------------------------- agreement on random systems

def random_system(rng, n):
    """A + A^T < 0; c = b + t |b| w with t ~ U(0, 1.5): t small -> SPR (P = I works when
    t = 0), t large -> mostly not SPR."""
    M, K = rng.normal(size=(n, n)), rng.normal(size=(n, n))
    A = -(M @ M.T / n + 0.1 * np.eye(n)) + (K - K.T)
    b, w = rng.normal(size=n), rng.normal(size=n)
    c = b + rng.uniform(0, 1.5) * np.linalg.norm(b) * w / np.linalg.norm(w)
    tf = control.ss2tf(control.ss(A, b[:, None], c[None, :], 0))
    return np.ravel(tf.num[0][0]), np.ravel(tf.den[0][0])


BAND = 1e-6   # |margin| / (|G(0)| + |lim w^2 Re G|) below this counts as "boundary"


@pytest.mark.slow
def test_exact_test_and_kyp_agree_on_240_random_systems():
    rng = np.random.default_rng(12345)
    counts = collections.Counter()
    orders = set()
    for i in range(240):
        n = 1 + i % 10
        num, den = random_system(rng, n)
        res = spr_test(num, den)
        k = kyp_certificate(num, den, frequency=res)
        orders.add(res.reduced.order)
        counts[(res.holds, k.status)] += 1
        assert k.agrees is not False, (num, den, res.reason, k.reason)
        if k.status == "undecided":
            ref = abs(res.limit_at_infinity) + abs(num[-1] / den[-1])
            assert abs(res.margin) < BAND * ref, (num, den, k.reason)
        if k.status == "certified":
            check_certificate(k, num, den)
    spr = sum(v for (s, _), v in counts.items() if s)
    assert spr >= 50 and 240 - spr >= 50, counts
    assert counts[(True, "certified")] + counts[(False, "infeasible")] >= 235, counts
    assert orders == set(range(1, 11))


def test_order_40_certificate_riccati_route_in_well_conditioned_coordinates():
    # issue 13: the SDP took 3-4.5 s and its companion-form P failed a float eigenvalue check
    rng = np.random.default_rng(40)
    n = 40
    M, K = rng.normal(size=(n, n)), rng.normal(size=(n, n))
    A = -(M @ M.T / n + 0.1 * np.eye(n)) + (K - K.T)
    b = rng.normal(size=n)
    tf = control.ss2tf(control.ss(A, b[:, None], b[None, :], 0))
    num, den = np.ravel(tf.num[0][0]), np.ravel(tf.den[0][0])
    with pytest.warns(UserWarning, match="span"):
        k = kyp_certificate(num, den)
    assert k.status == "certified" and k.route == "riccati" and k.method == "proved"
    assert k.agrees is True and "modal" in k.realization
    assert np.linalg.eigvalsh(k.P_f)[0] > 0 and np.linalg.eigvalsh(k.Q_f)[0] > 0
    assert k.T.shape == (n, n) and k.decay_rate > 0


@pytest.mark.parametrize("n", [20, 40])
def test_a_diagonal_realization_is_certified_in_its_own_coordinates(n):
    """Issue 21 item 5: A = −diag(1..n), b = 1, c = b/n has the certificate P = I/n in the given coordinates;
    its exact TF spans 1e19 (n = 20) to 1e48 (n = 40), where the companion route raised Clarabel's SolverError.
    The certificate is found and proved there (the time is in benchmarks/bench_kyp_given_coordinates.py)."""
    A = -np.diag(np.arange(1.0, n + 1))
    b = np.ones((n, 1))
    k = kyp_certificate(control.ss(A, b, b.T / n, 0))
    assert k.status == "certified" and k.route == "riccati" and k.realization == "the given state-space realization"
    assert k.agrees is True and k.frequency.holds is True
    assert np.array_equal(k.A, A) and np.array_equal(k.b, b.ravel())
    P, Q = k.P, k.Q
    assert np.allclose(P @ b.ravel(), b.ravel() / n, rtol=0, atol=1e-15)          # P b = c (exactly, shown as floats)
    assert np.linalg.eigvalsh(P)[0] > 0 and np.linalg.eigvalsh(Q)[0] > 0
    assert np.allclose(Q, -(A.T @ P + P @ A))
    sys_ = k.to_control()
    assert np.array_equal(sys_.A, A)


def test_a_failing_solver_is_an_undecided_verdict_with_its_reason(monkeypatch):
    """Issue 21 item 5: when the float candidate fails and Clarabel raises on every kappa, the certificate is
    undecided (holds None) and the reason names the solver failure; nothing is raised."""
    from nmpnn_design.core.errors import SolverError
    from nmpnn_design.error_dynamics.spr import kyp as spr_kyp
    from nmpnn_design.error_dynamics.spr import routes as spr_routes

    def failing(*args, **kwargs):
        raise SolverError("Clarabel failed on the KYP LMI: injected")
    for module in (spr_kyp, spr_routes):                   # the float candidate, wherever it is used
        monkeypatch.setattr(module, "_pr_riccati", lambda *a: None)
    monkeypatch.setattr(spr_kyp, "_solve_kyp_lmi", failing)
    k = kyp_certificate([1, 1], [1, 3, 2])
    assert k.holds is None and k.status == "undecided" and "injected" in k.reason
    assert k.frequency.holds is True                                            # the exact verdict stands


def test_a_tune_candidate_whose_kyp_solver_fails_is_evaluated_undecided_not_unbuilt(monkeypatch):
    from nmpnn_design.core.errors import SolverError
    from nmpnn_design.error_dynamics.spr import kyp as spr_kyp
    from nmpnn_design.error_dynamics.spr import routes as spr_routes
    from nmpnn_design.tuning import tune

    def failing(*args, **kwargs):
        raise SolverError("Clarabel failed on the KYP LMI: injected")
    for module in (spr_kyp, spr_routes):                   # the float candidate, wherever it is used
        monkeypatch.setattr(module, "_pr_riccati", lambda *a: None)
    monkeypatch.setattr(spr_kyp, "_solve_kyp_lmi", failing)
    r = tune("van_de_vusse", workers=1, budget=5, population=5, points=3, final_points=3, finish=False,
             parameters=["gamma_w"])
    assert r.unbuilt == 0 and all(c.built for c in r.history)
    assert all(c.verdicts["section42.kyp"] == "undecided" and not c.feasible for c in r.history)
    assert r.infeasibility["section42.kyp"] == r.evaluations
