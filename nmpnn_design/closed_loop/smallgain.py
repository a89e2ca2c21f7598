"""Theorem 3: the small-gain condition (56) from the ISPS constants and the error-dynamics bound.

Theorem 3 interconnects Σ_x1 (here the internal dynamics, x1 = η) and Σ_x2
(the tracking-error dynamics, x2 = e) with

    V̇1 ≤ −k11‖x1‖² + γ11‖x2‖² + γ12‖δ‖²      (54)
    V̇2 ≤ −k21‖x2‖² + γ21‖x1‖² + γ22‖δ‖²      (55)

and asks for 0 < ε1, ε2 < 1 with γ11γ21 / ((1−ε1)k11 (1−ε2)k21) < 1 (56).

Where the constants come from
-----------------------------
* k11, γ11, γ12: the ISPS certificate of the internal design
  (:mod:`nmpnn_design.section3.isps`: L̇1 ≤ −a‖η‖² + b|e|² + d proved on the box), so
  k11 = a, γ11 = b and γ12‖δ‖² = d (a constant: δ ≡ 1).
* k21, γ21: Theorem 2, eq. (49), from the KYP certificate (33)–(34) of Ḡ
  (:func:`nmpnn_design.error_dynamics.spr.kyp.kyp_certificate`): L̇2 ≤ −½Q_m‖ξ‖² ≤ −½Q_m/‖c_cl‖²·|ẽ|².
  The printed (49) then writes −½Q_m/(G_inf²‖c_cl‖²)|ẽ|²; to reach (55) in
  x2 = e one needs |ẽ| ≥ G_inf|e|, which gives ½Q_m·G_inf²/‖c_cl‖² (G_inf
  multiplies, it does not divide) — and holds only in the L2 sense (Parseval,
  zero initial filter state), not pointwise in time.  Both values are reported;
  the verdict uses the corrected one.
* γ21: (49) contains no η term, hence γ21 = 0 as the Remark says.  The
  η-dependence of the error dynamics is not absent, it is hidden in Lemma 2:
  the disturbance y_d^{(r)} (and Δ) depend on η and are bounded by φ*T⁻¹g only
  on the compact set.  :func:`check_small_gain` measures that hidden part
  (``disturbance_sup``, ``disturbance_eta_gain``) so the user sees what γ21 = 0
  rests on.

With γ21 = 0 the left side of (56) is 0, so (56) holds for every ε as soon as
k11 > 0 and k21 > 0: the check then reduces to "Σ_η has an ISPS certificate
and Ḡ has a KYP certificate".  The caveats that limit what this proves are
listed in the result (``caveats``), never hidden.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Optional

import casadi as ca
import numpy as np

from ..core.errors import InputError
from ..core.jsonable import dataclass_to_dict
from ..core.validate import finite_number, finite_square_matrix
from ..core.verdict import Brief, Verdict
from ..model.plant import chain_rates

if TYPE_CHECKING:
    from ..error_dynamics.linear import ErrorDynamics
    from ..error_dynamics.spr.kyp import KYPResult
    from ..model.spec import DesignSpec
    from ..section3.reference import InternalDesign

__all__ = ["SmallGainResult", "small_gain_condition", "ErrorDynamicsBound", "error_dynamics_bound",
           "hidden_disturbance", "check_small_gain"]


def _number(value, parameter: str, *, nonnegative: bool = False) -> float:
    value = finite_number(value, parameter)
    if nonnegative and value < 0:
        raise InputError(f"must be ≥ 0, got {value}", parameter)
    return value


@dataclass(frozen=True, kw_only=True, repr=False)
class SmallGainResult(Verdict):
    """Verdict of the small-gain condition (56) of Theorem 3.

    Attributes
    ----------
    holds : bool or None
        (56) holds for the ``eps1``, ``eps2`` found; None when a constant is
        unavailable because its certificate is undecided.  ``method`` "numeric"
        (floating point on the certified constants); ``witness`` the ratio when
        (56) fails for every ε.
    reason : str
    k11, gamma11, gamma12, k21, gamma21, gamma22 : float or None
        The constants of (54)–(55).
    ratio : float or None
        γ11γ21/(k11k21), the infimum of the left side of (56) over ε (ε → 0).
    eps1, eps2 : float or None
        Constants in (0, 1) satisfying (56) (None when none exist).
    lhs : float or None
        Left side of (56) at (eps1, eps2).
    k21_printed : float or None
        ½Q_m/(G_inf²‖c_cl‖²) as printed in (49) (reported, not used).
    sources : dict
        Where each constant came from (certificate verdicts and reasons).
    disturbance_sup, disturbance_eta_gain : float or None
        sup over the box of |y_d^{(r)} − (the y_d^{(r)} used in v)| along the
        true plant, and sup |·|/‖η‖ at z = 0: the η-dependent input of the
        error dynamics that Lemma 2 absorbs (why γ21 = 0 is only local).
    caveats : tuple of str
    """

    holds: Optional[bool]
    reason: str
    k11: Optional[float]
    gamma11: Optional[float]
    gamma12: Optional[float]
    k21: Optional[float]
    gamma21: Optional[float]
    gamma22: Optional[float]
    ratio: Optional[float]
    eps1: Optional[float]
    eps2: Optional[float]
    lhs: Optional[float]
    k21_printed: Optional[float] = None
    sources: dict = field(default_factory=dict)
    disturbance_sup: Optional[float] = None
    disturbance_eta_gain: Optional[float] = None
    caveats: tuple = ()

    _key_numbers = ("ratio", "lhs", "k11", "gamma11", "k21", "gamma21")

    @property
    def method(self) -> str:
        return "numeric"

    @property
    def witness(self) -> Optional[dict]:
        if self.holds is False and self.ratio is not None:
            return {"ratio": self.ratio}
        return None


def small_gain_condition(k11, gamma11, k21, gamma21, *, gamma12=0.0, gamma22=0.0) -> SmallGainResult:
    """Decide (56) for given constants.

    (1−ε1)(1−ε2) < 1 for ε in (0, 1), so (56) holds for some ε iff k11 > 0,
    k21 > 0 and ratio = γ11γ21/(k11k21) < 1; then ε1 = ε2 = (1 − √ratio)/2
    works ((1−ε)² = ((1+√ratio)/2)² > ratio).

    Raises
    ------
    InputError
        Non-finite constants, negative γ's.
    """
    k11, k21 = _number(k11, "k11"), _number(k21, "k21")
    g11 = _number(gamma11, "gamma11", nonnegative=True)
    g21 = _number(gamma21, "gamma21", nonnegative=True)
    g12 = _number(gamma12, "gamma12", nonnegative=True)
    g22 = _number(gamma22, "gamma22", nonnegative=True)
    consts = dict(k11=k11, gamma11=g11, gamma12=g12, k21=k21, gamma21=g21, gamma22=g22)
    for name, k in (("k11", k11), ("k21", k21)):
        if k <= 0:
            return SmallGainResult(holds=False, reason=f"{name} = {k:.6g} ≤ 0: the subsystem has no "
                                   "decay (no ISS-Lyapunov bound (54)/(55))", ratio=None, eps1=None,
                                   eps2=None, lhs=None, **consts)
    ratio = g11 * g21 / (k11 * k21)
    if ratio >= 1:
        return SmallGainResult(holds=False, reason=f"γ11γ21/(k11k21) = {ratio:.6g} ≥ 1: (56) fails "
                               "for every ε1, ε2 in (0, 1)", ratio=ratio, eps1=None, eps2=None, lhs=None,
                               **consts)
    eps = 0.5 * (1 - math.sqrt(ratio))
    lhs = ratio / (1 - eps) ** 2
    note = " (γ21 = 0: the left side vanishes for every ε)" if g21 == 0 else ""
    return SmallGainResult(holds=True, reason=f"(56) holds: {g11:.6g}·{g21:.6g}/((1−{eps:.4g})·"
                           f"{k11:.6g}·(1−{eps:.4g})·{k21:.6g}) = {lhs:.6g} < 1{note}", ratio=ratio,
                           eps1=eps, eps2=eps, lhs=lhs, **consts)


@dataclass(frozen=True, kw_only=True, repr=False)
class ErrorDynamicsBound(Brief):
    """Theorem 2, eq. (49): L̇2 ≤ −½Q_m‖ξ‖² and its forms in ẽ and e.

    Attributes
    ----------
    Q_m : float
        λ_min(Q) of the KYP pair (33).
    c_norm : float
        ‖c_cl‖ (ẽ = c_clᵀξ, so |ẽ| ≤ ‖c_cl‖‖ξ‖).
    G_inf : float
        inf_ω |G_ad(jω)|.
    k_xi, k_e_tilde : float
        ½Q_m and ½Q_m/‖c_cl‖².
    k21 : float
        ½Q_m G_inf²/‖c_cl‖² (in |e|², if |ẽ| ≥ G_inf|e| held).
    k21_printed : float
        ½Q_m/(G_inf²‖c_cl‖²) as printed (inf when G_inf = 0).
    gamma21 : float
        0: no η term in (49).
    """

    Q_m: float
    c_norm: float
    G_inf: float
    k_xi: float
    k_e_tilde: float
    k21: float
    k21_printed: float
    gamma21: float

    _key_numbers = ("Q_m", "c_norm", "G_inf", "k21", "k21_printed")

    def _headline(self) -> str:
        return "eq. (49): L2' ≤ −½Q_m‖ξ‖²"

    def to_dict(self) -> dict:
        return dataclass_to_dict(self)


def error_dynamics_bound(P, Q, c_cl, G_inf) -> ErrorDynamicsBound:
    """The constants of (49) from the KYP matrices P, Q, the output vector c_cl and G_inf.

    Raises
    ------
    InputError
        Shapes that do not match, P or Q not symmetric positive definite,
        c_cl = 0, G_inf negative or not finite.
    """
    P, Q = np.asarray(P, dtype=float), np.asarray(Q, dtype=float)
    c = np.asarray(c_cl, dtype=float).ravel()
    n = c.size
    for name, M in (("P", P), ("Q", Q)):
        if M.shape != (n, n):   # (no atleast_2d here: a 1-D P is a shape error)
            raise InputError(f"must be a finite {n}×{n} matrix (c_cl has {n} entries), got "
                             f"shape {M.shape}", name)
        finite_square_matrix(M, n, name, what=f" (c_cl has {n} entries)")
        if np.max(np.abs(M - M.T)) > 1e-9 * max(1.0, np.max(np.abs(M))):
            raise InputError("must be symmetric", name)
        if np.linalg.eigvalsh(0.5 * (M + M.T)).min() <= 0:
            raise InputError("must be positive definite (KYP, eq. 33)", name)
    c_norm = float(np.linalg.norm(c))
    if c_norm == 0:
        raise InputError("must be non-zero", "c_cl")
    G_inf = _number(G_inf, "G_inf", nonnegative=True)
    Q_m = float(np.linalg.eigvalsh(0.5 * (Q + Q.T)).min())
    k_et = 0.5 * Q_m / c_norm ** 2
    return ErrorDynamicsBound(Q_m=Q_m, c_norm=c_norm, G_inf=G_inf, k_xi=0.5 * Q_m, k_e_tilde=k_et,
                              k21=k_et * G_inf ** 2,
                              k21_printed=k_et / G_inf ** 2 if G_inf > 0 else math.inf, gamma21=0.0)


def hidden_disturbance(spec, reference: ca.Function, *, n_random: int = 20000, seed: int = 0) -> tuple:
    """sup |d| and sup |d(0, η)|/‖η‖ of d = y_d^{(r)} − (y_d^{(r)} used in v), eq. (17)–(18).

    y_d^{(r)} along the true plant: r-th Lie derivative of y_d(η) along
    (ż1..ż_{r−1} = z2..z_r, η̇ = f_η(z1, η)); ż_r is never needed because
    y_d^{(r)} involves z1^{(r−1)} = z_r at most.  Sampled on the spec's z × η box.
    """
    from ..controller.build import yd_derivative_expression

    plant = spec.plant
    z, eta = plant.z, plant.eta
    yd = reference(eta)
    field_ = ca.vertcat(chain_rates(z), ca.SX.zeros(1), plant.f_eta)   # ż_r never enters
    x = ca.vertcat(z, eta)
    true = yd
    for _ in range(plant.r):
        true = ca.mtimes(ca.jacobian(true, x), field_)
    used = yd_derivative_expression(spec, yd, eta, z[0], spec.nn.yd_derivative)
    fn = ca.Function("d", [x], [true - used])
    box = spec.sets.z.product(spec.sets.eta)
    pts = np.vstack([box.grid(9), box.sample(n_random, seed)])
    vals = np.abs(np.array(fn.map(pts.shape[0])(pts.T), dtype=float).ravel())
    zero_z = pts.copy()
    zero_z[:, :plant.r] = 0.0
    norms = np.linalg.norm(zero_z[:, plant.r:], axis=1)
    keep = norms > 1e-9
    vz = np.abs(np.array(fn.map(pts.shape[0])(zero_z.T), dtype=float).ravel())
    gain = float(np.max(vz[keep] / norms[keep])) if keep.any() else 0.0
    return float(np.max(vals)), gain


def check_small_gain(spec: DesignSpec, *, internal: InternalDesign, kyp: KYPResult,
                     error_dynamics: ErrorDynamics) -> SmallGainResult:
    """Theorem 3 for a design: constants from its certificates, verdict, caveats.

    Takes what a design computed and computes no design itself (``Design.small_gain`` calls it with the
    session's results).

    Parameters
    ----------
    spec : DesignSpec
    internal : InternalDesign
        The Section 3 design with its ISPS certificate (``Design.internal``,
        :func:`~nmpnn_design.section3.reference.design_internal`).
    kyp : KYPResult
        The KYP certificate of Ḡ (``Design.kyp``, :func:`~nmpnn_design.error_dynamics.spr.kyp.kyp_certificate`).
    error_dynamics : ErrorDynamics
        G_inf and Ḡ (``Design.error_dynamics``, :func:`~nmpnn_design.error_dynamics.linear.error_dynamics_from_spec`).
    """
    ed = error_dynamics
    isps = internal.isps
    sources = {"isps": None if isps is None else {"holds": isps.holds, "method": isps.method,
                                                    "reason": isps.reason},
               "kyp": {"holds": kyp.holds, "status": kyp.status, "reason": kyp.reason},
               "gamma21": "eq. (49) has no η term (the Remark's γ21 = 0)",
               "k21": "½Q_m G_inf²/‖c_cl‖² (eq. 49 with |ẽ| ≥ G_inf|e|; printed form divides by G_inf²)"}
    d_sup, d_gain = hidden_disturbance(spec, internal.reference_function)
    caveats = [
        "γ21 = 0 only because Lemma 2 bounds the whole disturbance of the error dynamics by "
        f"φ*T⁻¹g on the compact set; that disturbance depends on η (sup |y_d^(r) − used| = "
        f"{d_sup:.4g} on the box; at z = 0 it reaches {d_gain:.4g}·‖η‖), so the conclusion is "
        "local to trajectories that stay in the box.",
        "L2 (48) depends on ξ, w̃, Ṽ, φ̃, not on x2 = e alone, and L̇2 ≤ −½Q_m‖ξ‖² is only "
        "negative semidefinite in that state: hypothesis (55) of Theorem 3 is not met as stated.",
        "(49)'s step from ẽ to e uses |ẽ(t)| ≥ G_inf|e(t)|, true only in L2 (zero initial "
        "filter state), and the printed form divides by G_inf² where it should multiply.",
    ]
    if isps is not None and isps.holds:
        caveats.append(f"the ISPS certificate covers e ∈ [{isps.e_range[0]:.4g}, "
                       f"{isps.e_range[1]:.4g}] only (γ11 is a local gain).")
    if isps is not None and isps.d:
        caveats.append(f"Σ_η is only ISPS (d = {isps.d:.4g} > 0): the interconnection is at best "
                       "ISPS / uniformly ultimately bounded, not ISS.")
    extra = dict(sources=sources, disturbance_sup=d_sup, disturbance_eta_gain=d_gain,
                 caveats=tuple(caveats))
    missing = []
    if isps is None or isps.holds is not True:
        missing.append(("isps", None if isps is None else isps.holds,
                        "no ISPS certificate for Σ_η" + ("" if isps is None else f": {isps.reason}")))
    if kyp.holds is not True:   # undecided KYP counts as no certificate (False), as before
        missing.append(("kyp", False, f"no KYP certificate for Ḡ, so no bound (49): {kyp.reason}"))
    if missing:
        holds = None if any(v is None for _, v, _ in missing) and not any(
            v is False for _, v, _ in missing) else False
        nones = dict(k11=None, gamma11=None, gamma12=None, k21=None, gamma21=None, gamma22=None,
                     ratio=None, eps1=None, eps2=None, lhs=None)
        if isps is not None and isps.holds:
            nones.update(k11=isps.a, gamma11=isps.b, gamma12=isps.d)
        return SmallGainResult(holds=holds, reason="Theorem 3 cannot be applied: " +
                               "; ".join(text for _, _, text in missing), **nones, **extra)
    bound = error_dynamics_bound(kyp.P, kyp.Q, kyp.c, ed.G_inf)
    core = small_gain_condition(isps.a, isps.b, bound.k21, bound.gamma21, gamma12=isps.d)
    return SmallGainResult(holds=core.holds, reason=core.reason, k11=core.k11, gamma11=core.gamma11,
                           gamma12=core.gamma12, k21=core.k21, gamma21=core.gamma21,
                           gamma22=core.gamma22, ratio=core.ratio, eps1=core.eps1, eps2=core.eps2,
                           lhs=core.lhs, k21_printed=bound.k21_printed, **extra)
