"""One independent check per erratum of docs/errata.md (hand derivations, numpy only).

These tests do not use the design modules: they check the paper's claims
themselves, so that the errata list stays true whatever the toolbox does.
"""

import math

import numpy as np
import pytest
from helpers import example_spec
from scipy.linalg import solve_continuous_lyapunov

from nmpnn_design.core.errors import SpecError
from nmpnn_design.model.examples import example_path
from nmpnn_design.model.spec import load_spec


def test_erratum1_printed_plant_is_affine_and_its_derivative_is_not_the_printed_one():
    printed = example_spec("paper_affine").plant
    nonaffine = example_spec("paper").plant
    rng = np.random.default_rng(0)
    for z1, z2, eta, u in rng.uniform(-1.5, 1.5, size=(40, 4)):
        claimed = 1 + z1 ** 2 * math.exp(-z1 ** 2 * u)          # the paper's printed db/du
        printed_du = float(printed.db_du_function([z1, z2], eta, u))
        nonaffine_du = float(nonaffine.db_du_function([z1, z2], eta, u))
        assert printed_du == pytest.approx(1 - math.exp(-z1 ** 2), abs=1e-14)
        assert nonaffine_du == pytest.approx(claimed, rel=1e-13)
    # the printed reading is affine: d2b/du2 = 0; its db/du vanishes at z1 = 0
    assert float(printed.db_du_function([0.0, 0.3], 0.1, 2.0)) == 0.0


def test_erratum2_negative_k_c_violates_theorem1_and_destabilises_the_linearisation():
    # Scalar example: F + g k = 0.8 - 1.5 = -0.7.  Theorem 1 needs k_c > beta1 = c2 + c1|k| >= 0,
    # so k_c = -4 violates it for every sector fit.  With Q1 = 1 the Lyapunov equation
    # 2 (-0.7) P1 = -1 gives P1 = 1/1.4, and (9) as printed reads
    # v = -k_c * P1 eta / (1 - beta2 P1) = 4 P1 eta / (1 - beta2 P1), beta2 = c1 / |g| >= 0.
    A, P1 = -0.7, 1 / 1.4
    for beta2 in (0.0, 0.05, 0.2, 0.5):                     # any admissible beta2 (beta2 P1 < 1)
        gain = -(-4.0) * P1 / (1 - beta2 * P1)
        assert A + gain > 0                                   # linearised eta-dynamics unstable
    # the same formula with a k_c satisfying k_c > beta1 >= 0 is stabilising
    assert A + (-2.0) * P1 < 0


def test_erratum3_the_law_for_w_needs_psi_f_not_Psi_f():
    # Lemma 1: u_ad(w*, V*) - u_ad(w, V) = w~' psi + w' sigma'(V' zeta) V~' zeta + O(|V~|^2)
    # with psi = sigma - sigma' V' zeta in R^m, Psi = zeta w' sigma' in R^{n_zeta x m}.
    rng = np.random.default_rng(3)
    m, nz = 20, 7
    zeta = np.r_[1.0, rng.normal(size=nz - 1)]
    V, w = rng.normal(size=(nz, m)) * 0.3, rng.normal(size=m)
    s = np.tanh(V.T @ zeta)
    ds = np.diag(1 - s ** 2)
    psi = s - ds @ V.T @ zeta
    Psi = np.outer(zeta, w @ ds)
    assert psi.shape == w.shape                   # dw/dt = gamma e psi_f is well formed
    assert Psi.shape == (nz, m) != w.shape        # dw/dt = gamma e Psi_f (as printed) is not
    # Psi is the coefficient of V~ (a matrix, like V): tr(V~' Psi) against a finite difference
    Vt = rng.normal(size=(nz, m)) * 1e-6
    du = w @ np.tanh((V + Vt).T @ zeta) - w @ s
    assert du == pytest.approx(np.trace(Vt.T @ Psi), rel=1e-4)


def test_erratum4_quadratic_term_is_minus_half_Q1m_and_the_scalar_step_fails_in_2d():
    rng = np.random.default_rng(4)
    for _ in range(20):
        n = 3
        A = rng.normal(size=(n, n)) - 3 * n * np.eye(n)        # Hurwitz
        Q1 = np.eye(n)
        P1 = solve_continuous_lyapunov(A.T, -Q1)                # A'P1 + P1 A = -Q1
        eta = rng.normal(size=n)
        dL1 = 0.5 * (eta @ P1 @ (A @ eta)) * 2                  # d/dt (1/2 eta' P1 eta)
        assert dL1 == pytest.approx(-0.5 * eta @ Q1 @ eta, rel=1e-9)   # not -eta' Q1 eta
    # With dim eta = 2, the step |g' w| = |g| |w| fails: pick eta with g' P1 eta = 0.
    # Then v(eta) of (9) is 0 and the claimed decrease term -k_c |w|^2 / sigma(P1) is absent.
    g = np.array([1.0, 0.0])
    P1 = np.array([[2.0, 0.5], [0.5, 1.0]])
    eta = np.array([0.5, -2.0])                                 # g' P1 eta = 2*0.5 + 0.5*(-2) = 0
    w = P1 @ eta
    assert g @ w == pytest.approx(0.0)
    assert np.linalg.norm(w) > 0.1                              # |g||w| > 0 = |g' w|


def test_erratum5_the_u_range_must_be_given():
    import tomllib
    raw = tomllib.loads(example_path("paper").read_text())
    del raw["sets"]["u"]
    with pytest.raises(SpecError, match="bounded u-range"):
        load_spec(raw)
