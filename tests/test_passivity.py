"""Tests of the passivity indices (nu, rho) and ``plot_passivity``.

Closed forms by hand (x = w^2, Re G(jw) = p(x)/|D(jw)|^2, Re 1/G(jw) = Re[D N*]/|N|^2);
python-control's LMI indices (``get_input_ff_index``, ``get_output_fb_index``, which need
cvxopt) as the independent numeric reference.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from nmpnn_design.core.jsonable import to_jsonable
from nmpnn_design.error_dynamics.passivity import PassivityIndices, passivity_indices, plot_passivity


@pytest.mark.parametrize("num, den, nu, nu_omega, rho, rho_omega", [
    # (s+2)/(s+1): Re G = (2+x)/(1+x) decreasing to 1 (limit); Re 1/G = (2+x)/(4+x) >= 1/2 at 0
    ([1, 2], [1, 1], 1.0, math.inf, 0.5, 0.0),
    # 1/(s+1): Re G = 1/(1+x) -> 0 (limit); Re 1/G = Re(jw + 1) = 1
    ([1], [1, 1], 0.0, math.inf, 1.0, 0.0),
    # 1/(s+1)^2: Re G = (1-x)/(1+x)^2, minimum at x = 3: -2/16; Re 1/G = 1 - x -> -inf
    ([1], [1, 2, 1], -1 / 8, math.sqrt(3), -math.inf, math.inf),
    # (s-1)/(s+2)^2: Re G = (5x-4)/(4+x)^2, minimum -1/4 at x = 0 (x = 5.6 is the maximum)
    ([1, -1], [1, 4, 4], -1 / 4, 0.0, -4.0, 0.0),
])
def test_indices_match_closed_forms(num, den, nu, nu_omega, rho, rho_omega):
    res = passivity_indices(num, den)
    assert res.nu == pytest.approx(nu, rel=1e-12, abs=1e-15)
    assert res.nu_omega == pytest.approx(nu_omega, rel=1e-9)
    assert res.rho == pytest.approx(rho, rel=1e-12)
    assert res.rho_omega == pytest.approx(rho_omega, rel=1e-9)
    assert res.holds is (nu >= 0) and res.method == "exact"
    assert res.holds is res.spr.is_pr


def test_failing_case_has_witness_and_exact_band():
    res = passivity_indices([1, -1], [1, 4, 4])   # Re G < 0 exactly for x < 4/5
    assert not res.holds
    assert res.witness == {"omega": 0.0, "re_G": -0.25}
    (lo, hi), = res.violation_bands
    assert lo == 0.0 and hi == pytest.approx(math.sqrt(0.8), rel=1e-14)
    assert not res.rho_is_index   # N = s - 1 not Hurwitz: rho only an upper bound
    d = json.loads(json.dumps(to_jsonable(res.to_dict())))
    assert d["holds"] is False and d["nu"] == -0.25 and d["spr"]["is_pr"] is False


def test_unstable_denominator_has_no_index():
    res = passivity_indices([1, 1], [1, -1])
    assert isinstance(res, PassivityIndices)
    assert res.holds is False and res.nu is None and res.rho is None
    assert res.witness == {"root": 1.0} and "Hurwitz" in res.reason


def test_statespace_input_is_read_exactly():
    control = pytest.importorskip("control")
    sys = control.ss([[0.0, 1.0], [-1.0, -2.0]], [[0.0], [1.0]], [[2.0, 1.0]], [[0.0]])
    assert passivity_indices(sys).nu == passivity_indices([1, 2], [1, 2, 1]).nu


def test_plot_passivity_returns_figure_and_artists():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plot = plot_passivity([1, 0.2, 4], [1, 2, 1])
    fig, art = plot.figure, plot.artists
    res = passivity_indices([1, 0.2, 4], [1, 2, 1])
    assert len(art["bands"]) == len(res.violation_bands) == 1
    assert art["nu"].get_ydata()[0] == pytest.approx(res.nu)
    assert art["nu_point"].get_xdata()[0] == pytest.approx(res.nu_omega)
    x, y = art["re"].get_data()
    assert np.min(y) >= res.nu - 1e-12          # the exact infimum bounds the drawn curve
    plt.close(fig)
    plot = plot_passivity([1, 2], [1, 1])
    fig, art = plot.figure, plot.artists
    assert art["bands"] == [] and art["nu_point"] is None   # nu = 1 only in the limit
    plt.close(fig)


@pytest.mark.parametrize("num, den", [
    ([1, 2], [1, 1]), ([1], [1, 1]), ([1, 0.2, 4], [1, 2, 1]), ([3, 1], [1, 0.5, 2]),
    ([1, 1, 0.5], [1, 3, 3, 1]),
])
def test_indices_agree_with_python_control(num, den):
    control = pytest.importorskip("control")
    pytest.importorskip("cvxopt", reason="python-control's passivity LMIs need cvxopt")
    res = passivity_indices(num, den)
    G = control.tf(num, den)
    assert control.get_input_ff_index(G) == pytest.approx(res.nu, abs=1e-6)
    if res.rho_is_index and math.isfinite(res.rho):
        assert control.get_output_fb_index(G) == pytest.approx(res.rho, abs=1e-6)
