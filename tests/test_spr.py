"""Tests of the exact SPR test, the SPR synthesis, the plots and the ``spr`` command.

Known answers are derived by hand in the comments (p(x) = Re[N(jw) D(-jw)], x = w^2).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nmpnn_design.core.errors import InputError
from nmpnn_design.error_dynamics.linear import error_dynamics
from nmpnn_design.error_dynamics.spr.decision import spr_test
from nmpnn_design.error_dynamics.spr.kyp import kyp_certificate
from nmpnn_design.error_dynamics.spr.plots import plot_nyquist, plot_real_part
from nmpnn_design.error_dynamics.spr.synthesis import synthesize_spr

PAPER_GBAR = ([25, 375, 1850, 3450, 2100, 0], [1, 37, 428, 1956, 4092, 3560, 2400])


def re_g(num, den, w):
    s = 1j * np.asarray(w, dtype=float)
    return (np.polyval(num, s) / np.polyval(den, s)).real


# ---------------------------------------------------------------- SPR known answers

@pytest.mark.parametrize("num, den, margin, limit", [
    # 1/(s+1): Re = 1/(1+x), (1+x) Re = 1 everywhere; w^2 Re -> 1
    ([1], [1, 1], 1.0, 1.0),
    # (s+2)/((s+1)(s+3)): p = 6 + 2x, q = (x+1)(x+9): (1+x) p/q = (6+2x)/(x+9) >= 2/3 at x=0
    ([1, 2], [1, 4, 3], 2 / 3, 2.0),
    # relative degree 0: (2s+1)/(s+1): Re = (1+2x)/(1+x) >= 1 (at w = 0), G(inf) = 2
    ([2, 1], [1, 1], 1.0, 2.0),
    # relative degree 0: (s+2)/(s+1): Re = (2+x)/(1+x) > 1, infimum 1 only at infinity
    ([1, 2], [1, 1], 1.0, 1.0),
    # constant G = 3
    ([3], [1], 3.0, 3.0),
])
def test_spr_known_cases(num, den, margin, limit):
    res = spr_test(num, den)
    assert res.holds and res.is_weak_spr and res.is_pr and res.hurwitz
    assert res.failed_condition is None and res.witness_omega is None
    assert res.margin == pytest.approx(margin, rel=1e-12)
    assert res.limit_at_infinity == pytest.approx(limit, rel=1e-12)
    w = np.logspace(-3, 3, 2000)
    assert np.all(re_g(num, den, w) > 0)


def test_weak_spr_trap_fails_only_at_infinity():
    # (s+3)/((s+1)(s+2)): p(x) = 3(2 - x) + x*3 = 6 exactly, so Re G(jw) = 6/|D(jw)|^2 > 0
    # for every finite w, but w^2 Re G(jw) = 6 w^2/((2-w^2)^2 + 9 w^2) -> 0: not SPR.
    num, den = [1, 3], [1, 3, 2]
    res = spr_test(num, den)
    assert res.p_x == (6,)
    assert not res.holds and res.is_weak_spr and res.is_pr
    assert res.failed_condition == "infinity"
    assert res.limit_at_infinity == 0.0 and res.margin == pytest.approx(0.0, abs=1e-15)
    assert res.witness_omega is None
    w = np.logspace(-3, 4, 3000)
    assert np.all(re_g(num, den, w) > 0)
    assert 1e8 * re_g(num, den, 1e4) == pytest.approx(6e-8, rel=1e-3)   # w^2 Re G -> 0
    # independent check of "not SPR": G(s - eps) has p_eps(x) = const - eps x < 0 for large x
    eps = 1e-3
    shift = np.poly1d([1, -eps])
    shifted = spr_test(np.poly1d([1, 3])(shift).coeffs, np.poly1d([1, 3, 2])(shift).coeffs)
    assert not shifted.is_pr


@pytest.mark.parametrize("num, den, failed", [
    ([1], [1, 0], "hurwitz"),             # 1/s: Re = 0, PR (pole at 0, residue 1)
    ([1, 0], [1, 0, 1], "hurwitz"),       # s/(s^2+1): lossless, residues 1/2 at +-j
    ([1, 0, 1], [1, 2, 1], "re_positive"),  # (s^2+1)/(s+1)^2: Re = (1-x)^2/(1+x)^2, zero at w=1
    ([1, 1], [1, 0], "hurwitz"),          # (s+1)/s: Re = 1
])
def test_pr_but_not_spr(num, den, failed):
    res = spr_test(num, den)
    assert res.is_pr and not res.holds and res.failed_condition == failed


def test_pr_touching_zero_has_witness_at_the_touching_frequency():
    res = spr_test([1, 0, 1], [1, 2, 1])
    assert res.witness_omega == pytest.approx(1.0, rel=1e-12)
    assert res.re_at_witness == pytest.approx(0.0, abs=1e-15)
    assert res.touching_omegas and res.touching_omegas[0] == pytest.approx(1.0)
    assert not res.violation_bands and not res.is_weak_spr


@pytest.mark.parametrize("num, den", [
    ([-1, 0], [1, 0, 1]),     # -s/(s^2+1): negative residue
    ([1], [1, 0, 1]),         # 1/(s^2+1): relative degree 2
    ([1], [1, 0, 0]),         # 1/s^2: double pole
    ([1], [1, 1, 0, 0]),      # 1/(s^2 (s+1))
])
def test_not_pr(num, den):
    res = spr_test(num, den)
    assert not res.is_pr and not res.holds


@pytest.mark.parametrize("num, den", [([1], [1, -1]), ([1, 1], [1, -1, 1]), ([1, 2], [1, 1, -2])])
def test_non_hurwitz_denominators(num, den):
    res = spr_test(num, den)
    assert not res.hurwitz and not res.holds and not res.is_pr
    assert res.failed_condition == "hurwitz"
    assert res.witness_root is not None and res.witness_root.real > 0
    assert res.margin <= 0


def test_relative_degree_two_with_witness():
    # 1/(s+1)^2: Re = (1 - x)/(1 + x)^2 < 0 for w > 1
    res = spr_test([1], [1, 2, 1])
    assert not res.holds and res.failed_condition == "relative_degree"
    assert res.witness_omega > 1 and res.re_at_witness < 0
    assert res.re_at_witness == pytest.approx(re_g([1], [1, 2, 1], res.witness_omega))
    assert res.violation_bands[0][0] == pytest.approx(1.0)


def test_non_minimum_phase_relative_degree_zero():
    # (s-1)/(s+1): Re = (x - 1)/(x + 1) < 0 for w < 1, witness at w = 0 with Re = -1
    res = spr_test([1, -1], [1, 1])
    assert not res.holds and res.failed_condition == "re_positive"
    assert res.witness_omega == 0.0 and res.re_at_witness == pytest.approx(-1.0)
    assert res.violation_bands == ((0.0, pytest.approx(1.0)),)


def test_cancellations():
    res = spr_test([1, 1], [1, 3, 2])                 # (s+1)/((s+1)(s+2)) = 1/(s+2)
    assert res.holds and res.reduced.den == (1, 2) and res.reduced.num == (1,)
    assert res.cancelled == (1, 1)
    res = spr_test([1, 2, 1], [1, 6, 11, 6])          # (s+1)^2/((s+1)(s+2)(s+3))
    assert res.holds                                 # p = 6 + 4x for (s+1)/((s+2)(s+3))
    hidden = spr_test([1, -1], [1, 1, -2])            # (s-1)/((s-1)(s+2))
    assert not hidden.holds and hidden.failed_condition == "hidden_mode"
    assert not hidden.hidden_modes_stable and hidden.witness_root.real == pytest.approx(1.0)


@pytest.mark.parametrize("num, den", [([1, 0, 1], [1, 1]), ([1, 2, 3], [2])])
def test_non_proper_input_is_input_error(num, den):
    with pytest.raises(InputError, match="improper"):
        spr_test(num, den)


def test_bad_input_errors():
    with pytest.raises(InputError):
        spr_test([1], [0, 0])
    with pytest.raises(InputError):
        spr_test([1, math.nan], [1, 1])
    with pytest.raises(InputError):
        spr_test([1], [1, 1], omega_ref=-1.0)


# ---------------------------------------------------------------- closed-form families

@settings(max_examples=60, deadline=None)
@given(z=st.integers(-20, 40), p1=st.integers(1, 15), p2=st.integers(1, 15))
def test_second_order_family_closed_form(z, p1, p2):
    # (s+z)/((s+p1)(s+p2)): p(x) = z p1 p2 + x (p1 + p2 - z); SPR iff 0 < z < p1 + p2
    res = spr_test([1, z], [1, p1 + p2, p1 * p2])
    assert res.holds is (0 < z < p1 + p2)
    assert res.is_weak_spr is (0 < z <= p1 + p2)
    assert res.limit_at_infinity == pytest.approx(p1 + p2 - z)   # lim w^2 Re G


@settings(max_examples=60, deadline=None)
@given(b1=st.integers(-5, 5), b0=st.integers(-5, 5), a=st.integers(1, 9))
def test_first_order_family_closed_form(b1, b0, a):
    # (b1 s + b0)/(s + a): Re = (a b0 + b1 x)/(a^2 + x); SPR iff b0 > 0 and b1 >= 0
    if b1 == 0 and b0 == 0:
        return
    if b1 != 0 and b0 * 1 == b1 * a:       # cancellation: G = b1 constant
        assert spr_test([b1, b0], [1, a]).holds is (b1 > 0)
        return
    assert spr_test([b1, b0], [1, a]).holds is (b0 > 0 and b1 >= 0)


def test_margin_against_dense_grid_on_random_systems():
    rng = np.random.default_rng(7)
    for _ in range(25):
        n = rng.integers(1, 7)
        den = np.poly(-rng.uniform(0.2, 5, size=n))
        num = np.atleast_1d(np.poly(-rng.uniform(0.2, 5, size=n - 1))) * rng.uniform(0.5, 2)
        res = spr_test(num, den)
        w = np.concatenate([[0.0], np.logspace(-3, 4, 40000)])
        grid_min = np.min((1 + w ** 2) * re_g(num, den, w))
        grid_min = min(grid_min, res.limit_at_infinity)
        assert res.margin <= grid_min + 1e-9 * max(1, abs(grid_min))
        assert res.margin == pytest.approx(grid_min, rel=1e-4, abs=1e-9)
        assert res.holds is (res.margin > 0)


# ---------------------------------------------------------------- the paper's design

def test_paper_gbar_is_not_spr_with_witness():
    res = spr_test(*PAPER_GBAR)
    assert not res.holds and res.hurwitz and res.failed_condition == "re_positive"
    # Gbar(0) = 0 (the s of D_L): Re Gbar(j0) = 0, and Re < 0 just above 0
    assert res.p_x[-1] == 0
    assert res.witness_omega == pytest.approx(0.30899, abs=1e-4)   # argmin Re Gbar(jw)
    assert res.re_at_witness == pytest.approx(re_g(*PAPER_GBAR, res.witness_omega), rel=1e-9)
    assert res.re_at_witness == pytest.approx(-0.0071349, abs=1e-7)
    w = np.linspace(1e-3, 0.5, 100001)
    assert res.re_at_witness <= re_g(*PAPER_GBAR, w).min() + 1e-12
    (lo, hi), = res.violation_bands
    assert lo == 0.0 and hi == pytest.approx(0.42436, abs=1e-4)
    w = np.logspace(-3, np.log10(hi) - 1e-3, 500)
    assert np.all(re_g(*PAPER_GBAR, w) < 0)
    w = np.logspace(np.log10(hi) + 1e-3, 4, 2000)
    assert np.all(re_g(*PAPER_GBAR, w) > 0)
    assert res.limit_at_infinity == pytest.approx(25 * 37 - 375)   # b1 a1 - b2 = 550


def test_paper_error_dynamics_pipeline():
    ed = error_dynamics(2, ([18, 16, 12], [1, 7, 0]), ([50, 300, 300], [1, 30, 200]), [0.5, 1])
    assert [float(c) for c in ed.Gbar.num] == PAPER_GBAR[0]
    assert [float(c) for c in ed.Gbar.den] == PAPER_GBAR[1]
    assert not spr_test(ed.Gbar).holds


# ---------------------------------------------------------------- synthesis

@pytest.mark.slow
def test_synthesis_paper_impossible_and_leaky_remedy_certified():
    out = synthesize_spr(2, ([18, 16, 12], [1, 7, 0]), [1, 30, 200], dc_gain=1.5)
    assert not out.holds and out.N_ad is None
    assert "D_L(0) = 0" in out.reason
    fix = out.remedy
    assert fix["epsilon"] == pytest.approx(0.01)
    assert fix["D_L"] == pytest.approx([1.0, 7.01, 0.07])
    design = fix["design"]
    assert design.holds
    # independent re-check: build Gbar from the proposed polynomials and test it again
    ed = error_dynamics(2, ([18, 16, 12], fix["D_L"]), (design.N_ad, [1, 30, 200]), design.T)
    assert ed.closed_loop.holds and ed.filter.holds and ed.degree_rule_holds
    assert ed.gad_dc == pytest.approx(1.5, rel=1e-6)
    res = spr_test(ed.Gbar)
    assert res.holds
    # the margin is bounded by Re Gbar(j0) = Gbar(0) = G_ad(0) D_L(0)/N_L(0) = 1.5*0.07/12
    gbar0 = 1.5 * 0.07 / 12
    assert res.margin <= gbar0 + 1e-12 and res.margin == pytest.approx(gbar0, rel=1e-3)
    assert kyp_certificate(ed.Gbar, frequency=res).status == "certified"
    # margins grow with epsilon along the ladder
    margins = [row["margin"] for row in fix["ladder"]]
    assert all(a < b for a, b in zip(margins, margins[1:]))
    json.dumps(out.to_dict())


def test_synthesis_rhp_zero_of_D_L_is_impossible():
    out = synthesize_spr(2, ([18, 16, 12], [1, 6, -7]), [1, 30, 200], remedy=False)
    assert not out.holds and "right half-plane" in out.reason


def test_synthesis_unstable_closed_loop_is_impossible():
    out = synthesize_spr(2, ([1], [1, 1]), [1, 3], remedy=False)   # s^3 + s^2 + 1
    assert not out.holds and "not Hurwitz" in out.reason


def test_synthesis_relative_degree_one():
    # r = 1, L = 4/(s+1): closed loop s^2 + s + 4, T = 1, deg N_ad = 1
    out = synthesize_spr(1, ([4], [1, 1]), [1, 5], dc_gain=1.0, tau_grid=[1.0])
    assert out.holds and out.T == (1.0,)
    res = spr_test(np.polymul([1, 1], out.N_ad), np.polymul([1, 5], [1, 1, 4]))
    assert res.holds and res.margin == pytest.approx(out.margin)


def test_synthesis_bad_input():
    with pytest.raises(InputError):
        synthesize_spr(0, ([1], [1, 1]), [1, 5])
    with pytest.raises(InputError):
        synthesize_spr(2, ([1], [1, 1]), [1, 5], dc_gain=0.0)
    with pytest.raises(InputError):
        synthesize_spr(2, ([1], [1, 1]), [1, 5], T_degree=5)


# ---------------------------------------------------------------- plots

def test_plots_mark_bands_and_witness():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = spr_test(*PAPER_GBAR)
    fig = plot_real_part(*PAPER_GBAR, result=res)
    ax = fig.axes[0]
    assert len(ax.patches) == len(res.violation_bands) == len(fig.artists["bands"]) == 1
    xs = [line.get_xdata() for line in ax.lines if line.get_marker() == "o"]
    assert xs and xs[0][0] == pytest.approx(res.witness_omega)
    plt.close(fig.figure)
    fig = plot_nyquist(*PAPER_GBAR, result=res)
    assert fig.axes[0].get_title().startswith("Nyquist") and len(fig.artists["points"]) == 1
    plt.close(fig.figure)


# ---------------------------------------------------------------- command line

def cli(argv):
    from nmpnn_design.cli import main

    return main(argv)


def test_cli_json_spr(capsys):
    assert cli(["spr", "--num", "1 2", "--den", "1 4 3", "--json", "-"]) == 0
    out = json.loads(capsys.readouterr().out)
    spr = out["spr"]            # SPRResult.to_dict(), KYPResult.to_dict(): one JSON shape each
    for key in ("holds", "method", "reason", "witness", "hurwitz", "witness_omega", "re_at_witness", "margin"):
        assert key in spr
    assert spr["holds"] is True and spr["hurwitz"] is True and spr["method"] == "exact"
    assert spr["margin"] == pytest.approx(2 / 3)
    assert out["kyp"]["holds"] is True
    P, Q = np.array(out["kyp"]["P"]), np.array(out["kyp"]["Q"])
    assert np.all(np.linalg.eigvalsh(P) > 0) and np.all(np.linalg.eigvalsh(Q) > 0)


def test_cli_json_not_spr(capsys):
    num = " ".join(str(c) for c in PAPER_GBAR[0])
    den = ",".join(str(c) for c in PAPER_GBAR[1])
    assert cli(["spr", "--num", num, "--den", den, "--json", "-"]) == 0
    out = json.loads(capsys.readouterr().out)
    spr = out["spr"]
    assert spr["holds"] is False and out["kyp"]["holds"] is False and out["kyp"]["P"] is None
    assert spr["witness_omega"] == pytest.approx(0.30899, abs=1e-4)
    assert spr["re_at_witness"] < 0 and spr["margin"] < 0


def test_cli_human_summary(capsys):
    assert cli(["spr", "--num", "1 3", "--den", "1 3 2"]) == 0
    text = capsys.readouterr().out
    assert "SPR: False" in text and "weak SPR: True" in text


@pytest.mark.parametrize("argv", [
    ["spr", "--num", "1 0 1", "--den", "1 1"],
    ["spr", "--num", "1 x", "--den", "1 1"],
    ["spr", "--num", "1"],
    ["spr"],
    ["spr", "paper", "--num", "1", "--den", "1 1"],
])
def test_cli_bad_input_exit_2(argv, capsys):
    assert cli(argv) == 2


def test_cli_spec_paper(capsys, tmp_path):
    png = tmp_path / "re.png"
    assert cli(["spr", "paper", "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "SPR: False" in text and "D_L(0) = 0" in text
    assert png.exists() and (tmp_path / "re_nyquist.png").exists()
    assert cli(["spr", "paper", "--json", "-"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["spr"]["holds"] is False and out["checks"]["closed_loop_hurwitz"] is True
    assert out["error_dynamics"]["p"] == 6


@pytest.mark.slow
def test_cli_spec_synthesize_json(capsys):
    assert cli(["spr", "paper", "--synthesize", "--json", "-"]) == 0
    out = json.loads(capsys.readouterr().out)
    synth = out["synthesis"]
    assert synth["feasible"] is False and synth["remedy"]["epsilon"] == pytest.approx(0.01)
    assert synth["remedy"]["design"]["feasible"] is True


# ---------------------------------------------------------------- state-space input (issue 13)

def _ss_system(n, rng, c_of_b):
    """A + A^T < 0 (so P = I with c = b proves SPR; c = -b gives Re G(j0) = b^T A^{-1} b < 0)."""
    M, K = rng.normal(size=(n, n)), rng.normal(size=(n, n))
    A = -(M @ M.T / n + 0.1 * np.eye(n)) + (K - K.T)
    b = rng.normal(size=n)
    return A, b, c_of_b(b)


@pytest.mark.parametrize("n", [40, 100])
def test_state_space_high_order_decided_exactly(n):
    from nmpnn_design.error_dynamics.spr.decision import spr_test_ss

    rng = np.random.default_rng(n)
    A, b, c = _ss_system(n, rng, lambda b: b)
    res = spr_test_ss(A, b, c)
    assert res.holds and res.method == "exact" and res.route == "kyp-certificate"
    assert res.limit_at_infinity == pytest.approx(-c @ A @ b, rel=1e-12)
    res = spr_test_ss(A, b, -b)
    assert res.holds is False and res.method == "exact" and res.route == "witness"
    w = res.witness_omega   # independent float re-evaluation of the witness
    assert (-b @ np.linalg.solve(1j * w * np.eye(n) - A, b)).real < 0
    assert res.re_at_witness < 0


def test_state_space_python_control_input_and_relative_degree():
    import control

    from nmpnn_design.error_dynamics.spr.decision import spr_test_ss

    A = np.array([[0.0, 1.0], [-2.0, -3.0]])
    sys = control.ss(A, [[0.0], [1.0]], [[1.0, 0.0]], 0)   # 1/(s^2 + 3s + 2): degree 2
    res = spr_test(sys)
    assert res.holds is False and res.route == "relative-degree" and res.relative_degree == 2
    sys = control.ss(A, [[0.0], [1.0]], [[2.0, 1.0]], 0)   # (s + 2)/((s+1)(s+2)) = 1/(s+1)
    res = spr_test_ss(sys)
    assert res.holds and res.route == "kyp-certificate"
    # d != 0 and hidden modes go to the full exact test on the exact TF of the realization
    res = spr_test_ss(A, [0.0, 1.0], [2.0, 1.0], d=0.5)
    assert res.holds and res.route == "sturm" and res.G.den == (1, 3, 2)


def test_state_space_agrees_with_exact_tf_test_on_random_small_systems():
    from nmpnn_design.error_dynamics.spr.decision import spr_test_ss
    from nmpnn_design.error_dynamics.transfer import _ss_exact, _ss_transfer_function

    rng = np.random.default_rng(7)
    routes, verdicts = set(), set()
    for i in range(60):
        n = 1 + i % 5
        A = rng.normal(size=(n, n)) - (1.5 if i % 3 else 0.2) * np.eye(n)
        b, w = rng.normal(size=n), rng.normal(size=n)
        c = b + (0.1 * (i % 7)) * w       # sweeps across the SPR boundary
        res = spr_test_ss(A, b, c)
        ref = spr_test(_ss_transfer_function(*_ss_exact(A, b, c, 0)))
        assert res.holds == ref.holds and res.method == "exact", (A, b, c, res.reason, ref.reason)
        routes.add(res.route)
        verdicts.add(res.holds)
    assert verdicts == {True, False} and {"kyp-certificate", "witness"} <= routes


def test_wide_coefficient_span_warns():
    with pytest.warns(UserWarning, match="span"):
        res = spr_test([1], [1, 1e8, 1e16])    # poles near -1e8: span 1e16
    assert res.route == "sturm"


# ---------------------------------------------------------------- float proofs (issue 13, item 5)

def _exact_product(A, B):
    from fractions import Fraction
    return [[sum(Fraction(A[i, k]) * Fraction(B[k, j]) for k in range(A.shape[1]))
             for j in range(B.shape[1])] for i in range(A.shape[0])]


def test_enclose_product_contains_the_exact_products():
    from fractions import Fraction

    from nmpnn_design.proofs.exact import enclose_product

    rng = np.random.default_rng(3)
    for scale in (1.0, 1e-150, 1e150):
        A, B = scale * rng.normal(size=(6, 7)), rng.normal(size=(7, 5)) / scale
        Ar, Br = 1e-9 * np.abs(A), np.zeros_like(B)
        C, R = enclose_product(A, Ar, B, Br)
        exact = _exact_product(A, B)
        # the corners A +- Ar are members of the enclosure: their exact products must lie in it
        for Ap in (A, A + Ar, A - Ar):
            ex = _exact_product(Ap, B) if Ap is not A else exact
            assert all(abs(ex[i][j] - Fraction(C[i, j])) <= Fraction(R[i, j])
                       for i in range(6) for j in range(5))
        C0, R0 = enclose_product(A, np.zeros_like(A), B, Br)   # point data: R0 ~ n u |A||B|
        assert np.all(R0 <= 1e-14 * (np.abs(A) @ np.abs(B)) + 1e-290)


def test_prove_spd_float_proves_fails_and_leaves_the_near_singular_case_to_exact_ldl():
    from nmpnn_design.proofs.exact import prove_positive_definite, prove_spd_float

    rng = np.random.default_rng(1)
    M = rng.normal(size=(30, 30))
    S = M @ M.T + 0.1 * np.eye(30)
    assert prove_spd_float(S, np.zeros_like(S))[0]
    assert prove_spd_float(1e-200 * S, np.zeros_like(S))[0]        # power-of-two scaling
    # indefinite, and an enclosure wider than the smallest eigenvalue: no proof
    assert not prove_spd_float(S - 2 * np.linalg.eigvalsh(S)[0] * np.eye(30), 0 * S)[0]
    lam = np.linalg.eigvalsh(S)[0]
    assert not prove_spd_float(S, np.full_like(S, 2 * lam / 30))[0]
    assert prove_spd_float(S, np.full_like(S, 0.5 * lam / 30))[0]
    # [[1, 1 - e], [1 - e, 1]] has lambda_min = e: e = 2^-52 is below the rounding cost of the
    # float proof (c ~ 3u tr = 6.7e-16), so it fails there, and exact LDL^T proves it
    for e, float_ok in ((2.0 ** -52, False), (2.0 ** -40, True)):
        N = np.array([[1.0, 1.0 - e], [1.0 - e, 1.0]])
        assert prove_spd_float(N, np.zeros_like(N))[0] is float_ok
        assert prove_positive_definite(N)[0]


def test_verified_solve_encloses_the_exact_solution_and_rejects_singular_systems():
    import flint

    from nmpnn_design.proofs.exact import fmpq_matrix, verified_solve

    rng = np.random.default_rng(4)
    M, b = rng.normal(size=(8, 8)) + 4 * np.eye(8), rng.normal(size=8)
    x, rad = verified_solve(M, np.zeros_like(M), b, np.zeros_like(b))
    exact = fmpq_matrix(M).solve(fmpq_matrix(b[:, None]))
    assert all(abs(exact[i, 0] - flint.fmpq(*x[i].as_integer_ratio()))
               <= flint.fmpq(*rad[i].as_integer_ratio()) for i in range(8))
    assert np.all(rad < 1e-12)
    S = np.ones((3, 3))
    assert verified_solve(S, np.zeros_like(S), np.ones(3), np.zeros(3)) is None


def test_state_space_float_proof_failing_falls_back_to_ball_arithmetic(monkeypatch):
    """The precision ladder: when the 53-bit proof is inconclusive the candidate is proved in
    128-bit ball arithmetic (n > 12) or exact LDL^T (n <= 12); verdicts unchanged."""
    from nmpnn_design.error_dynamics.spr import decision, routes

    rng = np.random.default_rng(11)
    monkeypatch.setattr(routes, "prove_spd_float", lambda mid, rad: (False, math.inf))
    for n, method in ((5, "exact rational LDL^T"), (16, "128-bit ball arithmetic")):
        A, b, c = _ss_system(n, rng, lambda b: b)
        res = decision.spr_test_ss(A, b, c)
        assert res.holds and res.route == "kyp-certificate" and method in res.reason


def test_certify_float_rejects_a_wrong_candidate():
    """A P of an SPR system is no certificate for a non-SPR one: the proof must fail."""
    from nmpnn_design.error_dynamics.spr.candidates import _pr_riccati
    from nmpnn_design.error_dynamics.spr.routes import _certify_float

    rng = np.random.default_rng(12)
    A, b, c = _ss_system(10, rng, lambda b: b)
    P = _pr_riccati(A, b, c)
    z = np.zeros_like
    assert _certify_float(A, z(A), b, z(b), c, z(c), P)
    assert not _certify_float(A, z(A), b, z(b), -c, z(c), P)
    assert not _certify_float(-A, z(A), b, z(b), c, z(c), P)         # A not Hurwitz
    assert not _certify_float(A, np.full_like(A, 1e-2), b, z(b), c, z(c), P)  # too wide


def test_state_space_near_the_boundary_is_decided_exactly():
    """G = c^T (sI - A)^-1 b with c = b + t w across the SPR boundary t*: the fast routes
    must either agree with the exact TF test or hand over to it (route "sturm")."""
    from nmpnn_design.error_dynamics.spr.decision import spr_test_ss
    from nmpnn_design.error_dynamics.transfer import _ss_exact, _ss_transfer_function

    A = np.array([[-1.0, 2.0], [-2.0, -1.0]])
    b, w = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    # (sI - A)^-1 e1 = (s + 1, -2)/D, D = s^2 + 2s + 5, so G = (s + a)/D with a = 1 - 2t;
    # p(x) = Re[(jw + a)(5 - x - 2jw)] = 5a + (2 - a)x: SPR iff 5a > 0 and the x coefficient
    # (lim w^2 Re G) 2 - a > 0, i.e. -1/2 < t < 1/2 (t = 1/2: G(0) = 0; t = -1/2: p = 10,
    # weak SPR only)
    routes = set()
    for t in (0.0, 0.5 - 2 ** -40, 0.5, 0.5 + 2 ** -40, 0.6, -0.5 + 2 ** -40, -0.5,
              -0.5 - 2 ** -40):
        res = spr_test_ss(A, b, b + t * w)
        ref = spr_test(_ss_transfer_function(*_ss_exact(A, b, b + t * w, 0)))
        assert res.holds == ref.holds == (-0.5 < t < 0.5), (t, res.reason)
        routes.add(res.route)
    assert "sturm" in routes and "kyp-certificate" in routes


def test_state_space_rational_entries_use_enclosures():
    from fractions import Fraction

    from nmpnn_design.error_dynamics.spr.decision import spr_test_ss

    A = [[Fraction(-1, 3), Fraction(1, 7)], [Fraction(-1, 7), Fraction(-2, 3)]]
    res = spr_test_ss(A, [Fraction(1, 3), Fraction(1)], [Fraction(1, 3), Fraction(1)])
    assert res.holds and res.route == "kyp-certificate"      # A + A^T < 0, c = b: P = I
    res = spr_test_ss(A, [Fraction(1, 3), Fraction(1)], [Fraction(-1, 3), Fraction(-1)])
    assert res.holds is False and res.route == "witness"


def test_tf_fast_route_gives_the_sturm_numbers():
    """A coprime SPR TF is certified on the scaled companion form; its fields (margin
    included) equal those of the Sturm route, forced here by a cancelled stable factor."""
    # (s^2 + 5s + 5)/((s + 1)(s + 2)(s + 3)): coprime (N has roots -3.62, -1.38),
    # p(x) = x^2 + 19x + 30 > 0 on x >= 0 (hand: E_N = 5 - x, O_N = 5, E_D = 6 - 6x,
    # O_D = 11 - x; p = E_N E_D + x O_N O_D), lim w^2 Re G = 1 > 0: SPR
    num, den = [1, 5, 5], [1, 6, 11, 6]
    fast = spr_test(num, den)
    slow = spr_test(np.polymul(num, [1, 4]), np.polymul(den, [1, 4]))   # cancelled (s + 4)
    assert fast.route == "kyp-certificate" and slow.route == "sturm"
    assert fast.holds and slow.holds
    for k in ("margin", "margin_omega", "limit_at_infinity", "is_weak_spr", "is_pr", "hurwitz",
              "violation_bands", "touching_omegas", "p_x", "relative_degree", "failed_condition"):
        assert getattr(fast, k) == getattr(slow, k), k
    assert spr_test(num, den, margin=False).margin is None


def test_tf_witness_route_only_without_margin():
    # (1 - s)/((s + 1)(s + 2)): p(x) = Re[(1 - jw)(2 - x - 3jw)] = 2 - 4x < 0 for w^2 > 1/2
    num, den = [-1, 1], [1, 3, 2]
    full = spr_test(num, den)
    quick = spr_test(num, den, margin=False)
    assert full.holds is False and full.route == "sturm" and full.violation_bands
    assert quick.holds is False and quick.route == "witness" and quick.margin is None
    assert re_g(num, den, quick.witness_omega) < 0


def _tf_of_ss(n, seed, c_of_b):
    """Float TF coefficients (nearest floats of the exact TF) of a seeded _ss_system."""
    from nmpnn_design.error_dynamics.transfer import _ss_exact, _ss_transfer_function

    A, b, c = _ss_system(n, np.random.default_rng(seed), c_of_b)
    G = _ss_transfer_function(*_ss_exact(A, b, c, 0))
    return [float(v) for v in G.num], [float(v) for v in G.den]


def test_tf_modal_enclosures_contain_the_exact_realization():
    """Both rungs of the ladder (53-bit, and residuals in ball arithmetic) enclose
    X = W^-1 [A_s W, b_s] and W^T c_s, checked against a 400-bit arb solve."""
    import flint

    from nmpnn_design.error_dynamics.spr.routes import _arb_of, _ball_floats, _tf_modal_basis, _tf_modal_enclosed
    from nmpnn_design.error_dynamics.transfer import as_rational

    red = as_rational(*_tf_of_ss(8, 5, lambda b: b), "G").reduced()
    a, bn, cq, sd, W, d = _tf_modal_basis(red)
    n = W.shape[0]
    with flint.ctx.workprec(400):
        Wa = _arb_of(W)
        As = flint.arb_mat(n, n, [(float(sd[i]) if j == i + 1 else 0) if i < n - 1
                                  else flint.arb(flint.fmpq(a[j].numerator, a[j].denominator))
                                  for i in range(n) for j in range(n)])
        X = Wa.solve(As * Wa)
        y = Wa.solve(flint.arb_mat(n, 1, [0] * (n - 1) + [bn]))
        z = Wa.transpose() * flint.arb_mat(n, 1, [flint.arb(flint.fmpq(v.numerator,
                                                                        v.denominator))
                                                  for v in cq])
    ref = [_ball_floats(M)[0] for M in (X, y, z)]
    widths = []
    for prec in (None, 160):
        enc = _tf_modal_enclosed((a, bn, cq, sd, W, np.ones(n)), prec)
        for (mid, rad), exact in zip(((enc.A, enc.Ar), (enc.b, enc.br), (enc.c, enc.cr)), ref):
            assert np.all(np.abs(mid - exact.reshape(mid.shape)) <= rad * (1 + 1e-6) + 1e-300)
        widths.append(enc.Ar.max())
    assert widths[1] < widths[0]          # the ball rung is the tighter one


def test_tf_order_20_fast_routes_and_the_same_margin_as_sturm():
    num, den = _tf_of_ss(20, 3, lambda b: b)
    fast = spr_test(num, den)
    assert fast.holds and fast.route == "kyp-certificate"
    from fractions import Fraction

    def times(p):   # p (s + 1/2) exactly
        p = [Fraction(v) for v in p]
        return [x + y / 2 for x, y in zip(p + [Fraction(0)], [Fraction(0)] + p)]
    slow = spr_test(times(num), times(den))        # the common factor s + 1/2: not coprime
    assert slow.route == "sturm" and slow.holds
    assert fast.margin == pytest.approx(slow.margin, rel=1e-12)
    assert fast.margin_omega == pytest.approx(slow.margin_omega, rel=1e-9)
    num, den = _tf_of_ss(20, 3, lambda b: -b)
    quick = spr_test(num, den, margin=False)
    assert quick.holds is False and quick.route == "witness"
    assert re_g(num, den, quick.witness_omega) < 0


def test_tf_fast_routes_agree_with_sturm_on_random_systems():
    """Verdicts of the fast TF routes (certificate / witness) against the Sturm route, forced
    by an exact common factor (s + 3), on 60 seeded systems sweeping the SPR boundary."""
    from fractions import Fraction

    from nmpnn_design.error_dynamics.transfer import _ss_exact, _ss_transfer_function

    def times(p):   # p (s + 3) exactly
        return [x + 3 * y for x, y in zip(list(p) + [Fraction(0)], [Fraction(0)] + list(p))]
    rng = np.random.default_rng(17)
    routes = set()
    for i in range(60):
        n = 1 + i % 6
        A = rng.normal(size=(n, n)) - 1.5 * np.eye(n)
        b, w = rng.normal(size=n), rng.normal(size=n)
        G = _ss_transfer_function(*_ss_exact(A, b, b + 0.15 * (i % 8) * w, 0))
        for margin in (True, False):
            fast = spr_test(G.num, G.den, margin=margin)
            routes.add(fast.route)
            ref = spr_test(times(G.num), times(G.den))
            assert ref.route == "sturm" and fast.holds == ref.holds, (i, fast.reason, ref.reason)
            if margin:
                assert fast.margin == pytest.approx(ref.margin, rel=1e-9, abs=1e-12)
    assert {"kyp-certificate", "witness", "sturm"} <= routes
