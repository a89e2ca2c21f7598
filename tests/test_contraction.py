"""Contraction condition (23) (Assumption 3): derivation, the paper's example in both
readings against closed forms, the region analyses, the picture and the CLI.

Closed forms used as references (b̂ = u, so b̂_u = 1):

* non-affine reading b = z2 + η + u − exp(−z1² u): b_u = 1 + z1² e^{−z1² u} > 0, so the
  sign condition always holds and (23) ⇔ z1² e^{−z1² u} < 1.  For z1 ∈ [−a, a] it holds for
  every u in a range [u0, u1] iff u0 > u*(a), with u*(a) = ln(a²)/a² if a² ≤ e and
  u*(a) = 1/e otherwise (maximise s e^{−s u} over s = z1² ∈ [0, a²]).  For u ∈ [−5, 5] it
  holds iff a² e^{5a²} < 1, i.e. a < a* = sqrt(W(5)/5) (Lambert W).
* printed reading b = z2 + η + u − exp(−z1²) u: b_u = 1 − e^{−z1²} ∈ [0, 1), zero at z1 = 0:
  the sign condition fails exactly at z1 = 0, the ratio condition 2 − b_u > 1 always holds,
  and |∂Δ/∂u_ad| = e^{−z1²}.
"""

from __future__ import annotations

import json
import math
from fractions import Fraction

import casadi as ca
import numpy as np
import pytest
from helpers import example_spec
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import lambertw

from nmpnn_design.cli import main
from nmpnn_design.core.errors import InputError
from nmpnn_design.core.sets import Box
from nmpnn_design.model.contraction import (
    check_contraction,
    check_spec_contraction,
    contraction_map,
    find_valid_range,
    plot_contraction_map,
    spec_contraction_inputs,
)
from nmpnn_design.model.examples import example_path


@pytest.fixture(scope="module")
def paper():
    return spec_contraction_inputs(example_spec("paper"))


@pytest.fixture(scope="module")
def affine():
    return spec_contraction_inputs(example_spec("paper_affine"))


def _with(box: Box, **ranges) -> Box:
    lo, hi = box.lower.copy(), box.upper.copy()
    for name, (a, c) in ranges.items():
        i = box.index(name)
        lo[i], hi[i] = a, c
    return Box(box.names, lo, hi)


def _nonaffine_ok(z1, u):
    return z1 * z1 * np.exp(-z1 * z1 * u) < 1.0


def _u_star(a: float) -> float:
    s = a * a
    return math.log(s) / s if s <= math.e else 1.0 / math.e


# ---------------------------------------------------------------------------
# (22) ⇔ (23), checked in exact rational arithmetic
# ---------------------------------------------------------------------------
@settings(max_examples=400, deadline=None)
@given(a=st.fractions(), c=st.fractions().filter(lambda v: v != 0))
def test_22_is_equivalent_to_23(a, c):
    contraction = abs(1 - Fraction(a) / Fraction(c)) < 1
    same_sign = (a > 0 and c > 0) or (a < 0 and c < 0)
    assert contraction == (same_sign and abs(c) > abs(a) / 2 > 0)
    assert contraction == (a * c > 0 and 2 * abs(c) - abs(a) > 0)   # the forms decided


# ---------------------------------------------------------------------------
# the paper's example on its default box
# ---------------------------------------------------------------------------
def test_nonaffine_reading_fails_on_the_default_box(paper):
    b, bhat, u, box = paper
    res = check_contraction(b, bhat, u, box)
    assert res.verdict == "refuted" and res.holds is False
    assert res.sign_condition.verdict == "proved"
    # min of b_u = 1 + z1^2 e^{-z1^2 u} is 1 (at z1 = 0): the rigorous margin is below it
    assert 1.0 - 1e-9 <= res.sign_condition.min_margin <= 1.0
    assert res.ratio_condition.verdict == "refuted"
    w = res.witness
    assert not _nonaffine_ok(w["z1"], w["u"])
    assert res.witness_values["db_du"] == pytest.approx(1 + w["z1"] ** 2 * math.exp(-w["z1"] ** 2 * w["u"]))
    assert abs(res.witness_values["dDelta_du_ad"]) >= 1.0
    json.dumps(res.to_dict())


def test_printed_reading_fails_exactly_at_z1_zero(affine):
    b, bhat, u, box = affine
    res = check_spec_contraction(example_spec("paper_affine"))
    assert res.verdict == "refuted"
    assert res.sign_condition.verdict == "refuted" and res.witness["z1"] == 0.0
    assert res.witness_values["db_du"] == 0.0
    # ratio 2 - (1 - e^{-z1^2}) = 1 + e^{-z1^2} >= 1 + e^{-1} on |z1| <= 1
    assert res.ratio_condition.verdict == "proved"
    assert 1 + math.exp(-1) - 1e-9 <= res.ratio_condition.min_margin <= 1 + math.exp(-1)


def test_printed_reading_holds_away_from_zero_with_the_closed_form_factor(affine):
    b, bhat, u, box = affine
    for lo in (0.05, 0.5):
        res = check_contraction(b, bhat, u, _with(box, z1=(lo, 1.0)))
        assert res.verdict == "proved"
        true_sup = math.exp(-lo * lo)                 # |1 - b_u| = e^{-z1^2}
        assert true_sup <= res.contraction_bound < 1.0
        assert res.contraction_observed <= true_sup + 1e-15
        assert res.contraction_bound - true_sup < 0.05


def test_nonaffine_reading_holds_on_a_narrow_z1_range_with_the_closed_form_factor(paper):
    b, bhat, u, box = paper
    res = check_contraction(b, bhat, u, _with(box, z1=(-0.5, 0.5)))
    assert res.verdict == "proved"
    true_sup = 0.25 * math.exp(1.25)                 # max z1^2 e^{-z1^2 u} at |z1| = .5, u = -5
    assert true_sup <= res.contraction_bound < 1.0
    assert res.contraction_bound - true_sup < 1e-6
    assert res.ratio_margin <= 2 - (1 + true_sup) + 1e-12


@pytest.mark.parametrize("a, u_lo, true_sup", [
    (1.0, 0.1, math.exp(-0.1)),                 # max at z1 = ±1, u = 0.1
    (2.0, 0.5, 1.0 / (math.e * 0.5)),           # interior max at z1² = 1/u = 2
])
def test_nonaffine_contraction_bound_is_tight(paper, a, u_lo, true_sup):
    b, bhat, u, box = paper
    res = check_contraction(b, bhat, u, _with(box, z1=(-a, a), u=(u_lo, 5.0)))
    assert res.verdict == "proved"
    assert true_sup <= res.contraction_bound <= true_sup + 5e-3
    assert res.contraction_observed <= true_sup + 1e-15


# ---------------------------------------------------------------------------
# where does (23) hold?  bisection against the closed forms
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("a", [1.0, 1.2, 2.0])
def test_valid_u_range_matches_closed_form(paper, a):
    b, bhat, u, box = paper
    bx = _with(box, z1=(-a, a))
    res = find_valid_range(b, bhat, u, bx, "u", "lower", tolerance=1e-3)
    ustar = _u_star(a)
    step = 1e-3 * 10.0                               # tolerance × width of [-5, 5]
    assert res.proved_range is not None and res.failing_range is not None
    assert ustar < res.proved_range[0] <= ustar + 2 * step
    # refutations near the boundary are hard (the violation vanishes there); a check that
    # stays undecided is "not proved", so the failing range may stop a little short of u*
    assert ustar - 0.05 <= res.failing_range[0] <= ustar + 1e-12
    assert not _nonaffine_ok(res.witness["z1"], res.witness["u"])
    assert res.proved_result.verdict == "proved"
    json.dumps(res.to_dict())


def test_valid_symmetric_z1_range_matches_lambert_w(paper):
    b, bhat, u, box = paper
    res = find_valid_range(b, bhat, u, box, "z1", "symmetric", tolerance=1e-3)
    a_star = math.sqrt(lambertw(5.0).real / 5.0)
    half_proved = res.proved_range[1]
    half_failed = res.failing_range[1]
    assert res.proved_range[0] == pytest.approx(-half_proved)
    assert a_star - 2e-3 <= half_proved < a_star
    assert a_star <= half_failed <= a_star + 2e-3


def test_printed_reading_valid_z1_range_excludes_only_zero(affine):
    b, bhat, u, box = affine
    res = find_valid_range(b, bhat, u, box, "z1", "lower", tolerance=1e-3)
    assert 0.0 < res.proved_range[0] <= 4e-3 and res.proved_range[1] == 1.0
    assert res.witness["z1"] == 0.0
    sym = find_valid_range(b, bhat, u, box, "z1", "symmetric", tolerance=1e-2)
    assert sym.proved_range is None          # every symmetric range contains z1 = 0


def test_valid_range_on_a_box_where_it_already_holds(paper):
    b, bhat, u, box = paper
    res = find_valid_range(b, bhat, u, _with(box, u=(0.5, 5.0)), "u")
    assert res.proved_range == (0.5, 5.0) and res.failing_range is None and res.n_checks == 1


# ---------------------------------------------------------------------------
# other models b̂ and random sub-boxes, against the closed form
# ---------------------------------------------------------------------------
def test_other_models(paper):
    b, _, u, box = paper
    z1 = [s for s in ca.symvar(b) if s.name() == "z1"][0]
    # b̂ = 2u: (23) ⇔ b_u < 4 ⇔ z1^2 e^{-z1^2 u} < 3; at z1 = ±1, u = -1: e = 2.72 < 3 holds
    assert check_contraction(b, 2 * u, u, _with(box, u=(-1.0, 5.0))).verdict == "proved"
    assert check_contraction(b, 2 * u, u, box).verdict == "refuted"
    # b̂ = −u: wrong sign everywhere
    res = check_contraction(b, -u, u, box)
    assert res.verdict == "refuted" and res.sign_condition.verdict == "refuted"
    # b̂ = u + z1^2 u = (1 + z1^2) u depends on y = z1 too
    res = check_contraction(b, (1 + z1 ** 2) * u, u, _with(box, u=(0.0, 5.0)))
    assert res.verdict == "proved"


@settings(max_examples=25, deadline=None)
@given(z_lo=st.floats(-1.0, 0.9), z_w=st.floats(0.05, 1.0), u_lo=st.floats(-5.0, 4.0),
       u_w=st.floats(0.05, 3.0))
def test_verdicts_on_random_boxes_agree_with_the_closed_form(paper, z_lo, z_w, u_lo, u_w):
    b, bhat, u, box = paper
    bx = _with(box, z1=(z_lo, min(z_lo + z_w, 1.0)), u=(u_lo, min(u_lo + u_w, 5.0)))
    res = check_contraction(b, bhat, u, bx)
    zl, zh = bx.range_of("z1")
    ul, uh = bx.range_of("u")
    z = np.linspace(zl, zh, 201)[:, None]
    uu = np.linspace(ul, uh, 201)[None, :]
    sampled_ok = bool(np.all(_nonaffine_ok(z, uu)))
    if res.verdict == "proved":
        assert sampled_ok
    elif res.verdict == "refuted":
        assert not _nonaffine_ok(res.witness["z1"], res.witness["u"])
    else:
        # undecided only when the condition is (nearly) tight somewhere on the box
        worst = np.max(z * z * np.exp(-z * z * uu))
        assert abs(worst - 1.0) < 1e-2


# ---------------------------------------------------------------------------
# slice map and picture
# ---------------------------------------------------------------------------
def test_contraction_map_regions_agree_with_the_closed_form(paper):
    b, bhat, u, box = paper
    res = contraction_map(b, bhat, u, box, ("z1", "u"), resolution=1 / 32)
    rng = np.random.default_rng(0)
    iz, iu = box.index("z1"), box.index("u")
    for boxes, expected in ((res.proved_boxes, True), (res.refuted_boxes, False)):
        assert len(boxes) > 0
        t = rng.random((len(boxes), 2))
        z = boxes[:, 0, iz] + t[:, 0] * (boxes[:, 1, iz] - boxes[:, 0, iz])
        uu = boxes[:, 0, iu] + t[:, 1] * (boxes[:, 1, iu] - boxes[:, 0, iu])
        assert np.all(_nonaffine_ok(z, uu) == expected)
    # other axes are never split
    for boxes in (res.proved_boxes, res.refuted_boxes, res.undecided_boxes):
        for name in ("z2", "eta"):
            i = box.index(name)
            assert np.all(boxes[:, 0, i] == box.lower[i]) and np.all(boxes[:, 1, i] == box.upper[i])
    area = sum(float(np.sum((bx[:, 1, iz] - bx[:, 0, iz]) * (bx[:, 1, iu] - bx[:, 0, iu])))
               for bx in (res.proved_boxes, res.refuted_boxes, res.undecided_boxes))
    assert area == pytest.approx(20.0)


def test_plot_contraction_map(paper, tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    b, bhat, u, box = paper
    res = contraction_map(b, bhat, u, box, resolution=1 / 16)
    plot = plot_contraction_map(res)
    ax = plot.axes[0]
    assert plot.figure is ax.figure and len(plot.artists["collections"]) >= 2
    assert len(ax.collections) >= 2
    assert ax.get_xlabel() == "z1" and ax.get_ylabel() == "u"
    assert ax.get_xlim() == (-1.0, 1.0) and ax.get_ylim() == (-5.0, 5.0)
    ax.figure.savefig(tmp_path / "map.png")
    plt.close(ax.figure)
    assert (tmp_path / "map.png").stat().st_size > 1000


# ---------------------------------------------------------------------------
# input validation
# ---------------------------------------------------------------------------
def test_input_validation(paper):
    b, bhat, u, box = paper
    with pytest.raises(InputError, match="not an axis"):
        check_contraction(b, bhat, u, box.select(("z1", "z2", "u")))
    with pytest.raises(InputError, match="input"):
        check_contraction(b, bhat, u, box.select(("z1", "z2", "eta")))
    with pytest.raises(InputError, match="scalar"):
        check_contraction(ca.vertcat(b, b), bhat, u, box)
    with pytest.raises(InputError, match="mode"):
        find_valid_range(b, bhat, u, box, "u", "sideways")
    with pytest.raises(InputError, match="no axis"):
        find_valid_range(b, bhat, u, box, "w")


# ---------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------
def test_cli_text_json_and_plot(capsys, tmp_path):
    assert main(["contraction", "paper"]) == 0
    out = capsys.readouterr().out
    assert "REFUTED" in out and "|∂b̂/∂u| > |∂b/∂u|/2 fails" in out
    fig = tmp_path / "c.png"
    assert main(["contraction", str(example_path("paper_affine")), "--json", "-", "--plot", str(fig),
                 "--valid-range", "z1:lower", "--max-boxes", "100000"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["contraction"]["verdict"] == "refuted"
    assert payload["contraction"]["witness"]["z1"] == 0.0
    assert payload["valid_ranges"][0]["proved_range"][1] == 1.0
    assert fig.stat().st_size > 1000


def test_cli_on_a_spec_file_where_it_holds(capsys, tmp_path):
    text = example_path("paper").read_text().replace("u = [-5.0, 5.0]", "u = [0.5, 5.0]")
    assert "u = [0.5, 5.0]" in text
    spec = tmp_path / "held.toml"
    spec.write_text(text)
    assert main(["contraction", str(spec)]) == 0
    out = capsys.readouterr().out
    assert "PROVED" in out and "|∂Δ/∂u_ad| ≤" in out


def test_cli_bad_input_is_nonzero(capsys, tmp_path):
    assert main(["contraction", str(tmp_path / "missing.toml")]) != 0
    assert main(["contraction", "paper", "--valid-range", "w"]) != 0
    assert main(["contraction", "paper", "--max-boxes", "0"]) != 0
    assert main(["contraction", "paper", "--plot", str(tmp_path / "fig.xyz")]) != 0
    err = capsys.readouterr().err
    assert "--valid-range" in err and "--max-boxes" in err and "--plot" in err
