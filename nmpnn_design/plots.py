"""Plots of closed-loop runs: Fig. 2 of the paper, a single run, basins of attraction.

Every function returns a :class:`matplotlib.figure.Figure` built on the Agg
backend (no display needed); save it with ``fig.savefig(path)``.

Fig. 2 of the paper: (a) output y, (b) internal dynamic η, (c) control signal u,
(d) norms of the NN weights; the laws u_L (dash-dot, blue), u_L + u_ad (dotted,
black) and u_L + u_ad − u_R (solid, red).  :func:`reproduce_fig2` runs the three
laws and draws it in one call.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Optional

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from . import _format
from .errors import InputError
from .results import to_jsonable
from .simulate import SimulationOptions, SimulationResult, Simulator, simulate_laws, spec_with
from .spec import LAWS
from .verdict import Brief

__all__ = ["LAW_STYLES", "OUTCOME_COLORS", "plot_fig2", "plot_run", "plot_basins",
           "Fig2Reproduction", "reproduce_fig2"]

#: Line styles of Fig. 2 (paper's caption).
LAW_STYLES = {
    "L": dict(linestyle="-.", color="tab:blue", label=r"$u_L$"),
    "L+ad": dict(linestyle=":", color="black", label=r"$u_L + u_{ad}$"),
    "L+ad-R": dict(linestyle="-", color="tab:red", label=r"$u_L + u_{ad} - u_R$"),
}
OUTCOME_COLORS = {"converged": "#2ca02c", "bounded": "#ffbf00", "diverged": "#d62728",
                  "failed": "#7f7f7f"}


def _figure(figsize) -> Figure:
    fig = Figure(figsize=figsize, constrained_layout=True)
    FigureCanvasAgg(fig)
    return fig


def _style(law: str) -> dict:
    return dict(LAW_STYLES.get(law, dict(linestyle="--", color="tab:green", label=law)))


def _mark_stop(ax, res: SimulationResult, values, style):
    if res.status != "ok" and len(res.t):
        finite = np.flatnonzero(np.isfinite(values))
        if finite.size:
            i = finite[-1]
            ax.plot(res.t[i], values[i], marker="x", color=style["color"], markersize=8)


def plot_fig2(results: Mapping[str, SimulationResult], *, title: Optional[str] = None,
              ylim_factor: float = 3.0) -> Figure:
    """Fig. 2 layout from ``{law: result}`` (any subset of the three laws).

    Panel (b) shows η when dim η = 1 and its norm ‖η‖ (so labelled) when there are several
    internal states.  A run that stopped (diverged / failed) ends with an ``x``.  The y-limits of
    (a)–(c) are clipped to ``ylim_factor`` times the largest typical magnitude of
    the runs (max |.| of a completed run, the 95th percentile in time of a stopped
    one), so that an escape does not flatten the rest (it leaves the axes).
    """
    if not results:
        raise InputError("no results to plot", "results")
    fig = _figure((10, 7))
    axes = fig.subplots(2, 2, sharex=True)
    (ax_y, ax_eta), (ax_u, ax_w) = axes
    n_eta = next(iter(results.values())).eta.shape[1]
    eta_panel = ((r"(b) internal dynamic $\eta$", lambda r: r.eta[:, 0]) if n_eta == 1 else
                 (rf"(b) internal dynamics $\|\eta\|$ ($\eta \in R^{n_eta}$)",
                  lambda r: np.linalg.norm(r.eta, axis=1)))
    panels = [(ax_y, "(a) output y", lambda r: r.y), (ax_eta, *eta_panel),
              (ax_u, "(c) control signal u", lambda r: r.u)]
    for ax, label, get in panels:
        typical, stopped = [], False
        for law, res in results.items():
            style = _style(law)
            values = get(res)
            ax.plot(res.t, values, **style)
            _mark_stop(ax, res, values, style)
            finite = np.abs(values[np.isfinite(values)])
            if finite.size:
                typical.append(np.max(finite) if res.ok else np.percentile(finite, 95))
            stopped |= not res.ok
        if stopped and typical and max(typical) > 0:
            lim = ylim_factor * max(typical)
            ax.set_ylim(-lim, lim)
        ax.set_title(label, loc="left", fontsize=10)
        ax.grid(True, alpha=0.3)
    for law, res in results.items():
        style = _style(law)
        if "norm_w" in res.signals:
            ax_w.plot(res.t, res.signals["norm_w"], **dict(style, label=style["label"] + r": $\|w\|$"))
        if "norm_V" in res.signals:
            ax_w.plot(res.t, res.signals["norm_V"], **dict(style, linewidth=2.5, alpha=0.5,
                                                           label=style["label"] + r": $\|V\|_F$"))
    ax_w.set_title("(d) norm of the NN weights", loc="left", fontsize=10)
    ax_w.grid(True, alpha=0.3)
    ax_w.legend(fontsize=7)
    ax_y.legend(fontsize=8)
    for ax in (ax_u, ax_w):
        ax.set_xlabel("t [s]")
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def plot_run(result: SimulationResult, *, title: Optional[str] = None) -> Figure:
    """One run: y and y_d; η; u with u_L, u_ad, u_R; e and ẽ; ‖w‖, ‖V‖_F and φ."""
    fig = _figure((10, 8))
    axes = fig.subplots(3, 2, sharex=True).ravel()
    sig = result.signals
    t = result.t

    def maybe(ax, name, **kw):
        if name in sig:
            ax.plot(t, sig[name], **kw)

    axes[0].plot(t, result.y, label="y")
    maybe(axes[0], "y_d", label=r"$y_d$", linestyle="--")
    for j in range(result.eta.shape[1]):
        axes[1].plot(t, result.eta[:, j], label=result.state_names[result.x.shape[1] - result.eta.shape[1] + j])
    axes[2].plot(t, result.u, label="u", color="black")
    for name in ("u_L", "u_ad", "u_R"):
        maybe(axes[2], name, label=name, alpha=0.8)
    maybe(axes[3], "e", label="e")
    maybe(axes[3], "e_tilde", label=r"$\tilde e$")
    maybe(axes[4], "norm_w", label=r"$\|w\|$")
    maybe(axes[4], "norm_V", label=r"$\|V\|_F$")
    maybe(axes[5], "phi", label=r"$\varphi$")
    for ax, name in zip(axes, ("output", "internal state", "control", "errors", "weights",
                               "robust gain")):
        ax.set_title(name, loc="left", fontsize=10)
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=8)
    axes[4].set_xlabel("t [s]")
    axes[5].set_xlabel("t [s]")
    fig.suptitle(title or _format.shorten(f"law {result.law} ({result.mode}): {result.status} — {result.reason}", 110),
                 fontsize=9)
    return fig


def plot_basins(basins, *, axes_names: Optional[tuple] = None, title: Optional[str] = None) -> Figure:
    """One panel per law: each initial condition colored by its outcome
    (converged / bounded / diverged / failed).

    ``axes_names`` chooses the two plotted states (default: the first two that vary).
    """
    names = tuple(axes_names) if axes_names else tuple(basins.axes[:2])
    if len(names) == 1:
        names = names + (names[0],)
    if len(names) != 2 or any(n not in basins.state_names for n in names):
        raise InputError(f"need two state names of {basins.state_names}, got {names}", "axes_names")
    i, j = (basins.state_names.index(n) for n in names)
    laws = basins.laws
    fig = _figure((4.2 * len(laws), 4.6))
    panels = np.atleast_1d(fig.subplots(1, len(laws), sharey=True))
    ics = basins.initial_conditions
    size = float(np.clip(12000.0 / max(len(ics), 1), 4.0, 80.0))
    for ax, law in zip(panels, laws):
        outcome = basins.outcome[law]
        for name, color in OUTCOME_COLORS.items():
            sel = outcome == name
            if sel.any():
                ax.scatter(ics[sel, i], ics[sel, j], s=size, marker="s", color=color,
                           label=f"{name} ({int(sel.sum())})", edgecolors="none")
        ax.set_title(_style(law)["label"], fontsize=11)
        ax.set_xlabel(names[0])
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)
        ax.grid(True, alpha=0.2)
    panels[0].set_ylabel(names[1])
    fig.suptitle(title or f"basins of attraction over t ∈ [0, {basins.t_final:g}] s ({basins.mode} mode)",
                 fontsize=10)
    return fig


# ---------------------------------------------------------------------------------------
# Fig. 2 in one call
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, kw_only=True, repr=False)
class Fig2Reproduction(Brief):
    """The three runs of Fig. 2, their verdicts and the figure."""

    results: dict
    verdicts: dict
    figure: Figure
    x0: dict
    t_final: float
    k_c: Optional[float]
    k_c_spec: object
    mode: str

    _key_numbers = ("t_final", "k_c")

    def _headline(self) -> str:
        return ", ".join(f"{law}: {v}" for law, v in self.verdicts.items()) + f" ({self.mode})"

    def summary(self) -> str:
        lines = [f"Fig. 2 reproduction: x0 = {_format.point(self.x0)}, t_final = {self.t_final:g} s, "
                 f"{_format.kc(self.k_c_spec, self.k_c)}, mode = {self.mode}"]
        for law, res in self.results.items():
            d = res.to_dict()["columns"]
            lines.append(f"  {law:7s} {self.verdicts[law]:9s} status={res.status:12s} "
                         f"t_stop={res.t_stop:6.2f}  tail max|y|={d['z1']['tail_max_abs']:.3g}  "
                         f"final y={d['z1']['final']:.3g}  max‖w‖={d.get('norm_w', {}).get('max_abs', float('nan')):.3g}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return to_jsonable({"x0": self.x0, "t_final": self.t_final, "k_c": self.k_c,
                            "k_c_spec": self.k_c_spec, "mode": self.mode, "verdicts": self.verdicts,
                            "runs": {law: r.to_dict() for law, r in self.results.items()}})


def reproduce_fig2(spec, *, t_final: Optional[float] = None, x0=None, k_c=None,
                   mode: Optional[str] = None, laws=LAWS, options: Optional[SimulationOptions] = None,
                   controller=None, simulator: Optional[Simulator] = None, path=None,
                   k_c_value: Optional[float] = None) -> Fig2Reproduction:
    """Run the laws of Fig. 2 from one initial state and draw the figure.

    Parameters
    ----------
    spec : DesignSpec
    t_final, x0 : optional
        Default ``spec.simulation`` (the paper gives neither; docs/simulation.md).
    k_c : float or "auto", optional
        Override ``internal.k_c`` (the printed k_c = −4 destabilises the η-subsystem,
        erratum 2; ``"auto"`` is the corrected design).
    mode : "delayed" or "implicit", optional
    simulator : Simulator, optional
        An existing simulator of this spec's closed loop (e.g. :meth:`Design.simulator`); then
        ``k_c``, ``mode``, ``options`` and ``controller`` must not be given.
    path : str or Path, optional
        Save the figure there.
    k_c_value : float, optional
        The k_c that ``"auto"`` chose (e.g. ``Design.internal.k_c``), shown in the title and stored;
        None when unknown.
    """
    from .basins import classify

    if simulator is not None and (k_c, mode, options, controller) != (None, None, None, None):
        raise InputError("give either simulator or k_c/mode/options/controller, not both", "simulator")
    if k_c is not None:
        spec = spec_with(spec, k_c=k_c)
    sim = simulator or Simulator.from_spec(spec, mode=mode, controller=controller, options=options)
    x0 = dict(spec.simulation.x0) if x0 is None else dict(x0)
    t_final = spec.simulation.t_final if t_final is None else float(t_final)
    results = simulate_laws(spec, laws, t_final=t_final, x0=x0, simulator=sim)
    verdicts = {law: classify(r) for law, r in results.items()}
    k_c = k_c_value if spec.internal.k_c == "auto" else spec.internal.k_c
    fig = plot_fig2(results, title=f"{spec.name}: x0 = {_format.point(x0, 4)}, "
                                   f"{_format.kc(spec.internal.k_c, k_c)}, {sim.mode} mode")
    if path is not None:
        fig.savefig(path, dpi=120)
    return Fig2Reproduction(results=results, verdicts=verdicts, figure=fig, x0=x0, t_final=t_final,
                            k_c=k_c, k_c_spec=spec.internal.k_c, mode=sim.mode)
