"""Plots of an SPR test: Re G(jω) and the Nyquist curve with the verdict's bands and witness (a grid draws, never
decides)."""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from ...core.figure import Plot
from ..polynomials import degree, poly_floats
from ..transfer import RationalTF, as_rational
from .decision import spr_test
from .result import SPRResult

__all__ = ["plot_real_part", "plot_nyquist"]


# ----------------------------------------------------------------------------------------
# plots (item 5); a grid draws, never decides
# ----------------------------------------------------------------------------------------


def _frequencies(G: RationalTF, result: SPRResult, omega):
    if omega is not None:
        return np.asarray(omega, dtype=float)
    mags = [abs(z) for z in np.concatenate([np.roots(poly_floats(G.den)),
                                            np.roots(poly_floats(G.num)) if degree(G.num) > 0
                                            else np.array([])]) if abs(z) > 0]
    lo = min(mags + [1.0]) / 100
    hi = max(mags + [1.0]) * 100
    pts = [w for band in result.violation_bands for w in band if 0 < w < math.inf]
    if result.witness_omega:
        pts.append(result.witness_omega)
    lo, hi = min([lo] + [w / 10 for w in pts]), max([hi] + [w * 10 for w in pts])
    return np.logspace(math.log10(lo), math.log10(hi), 2000)


def _prepared(num, den, result, omega, ax, figsize) -> tuple:
    """(G, its SPR result, the frequencies, the figure, the Axes) of a plot: the test run when no ``result`` is
    given, a new figure of ``figsize`` when no ``ax``."""
    import matplotlib.pyplot as plt

    G = as_rational(num, den, "G")
    res = result if result is not None else spr_test(G)
    w = _frequencies(G, res, omega)
    if ax is None:
        fig, ax = plt.subplots(figsize=figsize)
    else:
        fig = ax.figure
    return G, res, w, fig, ax


def plot_real_part(num, den=None, *, result: Optional[SPRResult] = None, omega=None, ax=None):
    """Re G(j w) on a log frequency axis, violation bands shaded, witness marked.

    Returns a :class:`~nmpnn_design.core.figure.Plot`: artists ``"lines"`` (the curve, the zero line),
    ``"bands"`` (shaded Re G < 0), ``"points"`` (the witness), ``"legends"``.
    """
    G, res, w, fig, ax = _prepared(num, den, result, omega, ax, (7, 4))
    re = np.real(G(1j * w))
    lines = (ax.semilogx(w, re, color="C0", label="Re G(jω)")[0], ax.axhline(0.0, color="k", lw=0.8))
    bands = tuple(ax.axvspan(max(a, w[0]), min(b, w[-1]), color="C3", alpha=0.2,
                             label="Re G(jω) < 0" if i == 0 else None)
                  for i, (a, b) in enumerate(res.violation_bands))
    points = ()
    if res.witness_omega is not None and res.witness_omega > 0:
        points = tuple(ax.plot([res.witness_omega], [res.re_at_witness], "o", color="C3",
                               label=f"witness ω* = {res.witness_omega:.3g}, Re = {res.re_at_witness:.3g}"))
    elif res.witness_omega == 0:
        ax.annotate(f"witness ω* = 0, Re G(j0) = {res.re_at_witness:.3g}", (w[0], re[0]),
                    xytext=(10, 20), textcoords="offset points", arrowprops={"arrowstyle": "->"})
    low, high = float(np.min(re)), float(np.max(np.abs(re)))
    if low < 0 and -low < 0.05 * high:  # make a small dip below zero visible
        ax.set_yscale("symlog", linthresh=-low / 10)
    ax.set_xlabel("ω [rad/s]")
    ax.set_ylabel("Re G(jω)")
    ax.set_title(f"SPR: {res.holds}" + ("" if res.margin is None else f" — margin {res.margin:.3g}"))
    ax.grid(True, which="both", alpha=0.3)
    legend = ax.legend(loc="best", fontsize=8)
    return Plot(figure=fig, axes=(ax,), artists={"lines": lines, "bands": bands, "points": points,
                                                 "legends": (legend,)})


def plot_nyquist(num, den=None, *, result: Optional[SPRResult] = None, omega=None, ax=None):
    """Nyquist plot of G (both branches), witness marked; a :class:`~nmpnn_design.core.figure.Plot` (artists
    ``"lines"``: both branches, ``"points"``: the witness, ``"legends"``)."""
    G, res, w, fig, ax = _prepared(num, den, result, omega, ax, (5, 5))
    g = G(1j * w)
    lines = (ax.plot(g.real, g.imag, color="C0", label="G(jω), ω > 0")[0],
             ax.plot(g.real, -g.imag, color="C0", ls="--", alpha=0.6, label="ω < 0")[0])
    ax.axvline(0.0, color="k", lw=0.8)
    ax.axhline(0.0, color="k", lw=0.8)
    points = ()
    if res.witness_omega is not None:
        gw = G(1j * res.witness_omega)
        points = tuple(ax.plot([gw.real], [gw.imag], "o", color="C3", label=f"witness ω* = {res.witness_omega:.3g}"))
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.set_title(f"Nyquist — SPR: {res.holds}")
    ax.grid(True, alpha=0.3)
    legend = ax.legend(loc="best", fontsize=8)
    return Plot(figure=fig, axes=(ax,), artists={"lines": lines, "points": points, "legends": (legend,)})
