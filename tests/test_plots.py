"""Plots (nmpnn_design.closed_loop.plots): axes given or not, figure and artists returned, legends, clipping, titles.

The runs are hand-made :class:`SimulationResult` objects with known signals (no simulation), so
what each panel must show is known exactly: a run that completes, one that escapes in finite time
like 1/(T − t) (its peak is far above three times its 95th percentile, so Fig. 2 must clip and say
so), and a basin result with a known count of each outcome class.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from nmpnn_design.closed_loop.basins import OUTCOMES, BasinCriteria, BasinResult
from nmpnn_design.closed_loop.plots import STOP_LABEL, Plot, plot_basins, plot_fig2, plot_run
from nmpnn_design.closed_loop.result import SimulationResult
from nmpnn_design.core.errors import InputError

NAMES = ("z1", "z2", "eta")
SIGNALS = ("y_d", "u_L", "u_ad", "u_R", "e", "e_tilde", "norm_w", "norm_V", "phi")
PYTHON_REPR = re.compile(r"\{'|'\}|': |\[\(|array\(")


def run(law: str, y: np.ndarray, t: np.ndarray, status: str = "ok", t_final: float = 10.0) -> SimulationResult:
    x = np.column_stack([y, np.gradient(y, t), 0.5 * y])
    return SimulationResult(t=t, x=x, state_names=NAMES, u=-y, signals={s: 0.1 * y for s in SIGNALS},
                            status=status, reason="|z1| exceeds the bound 100 at t = 10" if status != "ok" else "",
                            t_stop=float(t[-1]), t_final=t_final, mode="delayed", law=law,
                            law_vector=(1.0, 1.0), Td=float(t[1] - t[0]), x0=x[0])


T = np.linspace(0.0, 10.0, 1001)
CALM = {law: run(law, np.exp(-T) * (1 + i), T) for i, law in enumerate(("L+ad", "L+ad-R"))}
ESCAPE = run("L", 1.0 / (10.01 - T), T, status="diverged")  # peak 100, 95th percentile about 2


def basin_result() -> BasinResult:
    ics = np.array([[a, 0.0, b] for a in (-1.0, 0.0, 1.0) for b in (-1.0, 1.0)])
    outcome = np.array(["converged", "converged", "bounded", "diverged", "failed", "converged"])
    return BasinResult(initial_conditions=ics, state_names=NAMES, axes=("z1", "eta"), laws=("L", "L+ad-R"),
                       outcome={"L": outcome, "L+ad-R": np.array(["converged"] * 6)},
                       t_stop={law: np.full(6, 20.0) for law in ("L", "L+ad-R")},
                       tail_max={law: np.zeros(6) for law in ("L", "L+ad-R")},
                       reasons={law: ("",) * 6 for law in ("L", "L+ad-R")}, t_final=20.0, mode="delayed",
                       criteria=BasinCriteria(converged_tol=0.05, escape_tol=100.0, tail_fraction=0.1),
                       wall_time=0.0, n_workers=1)


def new_axes(n: int):
    fig = Figure()
    FigureCanvasAgg(fig)
    return fig, fig.subplots(1, n).ravel() if n > 1 else fig.subplots()


DRAW = {"fig2": (lambda **kw: plot_fig2({"L": ESCAPE, **CALM}, **kw), 4),
        "run": (lambda **kw: plot_run(ESCAPE, **kw), 6),
        "basins": (lambda **kw: plot_basins(basin_result(), **kw), 2)}


@pytest.mark.parametrize("name", DRAW)
def test_every_plot_draws_into_given_axes_or_a_new_figure_and_returns_its_artists(name):
    draw, n = DRAW[name]
    alone = draw()
    assert isinstance(alone, Plot) and isinstance(alone.figure, Figure) and len(alone.axes) == n
    fig, axes = new_axes(n)
    given = draw(ax=axes)
    assert given.figure is fig and given.axes == tuple(np.ravel(axes)) and len(fig.axes) == n
    artists = [a for group in given.artists.values() for a in group]
    assert artists and all(a.axes in given.axes or a.figure is fig for a in artists)
    # into a subfigure of a larger figure: that figure is the one returned
    outer = Figure()
    FigureCanvasAgg(outer)
    left, _ = outer.subfigures(1, 2)
    inside = draw(fig=left)
    assert inside.figure is outer and all(a.figure is left for a in inside.axes)
    assert inside._repr_png_().startswith(b"\x89PNG")


@pytest.mark.parametrize("name", DRAW)
def test_wrong_targets_are_refused(name):
    draw, n = DRAW[name]
    fig, axes = new_axes(n)
    with pytest.raises(InputError, match="ax"):
        draw(ax=axes, fig=fig)
    with pytest.raises(InputError, match=f"{n} matplotlib Axes"):
        draw(ax=list(np.ravel(axes)) + [fig.add_subplot(2, 2, 4)])
    with pytest.raises(InputError, match="fig"):
        draw(fig="figure.png")


def legend_texts(plot: Plot) -> list:
    return [t.get_text() for leg in plot.artists["legends"] for t in leg.get_texts()]


def test_fig2_legend_explains_the_end_marker_only_when_a_run_stopped():
    stopped = plot_fig2({"L": ESCAPE, **CALM})
    assert STOP_LABEL in legend_texts(stopped) and "diverged" in STOP_LABEL
    (marker,) = stopped.artists["stops"][:1]
    assert marker.get_marker() == "x" and marker.get_xdata()[0] == pytest.approx(10.0)
    assert len(stopped.artists["stops"]) == 3  # one on each of (a), (b), (c)
    calm = plot_fig2(CALM)
    assert STOP_LABEL not in legend_texts(calm) and calm.artists["stops"] == ()
    assert STOP_LABEL in legend_texts(plot_run(ESCAPE)) and STOP_LABEL not in legend_texts(plot_run(CALM["L+ad"]))


def test_fig2_states_its_clipping_when_the_data_exceed_the_limits():
    """1/(T − t) peaks at 100 while its 95th percentile is about 2: the y-axis is clipped to three
    times the largest typical value and the panel says so; without a stopped run nothing is clipped."""
    plot = plot_fig2({"L": ESCAPE, **CALM})
    typical = max(np.percentile(np.abs(ESCAPE.y), 95), 2.0)  # CALM's "L+ad-R" peaks at 2
    lim = 3.0 * typical
    ax_y = plot.axes[0]
    assert ax_y.get_ylim() == pytest.approx((0.0, lim))         # the data are ≥ 0: no empty lower half
    assert any(n.startswith("(a) y-axis clipped") and "100" in n for n in plot.notes)
    corner = [t.get_text() for t in ax_y.texts]
    assert corner == [f"clipped to ±{lim:.3g}; data reach ±{100.0:.3g}"]
    calm = plot_fig2(CALM)
    assert calm.notes == () and calm.artists["texts"] == ()
    # a wide enough factor contains the escape: no note
    wide = plot_fig2({"L": ESCAPE, **CALM}, ylim_factor=100.0).notes
    assert not [n for n in wide if "clipped" in n]
    # on a ±600 axis the two calm runs (1 apart) coincide to the eye, and that is said instead
    assert wide == ("(c) $u_L + u_{ad}$ and $u_L + u_{ad} - u_R$ coincide (max |Δ| = 1)",)


def test_basins_legend_defines_every_outcome_class_once_and_each_panel_counts_them():
    plot = plot_basins(basin_result())
    (legend,) = plot.artists["legends"]                            # one legend for the figure, not one per panel
    texts = [t.get_text() for t in legend.get_texts()]
    assert [t.split(":")[0] for t in texts] == list(OUTCOMES)
    assert texts[0] == "converged: tail max|x| ≤ 0.05" and texts[1].endswith("≤ 100")
    assert "(not divergence)" in texts[3]
    assert legend.get_title().get_text() == "x = [z; η], tail = last 10% of [0, 20] s"
    assert plot.axes[0].get_title().endswith("3 converged, 1 bounded, 1 diverged, 1 failed")
    assert plot.axes[1].get_title().endswith("6 converged, 0 bounded, 0 diverged, 0 failed")
    assert [ax.get_xlabel() for ax in plot.axes] == ["$z_{1}$"] * 2 and plot.axes[0].get_ylabel() == r"$\eta$"
    colors = {tuple(p.get_facecolor()[0]) for p in plot.artists["points"] if len(p.get_offsets())}
    assert len(colors) == 4


def test_basins_state_the_slice_they_show():
    """The grid varies z1 and η; z2 is held at 0: the title and the notes say so."""
    plot = plot_basins(basin_result())
    assert plot.notes == ("slice of the state space: $z_{2}$ = 0",)
    assert plot.figure.get_suptitle().endswith("slice: $z_{2}$ = 0")


def test_fig2_notes_curves_that_coincide_and_keeps_a_norm_axis_nonnegative():
    """Two laws with the same run hide each other: every panel notes it.  ‖η‖ ≥ 0 (several internal states) starts
    at 0 instead of leaving an empty lower half."""
    twin = {"L": CALM["L+ad"], "L+ad": run("L+ad", CALM["L+ad"].y * (1 + 1e-4), T), "L+ad-R": CALM["L+ad-R"]}
    plot = plot_fig2(twin)
    coincide = [n for n in plot.notes if "coincide" in n]
    assert [n.split(" ", 1)[0] for n in coincide] == ["(a)", "(b)", "(c)"]
    assert all("$u_L$ and $u_L + u_{ad}$ coincide" in n for n in coincide)
    assert any("coincide" in t.get_text() for t in plot.axes[0].texts)
    assert not [n for n in plot_fig2(CALM).notes if "coincide" in n]
    triple = plot_fig2({law: run(law, CALM["L+ad"].y, T) for law in ("L", "L+ad", "L+ad-R")})
    assert [n for n in triple.notes if n.startswith("(a)")] == ["(a) all 3 laws coincide (max |Δ| = 0)"]
    several = {law: SimulationResult(**{**vars(r), "x": np.column_stack([r.x, -r.x[:, 2]]),
                                        "state_names": NAMES + ("eta2",)}) for law, r in CALM.items()}
    assert plot_fig2(several).axes[1].get_ylim()[0] == 0.0


def test_titles_are_readable_text_without_python_reprs():
    run_title = plot_run(ESCAPE).figure._suptitle.get_text()
    assert f"x0 = (z1 = {1 / 10.01:.4g}, z2 = {ESCAPE.x0[1]:.4g}, eta = {0.5 / 10.01:.4g})" in run_title
    assert "diverged at t = 10 s" in run_title and not PYTHON_REPR.search(run_title)
    assert "{" not in plot_run(CALM["L+ad"]).figure._suptitle.get_text()
    basin_title = plot_basins(basin_result()).figure._suptitle.get_text()
    assert basin_title == "basins of attraction over t ∈ [0, 20] s (delayed mode)\nslice: $z_{2}$ = 0"
    for plot in (plot_fig2({"L": ESCAPE, **CALM}), plot_run(ESCAPE), plot_basins(basin_result())):
        for ax in plot.axes:
            assert not PYTHON_REPR.search(ax.get_title() + ax.get_title(loc="left"))


def test_runs_and_basins_are_drawn_by_the_plot_functions():
    """One way to draw each (issue 22): plot_run and plot_basins; the results have no plot method (it made
    simulate, basins and plots import each other)."""
    res, basins = CALM["L+ad"], basin_result()
    assert not hasattr(res, "plot") and not hasattr(basins, "plot")
    mine = plot_run(res)
    assert isinstance(mine, Plot) and len(mine.axes) == 6
    np.testing.assert_array_equal(mine.axes[0].lines[0].get_ydata(), res.y)
    fig, axes = new_axes(2)
    assert plot_basins(basins, ax=axes, title="mine").figure is fig and fig._suptitle.get_text() == "mine\nslice: $z_{2}$ = 0"   # (the slice is always stated)


def test_spr_result_plots_its_transfer_function():
    from nmpnn_design.error_dynamics.spr.decision import spr_test
    from nmpnn_design.error_dynamics.spr.plots import plot_nyquist, plot_real_part

    res = spr_test([1.0, 2.0], [1.0, 3.0, 2.0])  # (s + 2) / ((s + 1)(s + 2)) = 1/(s + 1): SPR
    fig, ax = new_axes(1)
    drawn = plot_real_part(res.G, result=res, ax=ax)
    assert drawn.figure is fig and drawn.axes == (ax,) and drawn.artists["lines"][0] is ax.lines[0]
    w, re_g = ax.lines[0].get_data()
    np.testing.assert_allclose(re_g, 1.0 / (1.0 + w ** 2), rtol=1e-9)  # Re 1/(jw + 1)
    assert plot_nyquist(res.G, result=res, ax=new_axes(1)[1]) is not None
    assert not hasattr(res, "plot")          # one way to draw it: the plot functions
