"""The verdict of an SPR test (:class:`SPRResult`): definitions in :mod:`nmpnn_design.error_dynamics.spr`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from ...core.jsonable import dataclass_to_dict
from ...core.verdict import Verdict
from ..transfer import RationalTF

__all__ = ["SPRResult"]


# ----------------------------------------------------------------------------------------
# exact frequency-domain test
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, repr=False)
class SPRResult(Verdict):
    """Exact SPR verdict of a proper rational G = N/D (module docstring: definitions).

    Attributes
    ----------
    holds : bool
        G is SPR; ``method`` is ``"exact"``.
    is_weak_spr, is_pr : bool
        The weaker verdicts (SPR => weak SPR => PR).
    hurwitz : bool
        The *given* denominator is Hurwitz (hidden modes included).
    reason : str
        Why it is or is not SPR.
    failed_condition : str or None
        ``"hidden_mode"``, ``"hurwitz"``, ``"relative_degree"``, ``"re_positive"``
        (Re G(j w) <= 0 at some finite w) or ``"infinity"``.
    witness_omega, re_at_witness : float or None
        Where the failing condition is seen: the frequency of the most negative
        Re G(j w) (or where it touches 0) and Re G(j w*) there (<= 0).  None when
        the failure is a pole (``witness_root``) or only at infinity.
    witness_root : complex or None
        The root of D with the largest real part when D is not Hurwitz.
    witness : dict or None
        ``{"omega": witness_omega, "re_G": re_at_witness}`` or ``{"root": witness_root}``.
    limit_at_infinity : float
        G(inf) for relative degree 0, lim w^2 Re G(j w) otherwise.
    margin, margin_omega : float
        SPR margin (module docstring) and where it is attained (inf = only in the limit).
    violation_bands : tuple of (w_lo, w_hi)
        Frequency intervals where Re G(j w) < 0 (exact endpoints: roots of p).
    touching_omegas : tuple
        Frequencies where Re G(j w) = 0 without a sign change.
    reduced : RationalTF
        G after exact cancellation of common factors; ``cancelled`` the factor.
    route : str
        What decided the verdict: ``"sturm"`` (the full exact test on the exact TF),
        ``"kyp-certificate"`` (a KYP certificate proved), ``"witness"`` (Re G(jw*) < 0
        proved) or ``"relative-degree"`` (cᵀb = 0 exactly).  For state-space input
        (:func:`spr_test_ss`) the last three leave ``G``, ``reduced``, ``margin``,
        ``margin_omega`` None, ``p_x`` and the bands empty, ``hurwitz`` and
        ``hidden_modes_stable`` None when not needed; for TF input (:func:`spr_test`)
        ``G``, ``reduced``, ``p_x`` are set and ``margin`` unless ``margin=False``.
    realization : str or None
        For state-space input: which realization was decided.
    """

    holds: bool
    is_weak_spr: bool
    is_pr: bool
    hurwitz: Optional[bool]
    reason: str
    failed_condition: Optional[str]
    witness_omega: Optional[float]
    re_at_witness: Optional[float]
    witness_root: Optional[complex]
    relative_degree: int
    limit_at_infinity: float
    margin: Optional[float]
    margin_omega: Optional[float]
    omega_ref: float
    violation_bands: tuple
    touching_omegas: tuple
    G: Optional[RationalTF]
    reduced: Optional[RationalTF]
    cancelled: tuple
    hidden_modes_stable: Optional[bool]
    p_x: tuple  # p(x), highest power first (exact)
    route: str = "sturm"
    realization: Optional[str] = None

    _key_numbers = ("margin", "margin_omega")

    @property
    def method(self) -> str:
        return "exact"

    @property
    def witness(self) -> Optional[dict]:
        if self.witness_omega is not None:
            return {"omega": self.witness_omega, "re_G": self.re_at_witness}
        if self.witness_root is not None:
            return {"root": self.witness_root}
        return None

    def summary(self) -> str:
        lines = [f"G(s) = {self.G}" if self.G is not None else f"G: {self.realization}",
                 f"SPR: {self.holds}  (weak SPR: {self.is_weak_spr}, PR: {self.is_pr}, "
                 f"denominator Hurwitz: {self.hurwitz})",
                 f"reason: {self.reason}  [route: {self.route}]"]
        if self.margin is not None:
            lines.append(f"SPR margin inf (1 + w^2/{self.omega_ref:g}^2)^k Re G(jw) = "
                         f"{self.margin:.6g} at w = {self.margin_omega:.6g}")
        if self.witness_omega is not None:
            lines.append(f"witness: w* = {self.witness_omega:.6g} rad/s, "
                         f"Re G(jw*) = {self.re_at_witness:.6g}")
        if self.violation_bands:
            lines.append("Re G(jw) < 0 on: " + ", ".join(f"({a:.6g}, {b:.6g})"
                                                        for a, b in self.violation_bands))
        return "\n".join(lines)

    def to_dict(self) -> dict:
        d = dataclass_to_dict(self, exclude=("p_x", "cancelled"))
        d["p_x"] = [str(c) for c in self.p_x]
        d["cancelled"] = [float(c) for c in self.cancelled]
        return d | self.protocol_dict()
