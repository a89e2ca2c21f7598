"""Plots of closed-loop runs: Fig. 2 of the paper, a single run, basins of attraction, the transverse spectrum
along the manifold of equilibria.

Every function draws into the axes it is given (``ax=``, one Axes per panel) or into a figure or
subfigure (``fig=``), or else into a new :class:`matplotlib.figure.Figure` on the Agg backend (no
display needed), and returns a :class:`Plot`: the figure, its panels, the artists by role and the
notes the figure states (e.g. clipped y-limits).  Save it with ``plot.savefig(path)``; in a
notebook it shows as the picture (the results have no ``plot()`` methods: one way to draw each).

Fig. 2 of the paper: (a) output y, (b) internal dynamic η, (c) control signal u,
(d) norms of the NN weights; the laws u_L (dash-dot, blue), u_L + u_ad (dotted,
black) and u_L + u_ad − u_R (solid, red).  :func:`reproduce_fig2` runs the three
laws and draws it in one call.  A run that stopped (diverged / solver failure / timeout) ends with
an ``×``, explained in the legend.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Mapping, Optional, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure, FigureBase
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..core import format as _format
from ..core.errors import InputError
from ..core.figure import Plot
from ..core.files import atomic_path
from ..core.jsonable import to_jsonable
from ..core.verdict import Brief
from ..model.spec import LAWS
from .basins import classify
from .result import SimulationResult
from .simulate import Simulator, simulate_laws

if TYPE_CHECKING:
    from .basins import BasinResult

__all__ = ["LAW_STYLES", "OUTCOME_COLORS", "Plot", "plot_fig2", "plot_run", "plot_basins",
           "Fig2Reproduction", "plot_manifold", "reproduce_fig2"]

#: Line styles of Fig. 2 (paper's caption).
LAW_STYLES = {
    "L": dict(linestyle="-.", color="tab:blue", label=r"$u_L$"),
    "L+ad": dict(linestyle=":", color="black", label=r"$u_L + u_{ad}$"),
    "L+ad-R": dict(linestyle="-", color="tab:red", label=r"$u_L + u_{ad} - u_R$"),
}
OUTCOME_COLORS = {"converged": "#2ca02c", "bounded": "#ffbf00", "diverged": "#d62728",
                  "failed": "#7f7f7f"}
#: Colours of the long-run classes (:data:`~nmpnn_design.closed_loop.long_run.LONG_RUN_CLASSES`) in a basin figure
#: classified by rate.
BEHAVIOUR_COLORS = {"converged": "#2ca02c", "slowly converging": "#98df8a", "bounded": "#ffbf00",
                    "drifting": "#9467bd", "diverged": "#d62728", "failed": "#7f7f7f"}
#: Legend text of the end marker of a stopped run.
STOP_LABEL = "run stopped here (diverged / solver failure / timeout)"


def _panels(n: int, ax, fig, figsize, nrows: int, ncols: int, **subplots) -> tuple:
    """(root figure, the n panel Axes, the figure that takes the title): the given ``ax`` (n Axes), new
    subplots of ``fig`` (a Figure or SubFigure, which then holds the title), or a new Agg figure of
    ``figsize``."""
    if ax is not None and fig is not None:
        raise InputError("give ax or fig, not both", "ax")
    if ax is not None:
        axes = (ax,) if isinstance(ax, Axes) else tuple(np.ravel(np.asarray(ax, dtype=object)))
        if len(axes) != n or not all(isinstance(a, Axes) for a in axes):
            raise InputError(f"must be {n} matplotlib Axes (one per panel), got {len(axes)}", "ax")
    else:
        if fig is None:
            fig = Figure(figsize=figsize, constrained_layout=True)
            FigureCanvasAgg(fig)
        elif not isinstance(fig, FigureBase):
            raise InputError(f"must be a matplotlib Figure or SubFigure, got {type(fig).__name__}", "fig")
        axes = tuple(np.ravel(np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False, **subplots))))
    root = axes[0].figure
    while not isinstance(root, Figure):
        root = root.figure
    return root, axes, (root if fig is None else fig)


def _style(law: str) -> dict:
    return dict(LAW_STYLES.get(law, dict(linestyle="--", color="tab:green", label=law)))


def _mark_stop(ax, res: SimulationResult, values, style) -> list:
    """An ``×`` at the last finite sample of a run that did not complete."""
    if res.status != "ok" and len(res.t):
        finite = np.flatnonzero(np.isfinite(values))
        if finite.size:
            i = finite[-1]
            return ax.plot(res.t[i], values[i], marker="x", color=style["color"], markersize=8,
                           linestyle="none", label="_stop")
    return []


def _stop_handle() -> Line2D:
    return Line2D([], [], marker="x", color="0.3", markersize=8, linestyle="none", label=STOP_LABEL)


def plot_fig2(results: Mapping[str, SimulationResult], *, ax: Optional[Sequence[Axes]] = None,
              fig: Optional[FigureBase] = None, title: Optional[str] = None,
              ylim_factor: float = 3.0) -> Plot:
    """Fig. 2 layout from ``{law: result}`` (any subset of the three laws).

    Panel (b) shows η when dim η = 1 and its norm ‖η‖ (so labelled) when there are several
    internal states.  A run that stopped (diverged / failed) ends with an ``×`` (in the legend).
    When a run stopped, the y-limits of (a)–(c) are clipped to ``ylim_factor`` times the largest
    typical magnitude of the runs (max |.| of a completed run, the 95th percentile in time of a
    stopped one), so that an escape does not flatten the rest; a panel whose data leave the
    limits says so in its corner (and in :attr:`Plot.notes`).

    Parameters
    ----------
    results : mapping law -> SimulationResult
    ax : sequence of 4 Axes, optional
        Panels (a), (b), (c), (d).
    fig : Figure or SubFigure, optional
        Draw the 2 × 2 panels there.
    title : str, optional
    ylim_factor : float
    """
    if not results:
        raise InputError("no results to plot", "results")
    root, axes, host = _panels(4, ax, fig, (10, 7), 2, 2, sharex=True)
    ax_y, ax_eta, ax_u, ax_w = axes
    n_eta = next(iter(results.values())).eta.shape[1]
    eta_panel = ((r"(b) internal dynamic $\eta$", lambda r: r.eta[:, 0]) if n_eta == 1 else
                 (rf"(b) internal dynamics $\|\eta\|$ ($\eta \in R^{n_eta}$)",
                  lambda r: np.linalg.norm(r.eta, axis=1)))
    panels = [(ax_y, "(a) output y", lambda r: r.y), (ax_eta, *eta_panel),
              (ax_u, "(c) control signal u", lambda r: r.u)]
    lines, stops, notes, texts = [], [], [], []
    stopped = any(not res.ok for res in results.values())
    for panel, label, get in panels:
        typical, peak = [], 0.0
        for law, res in results.items():
            style = _style(law)
            values = get(res)
            lines += panel.plot(res.t, values, **style)
            stops += _mark_stop(panel, res, values, style)
            finite = np.abs(values[np.isfinite(values)])
            if finite.size:
                typical.append(np.max(finite) if res.ok else np.percentile(finite, 95))
                peak = max(peak, float(np.max(finite)))
        nonnegative = all(np.all(v[np.isfinite(v)] >= 0) for v in map(get, results.values()))
        if stopped and typical and max(typical) > 0:
            lim = ylim_factor * max(typical)
            panel.set_ylim(0 if nonnegative else -lim, lim)
            if peak > lim:
                note = f"{label.split(' ', 1)[0]} y-axis clipped to ±{lim:.3g} (data reach {peak:.3g})"
                notes.append(note)
                texts.append(panel.text(0.01, 0.02, f"clipped to ±{lim:.3g}; data reach ±{peak:.3g}",
                                        transform=panel.transAxes, fontsize=7, color="0.3"))
        elif nonnegative:
            panel.set_ylim(bottom=0)
        low, high = panel.get_ylim()
        same = _coinciding(results, get, high - low)
        notes += [f"{label.split(' ', 1)[0]} {note}" for note in same]
        if same:
            texts.append(panel.text(0.99, 0.97, "\n".join(same), transform=panel.transAxes, fontsize=7, color="0.3",
                                    ha="right", va="top", bbox=dict(facecolor="white", alpha=0.8, edgecolor="none")))
        panel.set_title(label, loc="left", fontsize=10)
        panel.grid(True, alpha=0.3)
    for law, res in results.items():
        style = _style(law)
        if "norm_w" in res.signals:
            lines += ax_w.plot(res.t, res.signals["norm_w"], **dict(style, label=style["label"] + r": $\|w\|$"))
        if "norm_V" in res.signals:
            lines += ax_w.plot(res.t, res.signals["norm_V"], **dict(style, linewidth=2.5, alpha=0.5,
                                                                    label=style["label"] + r": $\|V\|_F$"))
    ax_w.set_title("(d) norm of the NN weights", loc="left", fontsize=10)
    ax_w.grid(True, alpha=0.3)
    legends = [ax_w.legend(fontsize=7)] if ax_w.lines else []
    handles = [line for line in ax_y.lines if not line.get_label().startswith("_")]
    legends.append(ax_y.legend(handles=handles + ([_stop_handle()] if stops else []), fontsize=8))
    for panel in (ax_u, ax_w):
        panel.set_xlabel("t [s]")
    if title:
        host.suptitle(title, fontsize=11)
    return Plot(figure=root, axes=axes, artists={"lines": tuple(lines), "stops": tuple(stops),
                                                 "legends": tuple(legends), "texts": tuple(texts)},
                notes=tuple(notes))


#: Curves of two laws closer than this fraction of a panel's y-range are noted as coinciding (Fig. 2).
COINCIDE_FRACTION = 3e-3


def _coinciding(results: Mapping[str, SimulationResult], get, height: float) -> list:
    """Notes for the pairs of laws whose curves of one panel coincide to the eye (one hides the other): the same
    samples and values within :data:`COINCIDE_FRACTION` of the panel's ``height`` (its y-range; about a line
    width)."""
    laws = list(results)
    notes, gaps = [], []
    for a in range(len(laws)):
        for b in range(a + 1, len(laws)):
            ra, rb = results[laws[a]], results[laws[b]]
            va, vb = get(ra), get(rb)
            if len(ra.t) != len(rb.t) or not len(va) or not np.array_equal(ra.t, rb.t):
                continue
            gap = float(np.nanmax(np.abs(va - vb)))
            if gap <= COINCIDE_FRACTION * height:
                gaps.append(gap)
                notes.append(f"{_style(laws[a])['label']} and {_style(laws[b])['label']} coincide "
                             f"(max |Δ| = {gap:.2g})")
    if len(laws) > 2 and len(notes) == len(laws) * (len(laws) - 1) // 2:
        return [f"all {len(laws)} laws coincide (max |Δ| = {max(gaps):.2g})"]
    return notes


def plot_run(result: SimulationResult, *, ax: Optional[Sequence[Axes]] = None, fig: Optional[FigureBase] = None,
             title: Optional[str] = None) -> Plot:
    """One run: y and y_d; η; u with u_L, u_ad, u_R; e and ẽ; ‖w‖, ‖V‖_F and φ.

    Parameters
    ----------
    result : SimulationResult
    ax : sequence of 6 Axes, optional
        The panels output, internal state, control, errors, weights, robust gain.
    fig : Figure or SubFigure, optional
        Draw the 3 × 2 panels there.
    title : str, optional
        Default: law, mode, initial state and how the run ended.
    """
    root, axes, host = _panels(6, ax, fig, (10, 8), 3, 2, sharex=True)
    sig = result.signals
    t = result.t
    lines = []

    def maybe(panel, name, **kw):
        if name in sig:
            lines.extend(panel.plot(t, sig[name], **kw))

    lines += axes[0].plot(t, result.y, label="y")
    maybe(axes[0], "y_d", label=r"$y_d$", linestyle="--")
    n_z = result.x.shape[1] - result.eta.shape[1]
    for j in range(result.eta.shape[1]):
        lines += axes[1].plot(t, result.eta[:, j], label=result.state_names[n_z + j])
    lines += axes[2].plot(t, result.u, label="u", color="black")
    for name in ("u_L", "u_ad", "u_R"):
        maybe(axes[2], name, label=name, alpha=0.8)
    maybe(axes[3], "e", label="e")
    maybe(axes[3], "e_tilde", label=r"$\tilde e$")
    maybe(axes[4], "norm_w", label=r"$\|w\|$")
    maybe(axes[4], "norm_V", label=r"$\|V\|_F$")
    maybe(axes[5], "phi", label=r"$\varphi$")
    stops = _mark_stop(axes[0], result, result.y, dict(color="black"))
    legends = []
    for panel, name in zip(axes, ("output", "internal state", "control", "errors", "weights",
                                  "robust gain")):
        panel.set_title(name, loc="left", fontsize=10)
        panel.grid(True, alpha=0.3)
        handles = [line for line in panel.lines if not line.get_label().startswith("_")]
        if panel is axes[0] and stops:
            handles.append(_stop_handle())
        if handles:
            legends.append(panel.legend(handles=handles, fontsize=8))
    axes[4].set_xlabel("t [s]")
    axes[5].set_xlabel("t [s]")
    x0 = _format.point(dict(zip(result.state_names, result.x0)), 4)
    ending = "completed" if result.ok else f"{result.status} at t = {result.t_stop:.4g} s: {result.reason}"
    host.suptitle(title or _format.shorten(f"law {result.law} ({result.mode} mode), "
                                           f"x0 = {x0}: {ending}", 120), fontsize=9)
    return Plot(figure=root, axes=axes, artists={"lines": tuple(lines), "stops": tuple(stops),
                                                 "legends": tuple(legends)})


def _outcome_labels(criteria) -> dict:
    """Legend text of each outcome class (the definitions of :func:`nmpnn_design.closed_loop.basins.classify`)."""
    return {"converged": f"converged: tail max|x| ≤ {criteria.converged_tol:g}",
            "bounded": f"bounded: not converged, tail max|x| ≤ {criteria.escape_tol:g}",
            "diverged": f"diverged: left the bound, or tail max|x| > {criteria.escape_tol:g}",
            "failed": "failed: integrator error or timeout (not divergence)"}


def _behaviour_labels(basins) -> dict:
    """Legend text of each long-run class (:mod:`nmpnn_design.closed_loop.long_run`), with the rates measured."""
    rate = np.concatenate([basins.rate[law][basins.behaviour[law] == "converged"] for law in basins.laws])
    rate = rate[np.isfinite(rate)]
    measured = f", rate {np.min(rate):.3g}–{np.max(rate):.3g} /s" if rate.size else ""
    return {"converged": "converged: exponential decay of |e|" + measured,
            "slowly converging": "slowly converging: algebraic decay of |e|",
            "bounded": "bounded: neither decays nor grows",
            "drifting": "drifting: an adaptive parameter does not settle",
            "diverged": "diverged: the plant left 100 × its box (or the bound)",
            "failed": "failed: integrator error, timeout, or the guard on u / controller"}


def _rate_scale(basins):
    """The color scale of the converged runs' rates (a ScalarMappable), or None when no converged run has one."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    rate = np.concatenate([basins.rate[law][basins.behaviour[law] == "converged"] for law in basins.laws])
    rate = rate[np.isfinite(rate)]
    if not rate.size:
        return None
    low, high = float(np.min(rate)), float(np.max(rate))
    return ScalarMappable(norm=Normalize(low, high if high > low else low + max(abs(low), 1e-9)), cmap="viridis")


def plot_basins(basins: BasinResult, *, ax: Optional[Axes] = None, fig: Optional[FigureBase] = None, axes_names: Optional[tuple] = None,
                title: Optional[str] = None, by: Optional[str] = None) -> Plot:
    """One panel per law: each initial condition colored by its outcome
    (:func:`~nmpnn_design.closed_loop.basins.classify`), or with ``by="rate"`` by its long-run class
    (a sweep with ``rates=True``: :func:`~nmpnn_design.closed_loop.long_run.long_run_behaviour`), the converged
    points by their measured decay rate (a color scale, 1/s); the legend defines all the classes and gives their
    counts, "tail" being the last ``criteria.tail_fraction`` of the horizon and x the plant state [z; η].

    Parameters
    ----------
    basins : BasinResult
    ax : Axes or sequence of Axes, optional
        One per law of ``basins.laws``.
    fig : Figure or SubFigure, optional
        Draw the panels (one row) there.
    axes_names : tuple of two state names, optional
        The plotted states (default: the first two that vary).
    title : str, optional
    by : {"outcome", "rate"}, optional
        Default: ``"rate"`` when the sweep classified by rate, else ``"outcome"``.
    """
    if by is None:
        by = "rate" if basins.behaviour else "outcome"
    if by not in ("outcome", "rate"):
        raise InputError(f"must be 'outcome' or 'rate', got {by!r}", "by")
    if by == "rate" and not basins.behaviour:
        raise InputError("the sweep did not classify by rate: sweep(..., rates=True)", "by")
    names = tuple(axes_names) if axes_names else tuple(basins.axes[:2])
    if len(names) == 1:
        names = names + (names[0],)
    if len(names) != 2 or any(n not in basins.state_names for n in names):
        raise InputError(f"need two state names of {basins.state_names}, got {names}", "axes_names")
    i, j = (basins.state_names.index(n) for n in names)
    laws = basins.laws
    root, panels, host = _panels(len(laws), ax, fig, (4.2 * len(laws), 5.0), 1, len(laws), sharey=True)
    ics = basins.initial_conditions
    size = float(np.clip(12000.0 / max(len(ics), 1), 4.0, 80.0))
    labels, colors = ((_outcome_labels(basins.criteria), OUTCOME_COLORS) if by == "outcome" else
                      (_behaviour_labels(basins), BEHAVIOUR_COLORS))
    classes = basins.outcome if by == "outcome" else basins.behaviour
    tail = (f"x = [z; η], tail = last {basins.criteria.tail_fraction:.0%} of [0, {basins.t_final:g}] s" if by == "outcome"
            else f"classified by rate over the last half of [0, {basins.t_final:g}] s (long_run_behaviour)")
    fixed = [k for k in range(ics.shape[1]) if k not in (i, j)]
    slice_text = ", ".join(f"{_state_label(basins.state_names[k])} = {_slice_value(ics[:, k])}" for k in fixed)
    points = []
    scale = _rate_scale(basins) if by == "rate" else None
    for panel, law in zip(panels, laws):
        outcome = classes[law]
        counts = []
        for name, color in colors.items():
            sel = outcome == name
            if scale is not None and name == "converged":       # each point by its measured rate
                points.append(panel.scatter(ics[sel, i], ics[sel, j], s=size, marker="s", c=basins.rate[law][sel],
                                            cmap=scale.cmap, norm=scale.norm, label=labels[name], edgecolors="none"))
            else:
                points.append(panel.scatter(ics[sel, i], ics[sel, j], s=size, marker="s", color=color,
                                            label=labels[name], edgecolors="none"))
            if by == "outcome" or sel.any():         # by rate: the classes present (six do not fit a title)
                counts.append(f"{int(sel.sum())} {name}")
        panel.set_title(f"{_style(law)['label']}\n{', '.join(counts)}", fontsize=9)
        panel.set_xlabel(_state_label(names[0]))
        panel.grid(True, alpha=0.2)
    panels[0].set_ylabel(_state_label(names[1]))
    handles = [Patch(color=color, label=labels[name]) for name, color in colors.items()]
    legend = host.legend(handles=handles, loc="outside lower center", ncol=2 if len(laws) > 1 else 1, fontsize=7,
                         title=tail,
                         title_fontsize=7)
    if scale is not None:
        host.colorbar(scale, ax=list(panels), label="decay rate of |e| of the converged runs (1/s)", shrink=0.8)
    notes = (f"slice of the state space: {slice_text}",) if fixed else ()
    heading = title or f"basins of attraction over t ∈ [0, {basins.t_final:g}] s ({basins.mode} mode)"
    host.suptitle(heading + (f"\nslice: {slice_text}" if fixed else ""), fontsize=10)
    return Plot(figure=root, axes=panels, artists={"points": tuple(points), "legends": (legend,)}, notes=notes)


def plot_manifold(along: Sequence, reached: Sequence = (), *, Td: float, ax: Optional[Axes] = None,
                  fig: Optional[FigureBase] = None, title: Optional[str] = None) -> Plot:
    """The transverse spectrum along the manifold of equilibria: the slowest transverse rate log ρ_t / Td (1/s;
    above 0 unstable) against φ for the points of
    :func:`~nmpnn_design.closed_loop.manifold.along_phi` (a line), and the points where runs settle
    (:func:`~nmpnn_design.closed_loop.manifold.reached`, markers).  Both axes symmetric-log (linear within 10⁻³ of
    0; φ0 = 0⁺ drawn at 0).

    Parameters
    ----------
    along, reached : sequence of ManifoldPoint
        ``reached`` may hold None for runs that settle nowhere (skipped).
    Td : float
        Sample period (the rate of a point is log ρ_t / Td).
    ax : Axes, optional
    fig : Figure or SubFigure, optional
    title : str, optional
    """
    root, (panel,), host = _panels(1, ax, fig, (6.0, 4.0), 1, 1)
    found = [p for p in along if p.found]
    if not found:
        raise InputError("no point of the manifold was found: nothing to draw", "along")
    phi = np.array([0.0 if p.phi < 1e-200 else p.phi for p in found])
    rate = np.array([np.log(p.transverse_spectral_radius) / Td for p in found])
    line = panel.plot(phi, rate, marker="o", color="tab:blue", label="along φ (root re-solved, φ held)")
    settled = [p for p in reached if p is not None and p.found]
    marks = []
    if settled:
        marks = panel.plot([p.phi for p in settled], [np.log(p.transverse_spectral_radius) / Td for p in settled],
                           marker="*", markersize=12, linestyle="none", color="tab:green",
                           label="where the long runs settle (Newton from their end)")
    panel.axhline(0.0, color="black", linewidth=0.8)
    panel.set_yscale("symlog", linthresh=1e-3)
    low, high = panel.get_ylim()
    panel.axhspan(0.0, max(high, 1e-3), color="#d62728", alpha=0.08, label="unstable (rate > 0)")
    panel.set_ylim(low, max(high, 1e-3))
    panel.set_xscale("symlog", linthresh=1e-3)
    panel.set_xlim(0.0, 2.0 * max(float(phi.max()), 1e-2))
    panel.set_xlabel(r"$\varphi$ (adaptive gain of $u_R$)")
    panel.set_ylabel(r"slowest transverse rate $\log\rho_t / T_d$ (1/s)")
    panel.grid(True, alpha=0.2)
    legend = panel.legend(fontsize=7, loc="best")
    host.suptitle(title or "transverse spectrum along the manifold of equilibria", fontsize=10)
    return Plot(figure=root, axes=(panel,), artists={"along": tuple(line), "reached": tuple(marks),
                                                      "legends": (legend,)}, notes=())


def _state_label(name: str) -> str:
    """A state name as a label: ``z1`` → $z_1$, ``eta`` → $\\eta$, ``eta2`` → $\\eta_2$ (others as they are)."""
    match = re.fullmatch(r"(z|eta)(\d*)", name)
    if match is None:
        return name
    base = r"\eta" if match.group(1) == "eta" else "z"
    return f"${base}_{{{match.group(2)}}}$" if match.group(2) else f"${base}$"


def _slice_value(column: np.ndarray) -> str:
    """The value a state is held at on a basin grid (or its range, if it varies)."""
    lo, hi = float(np.min(column)), float(np.max(column))
    return f"{lo:.3g}" if lo == hi else f"{lo:.3g} … {hi:.3g}"


# ---------------------------------------------------------------------------------------
# Fig. 2 in one call
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, kw_only=True, repr=False)
class Fig2Reproduction(Brief):
    """The three runs of Fig. 2, their verdicts, the figure and its notes (clipped axes, coinciding curves)."""

    results: dict
    verdicts: dict
    figure: Figure
    x0: dict
    t_final: float
    k_c: Optional[float]
    k_c_spec: object
    mode: str
    k_c_source: Optional[str] = None
    notes: tuple = ()

    _key_numbers = ("t_final", "k_c")

    def _headline(self) -> str:
        return ", ".join(f"{law}: {v}" for law, v in self.verdicts.items()) + f" ({self.mode})"

    def summary(self) -> str:
        lines = [f"Fig. 2 reproduction: x0 = {_format.point(self.x0)}, t_final = {self.t_final:g} s, "
                 f"{_format.kc(self.k_c_spec, self.k_c, source=self.k_c_source)}, mode = {self.mode}"]
        for law, res in self.results.items():
            d = res.to_dict()["columns"]
            lines.append(f"  {law:7s} {self.verdicts[law]:9s} status={res.status:12s} "
                         f"t_stop={res.t_stop:6.2f}  tail max|y|={d['z1']['tail_max_abs']:.3g}  "
                         f"final y={d['z1']['final']:.3g}  max‖w‖={d.get('norm_w', {}).get('max_abs', float('nan')):.3g}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return to_jsonable({"x0": self.x0, "t_final": self.t_final, "k_c": self.k_c,
                            "k_c_spec": self.k_c_spec, "k_c_source": self.k_c_source, "mode": self.mode,
                            "verdicts": self.verdicts,
                            "runs": {law: r.to_dict() for law, r in self.results.items()}})


def reproduce_fig2(spec, simulator: Simulator, *, t_final: Optional[float] = None, x0=None, laws=LAWS, path=None,
                   k_c_value: Optional[float] = None, k_c_source: Optional[str] = None, ax=None,
                   fig=None) -> Fig2Reproduction:
    """Run the laws of Fig. 2 from one initial state and draw the figure.

    Runs the given simulator and designs nothing (``Design.fig2`` passes its own; another k_c is another
    design: ``Design(spec_with(spec, k_c=...)).fig2()``, :func:`~nmpnn_design.model.spec.spec_with`).

    Parameters
    ----------
    spec : DesignSpec
    simulator : Simulator
        The simulator of this spec's closed loop (:meth:`Design.simulator <nmpnn_design.design.Design.simulator>`).
    t_final, x0 : optional
        Default ``spec.simulation`` (the paper gives neither; docs/simulation.md); x0 a dict by state name or a
        vector, as :meth:`~nmpnn_design.closed_loop.simulate.Simulator.run`.
    laws : sequence of str
        The laws drawn (default all three of :data:`~nmpnn_design.model.spec.LAWS`).
    path : str or Path, optional
        Save the figure there.
    k_c_value : float, optional
        The k_c that ``"auto"`` chose (e.g. ``Design.internal.k_c``), shown in the title and stored;
        None when unknown.
    k_c_source : {"auto", "fallback", "user"}, optional
        How that k_c was chosen (``Design.internal.kc_choice.source``): a ``"fallback"`` (``"auto"`` with an empty
        feasible set) is labelled so in the title and the summary.
    ax, fig : optional
        Where to draw (:func:`plot_fig2`: 4 Axes, or a Figure / SubFigure).
    """

    if not isinstance(simulator, Simulator):
        raise InputError(f"must be a Simulator (e.g. Design.simulator()), got {type(simulator).__name__}", "simulator")
    sim = simulator
    x0 = dict(spec.simulation.x0) if x0 is None else dict(zip(sim.closed_loop.state_names,
                                                               map(float, sim.closed_loop.plant_state(x0))))
    t_final = spec.simulation.t_final if t_final is None else float(t_final)
    results = simulate_laws(sim, laws, t_final=t_final, x0=x0)
    verdicts = {law: classify(r) for law, r in results.items()}
    k_c = k_c_value if spec.internal.k_c == "auto" else spec.internal.k_c
    ends = [r.t_stop for r in results.values()]
    horizon = (f"t ∈ [0, {t_final:g}] s" if max(ends) >= t_final - 1e-9 else
               f"t_final = {t_final:g} s, every run stopped early (the last at {max(ends):.3g} s)")
    drawn = plot_fig2(results, ax=ax, fig=fig,
                      title=f"{spec.name}: x0 = {_format.point(x0, 4)}\n"
                            f"{_format.kc(spec.internal.k_c, k_c, source=k_c_source)}, {sim.mode} mode, {horizon}")
    fig = drawn.figure
    if path is not None:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120)
    return Fig2Reproduction(results=results, verdicts=verdicts, figure=fig, x0=x0, t_final=t_final,
                            k_c=k_c, k_c_spec=spec.internal.k_c, mode=sim.mode, k_c_source=k_c_source,
                            notes=drawn.notes)
