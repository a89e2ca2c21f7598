"""Passivity indices of a rational G = N/D beside its SPR verdict, with exact witnesses.

Definitions (Khalil, *Nonlinear Systems*, 3rd ed., Def. 6.3; python-control
``get_input_ff_index`` / ``get_output_fb_index``)
------------------------------------------------------------------------------------
A system u -> y with storage V >= 0 is *input-feedforward passive* with index nu when
u y >= dV/dt + nu u^2, and *output-feedback passive* with index rho when
u y >= dV/dt + rho y^2 (Khalil's Def. 6.3 with phi(u) = nu u, rho(y) = rho y).  nu is
the largest gain such that G - nu (nu in negative parallel with G) is passive, rho the
largest gain such that G / (1 - rho G) (rho in positive feedback around G) is passive.
For G with D Hurwitz (hidden modes included) these are, in the frequency domain
(KYP lemma, Khalil Lemma 6.2, with PR <=> passive for a minimal realization):

* **nu** = inf over w in [0, inf] of Re G(j w) = inf p(x) / |D|^2(x), x = w^2
  (p of :func:`nmpnn_design.error_dynamics.polynomials.real_part_numerator`), the limit w -> inf included;
* **rho** = inf over w in [0, inf] of Re[1/G(j w)] = inf Re[D(jw) N(-jw)] / |N(jw)|^2,
  i.e. the largest rho with Re G(jw) >= rho |G(jw)|^2 for all w.  This is the index
  when N is Hurwitz too (then 1/G - rho is PR, and so is its inverse G/(1 - rho G));
  for a non-minimum-phase G it is an upper bound (``rho_is_index`` False): no larger
  rho satisfies the frequency inequality, but G/(1 - rho G) may still have unstable
  poles.  Relative degree >= 2 gives rho = -inf (Re 1/G(jw) ~ -w^2 / g).

Both infima come from the rigorously isolated critical points of the ratio
(:func:`nmpnn_design.error_dynamics.polynomials.ratio_minimum`, the machinery of the SPR margin; no grid),
attained at ``nu_omega`` / ``rho_omega`` (inf: only in the limit).  The verdict
``holds`` is "G is passive" (positive real), decided exactly by
:func:`nmpnn_design.error_dynamics.spr.decision.spr_test` (``is_pr``); with D Hurwitz that is nu >= 0.
A frequency grid only draws :func:`plot_passivity`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Optional

from ..core.figure import Plot
from ..core.jsonable import dataclass_to_dict
from ..core.verdict import Verdict
from .polynomials import hurwitz_test, magnitude_squared, ratio_minimum, real_part_numerator
from .spr.decision import spr_test
from .spr.exact import _sign_bands
from .spr.plots import _frequencies
from .spr.result import SPRResult
from .transfer import RationalTF, as_rational

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from ..core.types import Coefficients

__all__ = ["PassivityIndices", "passivity_indices", "plot_passivity"]


@dataclass(frozen=True, kw_only=True, repr=False)
class PassivityIndices(Verdict):
    """Input-feedforward and output-feedback passivity indices of G (module docstring).

    Attributes
    ----------
    holds : bool
        G is passive (PR), exactly (``spr.is_pr``); ``method`` "exact".
    nu, nu_omega : float or None
        nu = inf Re G(jw) and where it is attained (None when D is not Hurwitz or a
        hidden mode is unstable: no index then).
    rho, rho_omega : float or None
        rho = inf Re[1/G(jw)] and where (None as for nu, or when G = 0).
    rho_is_index : bool
        N Hurwitz as well, so rho is the output-feedback index (else an upper bound).
    violation_bands : tuple of (w_lo, w_hi)
        Where Re G(jw) < 0 (exact endpoints), the bands shaded by :func:`plot_passivity`.
    spr : SPRResult
        The exact SPR verdict of the same G (SPR, weak SPR, PR, its witness).
    """

    holds: bool
    reason: str
    nu: Optional[float]
    nu_omega: Optional[float]
    rho: Optional[float]
    rho_omega: Optional[float]
    rho_is_index: bool
    violation_bands: tuple
    spr: SPRResult

    _key_numbers = ("nu", "nu_omega", "rho", "rho_omega")

    @property
    def method(self) -> str:
        return "exact"

    @property
    def witness(self) -> Optional[dict]:
        if self.holds:
            return None
        if self.nu is not None:
            return {"omega": self.nu_omega, "re_G": self.nu}
        return self.spr.witness

    def summary(self) -> str:
        lines = [f"G(s) = {self.spr.G}", f"passive (PR): {self.holds} -- {self.reason}"]
        if self.nu is not None:
            lines.append(f"input-feedforward index nu = inf Re G(jw) = {self.nu:.6g} at "
                         f"w = {self.nu_omega:.6g}")
        if self.rho is not None:
            lines.append(f"output-feedback index rho = inf Re 1/G(jw) = {self.rho:.6g} at "
                         f"w = {self.rho_omega:.6g}"
                         + ("" if self.rho_is_index else " (upper bound: N not Hurwitz)"))
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return dataclass_to_dict(self, exclude=("spr",)) | {"spr": self.spr.to_dict()} \
            | self.protocol_dict()


def _omega(x: float) -> float:
    return math.sqrt(x) if math.isfinite(x) else math.inf


def passivity_indices(num: Coefficients, den: Optional[Coefficients] = None) -> PassivityIndices:
    """The passivity indices nu, rho of G = N/D with the exact PR verdict.

    Parameters
    ----------
    num, den : coefficient lists (highest power first), or ``num`` a python-control
        ``TransferFunction`` / ``StateSpace`` (converted exactly on its realization) /
        :class:`~nmpnn_design.error_dynamics.transfer.RationalTF` / ``(num, den)`` pair.

    Returns
    -------
    PassivityIndices
        nu, rho with their frequencies (module docstring), the Re G < 0 bands, the
        exact SPR result.
    """
    G = as_rational(num, den, "G")
    freq = spr_test(G)
    red: RationalTF = freq.reduced
    stable = bool(freq.hidden_modes_stable) and hurwitz_test(red.den).holds
    p = real_part_numerator(red.num, red.den) if red.num else None
    bands = _sign_bands(p)[0] if p is not None and not p.is_zero() else ()
    nu = nu_w = rho = rho_w = None
    rho_is_index = False
    if not stable:
        reason = f"no passivity index: {freq.reason}"
    else:
        if red.num:
            ext = ratio_minimum(p, magnitude_squared(red.den))
            nu, nu_w = float(ext.value), _omega(ext.x)
            inv = ratio_minimum(real_part_numerator(red.den, red.num), magnitude_squared(red.num))
            rho, rho_w = float(inv.value), _omega(inv.x)
            rho_is_index = hurwitz_test(red.num).holds if len(red.num) > 1 else True
        else:
            nu, nu_w = 0.0, 0.0
        reason = (f"D Hurwitz; nu = inf Re G(jw) = {nu:.6g} "
                  + (">= 0: passive" if freq.is_pr else "< 0: not passive"))
    return PassivityIndices(holds=freq.is_pr, reason=reason, nu=nu, nu_omega=nu_w, rho=rho,
                            rho_omega=rho_w, rho_is_index=rho_is_index, violation_bands=bands,
                            spr=freq)


def plot_passivity(num: Coefficients, den: Optional[Coefficients] = None, *, ax: Optional[Axes] = None,
                   result: Optional[PassivityIndices] = None) -> Plot:
    """Re G(jw) against w (log axis), the bands where Re G(jw) < 0 shaded, nu marked.

    Parameters
    ----------
    num, den
        G = num/den (coefficients highest power first, or a transfer function as ``num``), as in
        :func:`passivity_indices`.
    ax : matplotlib Axes, optional
        Where to draw (a new figure by default).
    result : PassivityIndices, optional
        The indices of G when already computed.

    Returns
    -------
    Plot
        :class:`~nmpnn_design.core.figure.Plot` whose artists are ``"re"`` (the curve), ``"zero"`` (the axis
        line), ``"bands"`` (list of shaded spans), ``"nu"`` (the line Re = nu, or None) and
        ``"nu_point"`` (the marker at (nu_omega, nu) when finite, or None).
    """
    import matplotlib.pyplot as plt
    import numpy as np

    G = as_rational(num, den, "G")
    res = result if result is not None else passivity_indices(G)
    w = _frequencies(G, res.spr, None)
    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 4))
    else:
        fig = ax.figure
    re = np.real(G(1j * w))
    artists = {"re": ax.semilogx(w, re, color="C0", label="Re G(jω)")[0],
               "zero": ax.axhline(0.0, color="k", lw=0.8), "bands": [], "nu": None,
               "nu_point": None}
    for i, (a, b) in enumerate(res.violation_bands):
        artists["bands"].append(ax.axvspan(max(a, w[0]), min(b, w[-1]), color="C3", alpha=0.2,
                                           label="Re G(jω) < 0 (not passive)" if i == 0
                                           else None))
    if res.nu is not None:
        artists["nu"] = ax.axhline(res.nu, color="C2", ls="--", lw=1.0,
                                   label=f"ν = inf Re G(jω) = {res.nu:.3g}")
        if 0 < res.nu_omega < math.inf:
            artists["nu_point"] = ax.plot([res.nu_omega], [res.nu], "o", color="C2")[0]
    ax.set_xlabel("ω [rad/s]")
    ax.set_ylabel("Re G(jω)")
    ax.set_title(f"passive: {res.holds}" + (f" — ν = {res.nu:.3g}, ρ = {res.rho:.3g}"
                                            if res.rho is not None else ""))
    ax.grid(True, which="both", alpha=0.3)
    artists["legends"] = (ax.legend(loc="best", fontsize=8),)
    return Plot(figure=fig, axes=(ax,), artists=artists)
