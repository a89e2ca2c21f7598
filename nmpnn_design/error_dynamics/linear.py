"""The linear error dynamics of Section 4.2.

* :func:`error_dynamics` -- G(s) of eq. (27), rho of eq. (28), degree rule (29), Gbar = G T of eq. (31) with
  p = 2 deg(D_L) + r, the realization (32), and the checks of Section 4.2 and eq. (49) (G_ad(0) != 0, G_inf, the
  T^{-1} conditions of Lemma 2, :func:`check_filter`).

Everything decided here is decided exactly (:mod:`.polynomials`, :mod:`.transfer`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction
from typing import TYPE_CHECKING, Optional

import flint
import numpy as np

from ..core.errors import InputError
from ..core.jsonable import dataclass_to_dict
from ..core.validate import relative_degree
from ..core.verdict import Brief, Verdict
from ..proofs.exact import fmpq_of
from .polynomials import (
    HurwitzResult,
    Poly,
    degree,
    from_fmpq,
    hurwitz_test,
    magnitude_squared,
    nonnegative_on_halfline,
    poly_floats,
    poly_str,
    ratio_minimum,
    roots,
    roots_float,
    to_fmpq,
)
from .transfer import RationalTF, as_polynomial_tf, as_rational

if TYPE_CHECKING:
    from ..model.spec import DesignSpec

__all__ = ["FilterCheck", "check_filter", "Realization", "companion_realization", "ErrorDynamics", "error_dynamics", "error_dynamics_from_spec"]


# ----------------------------------------------------------------------------------------
# T^{-1}(s) conditions (Section 4.2, Lemma 2)
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, repr=False)
class FilterCheck(Verdict):
    """The two conditions of Section 4.2 on the low-pass filter T^{-1}(s).

    ``hinf_holds``: ||T^{-1}||_inf <= 1, decided exactly as
    |T(j w)|^2 - 1 >= 0 on x = w^2 in [0, inf); ``hinf_norm`` its value and
    ``hinf_omega`` where it is attained.
    ``overshoot_holds``: the step response of T^{-1} has no overshoot (True /
    False / None = undecided; ``no_overshoot`` spells it ``"holds"``, ``"fails"``
    or ``"undecided"``); ``overshoot_reason`` says how it was decided.
    Decided exactly: T not Hurwitz (fails), deg T <= 1 or all roots real and
    negative (holds: the impulse response is a convolution of positive
    exponentials, so the step response is monotone), deg T = 2 with complex
    roots (fails, overshoot exp(-pi zeta / sqrt(1 - zeta^2))).  Otherwise an
    overshoot is searched for with ball arithmetic (rigorous ``fails`` witness,
    ``method`` "proved"); when none is found the verdict is undecided.

    ``holds`` is both conditions (False if either fails, None if the overshoot is
    undecided and the H-infinity bound holds).
    """

    T: Poly
    hurwitz: bool
    hinf_norm: float
    hinf_omega: float
    hinf_holds: bool
    overshoot_holds: Optional[bool]
    overshoot: Optional[float]
    overshoot_time: Optional[float]
    overshoot_reason: str
    real_negative_roots: bool
    method: str

    _key_numbers = ("hinf_norm", "overshoot", "overshoot_time")

    @property
    def no_overshoot(self) -> str:
        """``"holds"``, ``"fails"`` or ``"undecided"`` (from ``overshoot_holds``)."""
        return {True: "holds", False: "fails", None: "undecided"}[self.overshoot_holds]

    @property
    def holds(self) -> Optional[bool]:
        if not self.hinf_holds or self.overshoot_holds is False:
            return False
        return self.overshoot_holds

    @property
    def reason(self) -> str:
        return (f"||T^-1||_inf = {self.hinf_norm:.6g} ({'<=' if self.hinf_holds else '>'} 1); "
                f"step response without overshoot {self.no_overshoot}: {self.overshoot_reason}")

    @property
    def witness(self) -> Optional[dict]:
        if self.overshoot_holds is False and self.overshoot_time is not None:
            return {"t": self.overshoot_time, "overshoot": self.overshoot}
        if not self.hinf_holds:
            return {"omega": self.hinf_omega, "hinf_norm": self.hinf_norm}
        return None

    def _headline(self) -> str:
        return (f"||T^-1||_inf {'<=' if self.hinf_holds else '>'} 1, "
                f"no overshoot {self.no_overshoot}")

    def to_dict(self) -> dict:
        d = dataclass_to_dict(self, exclude=("T",))
        d["T"] = [float(c) for c in self.T]
        d["no_overshoot"] = self.no_overshoot
        return d | self.protocol_dict()


def check_filter(T, name: str = "T") -> FilterCheck:
    """Decide ||T^{-1}||_inf <= 1 and 'step response of T^{-1} without overshoot'.

    Parameters
    ----------
    T : coefficient list (highest power first) or TransferFunction with constant denominator
        The polynomial T(s) of eqs. (29)-(31); T^{-1}(s) = 1/T(s) is the low-pass filter.
    """
    T = as_polynomial_tf(T, name)
    if T[-1] == 0:
        raise InputError("T(0) = 0: T^{-1}(s) = 1/T(s) has a pole at s = 0", name)
    hz = hurwitz_test(T, name)
    mag = magnitude_squared(T)
    ext = ratio_minimum(mag, flint.fmpq_poly([1]))
    hinf = math.inf if ext.value <= 0 else 1.0 / math.sqrt(ext.value)
    hinf_omega = math.sqrt(ext.x) if math.isfinite(ext.x) else math.inf
    hinf_holds = hz.holds and nonnegative_on_halfline(mag - 1)
    rts = roots(T)
    real_neg = all(z.imag == 0 and z.real < 0 for z, _ in rts)
    n = degree(T)
    overshoot, t_os = None, None
    method = "exact"
    if not hz.holds:
        verdict, why = "fails", f"T^(-1) is unstable: {hz.reason}"
    elif T[-1] < 0:  # Hurwitz: all coefficients share the sign of T(0)
        verdict = "fails"
        why = (f"T(0) = {float(T[-1]):.6g} < 0: T^(-1) flips the sign of positive signals "
               "(Lemma 2 needs T^(-1) g > 0 for g > 0)")
    elif n <= 1 or real_neg:
        verdict = "holds"
        why = ("all roots of T are real and negative (certified): the impulse response of "
               "T^(-1) is a convolution of positive exponentials, so the step response is "
               "monotone" if n > 1 else "first-order lag: monotone step response")
    elif n == 2:
        a2, a1, a0 = (float(c) for c in T)
        wn = math.sqrt(a0 / a2)
        zeta = a1 / (2 * a2 * wn)
        overshoot = math.exp(-math.pi * zeta / math.sqrt(1 - zeta * zeta))
        t_os = math.pi / (wn * math.sqrt(1 - zeta * zeta))
        verdict = "fails"
        why = (f"second order with complex roots (zeta = {zeta:.6g} < 1): overshoot "
               f"{100 * overshoot:.4g} % at t = {t_os:.6g}")
    else:
        found = _rigorous_overshoot(T)
        method = "proved"
        if found is None:
            verdict = "undecided"
            why = ("T has complex roots and order > 2: no overshoot found by a rigorous "
                   "ball-arithmetic search, but its absence is not proved (outside the class "
                   "decided exactly: real negative roots, or order <= 2)")
        else:
            t_os, overshoot = found
            verdict = "fails"
            why = (f"overshoot proved by ball arithmetic: step response exceeds its final "
                   f"value by {100 * overshoot:.4g} % at t = {t_os:.6g}")
    return FilterCheck(T=T, hurwitz=hz.holds, hinf_norm=hinf, hinf_omega=hinf_omega,
                       hinf_holds=hinf_holds,
                       overshoot_holds={"holds": True, "fails": False, "undecided": None}[verdict],
                       overshoot=overshoot, overshoot_time=t_os, overshoot_reason=why,
                       real_negative_roots=real_neg, method=method)


def _rigorous_overshoot(T: Poly, samples: int = 400) -> Optional[tuple]:
    """Search t for step(t) > step(inf) of 1/T(s), each candidate proved with arb_mat.exp."""
    import scipy.signal

    tf = scipy.signal.lti([1.0], poly_floats(T))
    slowest = min(abs(z.real) for z in roots_float(T))
    t = np.linspace(0, 12.0 / slowest, samples)
    _, y = scipy.signal.step(tf, T=t)
    final = 1.0 / float(T[-1])
    k = int(np.argmax(y))
    if y[k] <= final * (1 + 1e-9):
        return None
    n = degree(T)
    lc = T[0]
    a = [c / lc for c in T[1:]]
    # companion realization of 1/T: x' = A x + b u, y = x_1 / lc, augmented with the input
    M = [[flint.arb(0)] * (n + 1) for _ in range(n + 1)]
    for i in range(n - 1):
        M[i][i + 1] = flint.arb(1)
    for j in range(n):
        M[n - 1][j] = -flint.arb(fmpq_of(a[n - 1 - j]))
    M[n - 1][n] = flint.arb(1)
    tk = flint.arb(fmpq_of(Fraction(float(t[k]))))
    E = (flint.arb_mat(M) * tk).exp()
    yk = E[0, n] / flint.arb(fmpq_of(lc))
    excess = yk - flint.arb(fmpq_of(1 / T[-1]))
    if excess > 0:
        return float(t[k]), float(excess) / final
    return None


# ----------------------------------------------------------------------------------------
# error dynamics, Section 4.2
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, repr=False)
class Realization(Brief):
    """State-space realization (A, b, c) of a strictly proper TF, eq. (32).

    Controllable canonical form of the *reduced* transfer function, exact
    (``A_exact`` ... as Fractions) and as float arrays; Gbar(s) = c^T (sI - A)^{-1} b.
    """

    A: np.ndarray
    b: np.ndarray
    c: np.ndarray
    A_exact: tuple = field(repr=False)
    b_exact: tuple = field(repr=False)
    c_exact: tuple = field(repr=False)

    _key_numbers = ("order",)

    @property
    def order(self) -> int:
        return int(self.A.shape[0])

    def _headline(self) -> str:
        return "controllable canonical form (A, b, c), eq. (32)"

    def to_control(self):
        """python-control ``StateSpace`` (A, b, cᵀ, 0) of the float entries."""
        import control

        return control.ss(self.A, self.b[:, None], self.c[None, :], [[0.0]])

    def to_dict(self) -> dict:
        return dataclass_to_dict(self, exclude=("A_exact", "b_exact", "c_exact"))


def companion_realization(tf: RationalTF) -> Realization:
    """Controllable canonical form of a strictly proper TF (exact), D = 0."""
    red = tf.reduced()
    if not red.num or degree(red.num) >= degree(red.den):
        raise InputError("a realization with D = 0 needs a strictly proper transfer function",
                         "G")
    n = degree(red.den)
    a = red.den[1:]  # monic
    num = (Fraction(0),) * (n - len(red.num)) + red.num  # length n, highest power s^{n-1}
    A = [[Fraction(0)] * n for _ in range(n)]
    for i in range(n - 1):
        A[i][i + 1] = Fraction(1)
    for j in range(n):
        A[n - 1][j] = -a[n - 1 - j]
    b = tuple(Fraction(0) for _ in range(n - 1)) + (Fraction(1),)
    c = tuple(reversed(num))  # state x = [w, w', ..., w^{(n-1)}], y = sum c_k w^{(k)}
    A = tuple(tuple(r) for r in A)
    f = np.vectorize(float)
    return Realization(A=f(np.array(A, dtype=object)).astype(float),
                       b=np.array([float(v) for v in b]), c=np.array([float(v) for v in c]),
                       A_exact=A, b_exact=b, c_exact=c)


@dataclass(frozen=True, kw_only=True, repr=False)
class ErrorDynamics(Verdict):
    """G(s), rho, Gbar(s), realization and checks of Section 4.2 (eqs. 24-32, 49).

    The verdict (``holds``, ``method`` "exact") is that every structural check of
    :meth:`checks` holds; ``witness`` names the failing checks.

    Attributes
    ----------
    G : RationalTF
        Eq. (27): D_L N_ad / (D_ad (s^r D_L + N_L)).
    rho : int
        Relative degree of G (eq. 28); ``rho_formula`` is deg(D_L) + r - deg(N_ad).
    degree_rule_holds : bool
        Eq. (29): deg(N_ad) + deg(T) = deg(D_L) + r - 1.
    Gbar : RationalTF
        Eq. (31): G T; ``p`` = 2 deg(D_L) + r as printed, ``order`` its actual order.
    realization : Realization or None
        (A_cl, b_cl, c_cl) of eq. (32) (None when Gbar is not strictly proper).
    closed_loop : HurwitzResult
        s^r D_L + N_L Hurwitz (the failing root when not).
    complete : bool
        All coefficients of s^r D_L + N_L non-zero (the paper's necessary condition).
    gad_dc : float
        G_ad(0); ``gad_dc_nonzero`` the check G_ad(0) != 0 (exact).
    G_inf : float
        inf_w |G_ad(j w)| (eq. 49), attained at ``G_inf_omega`` (inf if only in the limit).
    filter : FilterCheck
        The T^{-1} conditions.
    """

    r: int
    N_L: Poly
    D_L: Poly
    N_ad: Poly
    D_ad: Poly
    T: Poly
    closed_loop_poly: Poly
    closed_loop: HurwitzResult
    complete: bool
    deg_nad_le_deg_dl: bool
    deg_dad_eq_deg_dl: bool
    G: RationalTF
    rho: int
    rho_formula: int
    degree_rule_holds: bool
    Gbar: RationalTF
    p: int
    order: int
    gbar_relative_degree: int
    cancelled: Poly
    realization: Optional[Realization]
    gad_dc: float
    gad_dc_nonzero: bool
    G_inf: float
    G_inf_omega: float
    gad_hurwitz: HurwitzResult
    filter: FilterCheck
    notes: tuple

    _key_numbers = ("rho", "order", "gad_dc", "G_inf")

    @property
    def method(self) -> str:
        return "exact"

    @property
    def holds(self) -> bool:
        return all(self.checks().values())

    @property
    def failed_checks(self) -> tuple:
        return tuple(name for name, ok in self.checks().items() if not ok)

    @property
    def reason(self) -> str:
        if self.holds:
            return "all structural checks of Section 4.2 hold: " + ", ".join(self.checks())
        return "fails: " + ", ".join(self.failed_checks)

    @property
    def witness(self) -> Optional[dict]:
        if self.holds:
            return None
        out = {"failed": list(self.failed_checks)}
        if self.closed_loop.witness_root is not None:
            out["closed_loop_root"] = self.closed_loop.witness_root
        return out

    def _headline(self) -> str:
        return f"Gbar = {self.Gbar}" if self.holds else self.reason

    def checks(self) -> dict:
        """Name -> bool of every check (the verdict table)."""
        return {
            "closed_loop_hurwitz": self.closed_loop.holds,
            "closed_loop_complete": self.complete,
            "deg_N_ad_le_deg_D_L": self.deg_nad_le_deg_dl,
            "deg_D_ad_eq_deg_D_L": self.deg_dad_eq_deg_dl,
            "degree_rule_29": self.degree_rule_holds,
            "D_ad_hurwitz": self.gad_hurwitz.holds,
            "G_ad_0_nonzero": self.gad_dc_nonzero,
            "Tinv_hinf_le_1": self.filter.hinf_holds,
            "Tinv_no_overshoot": self.filter.overshoot_holds is True,
        }

    def to_control(self) -> dict:
        """python-control objects: ``"G"``, ``"Gbar"``, ``"L"`` (N_L/D_L), ``"G_ad"``
        (``TransferFunction``) and ``"realization"`` (``StateSpace`` of eq. (32), None when
        Gbar is not strictly proper)."""
        return {"G": self.G.to_control(), "Gbar": self.Gbar.to_control(),
                "L": RationalTF(self.N_L, self.D_L).to_control(),
                "G_ad": RationalTF(self.N_ad, self.D_ad).to_control(),
                "realization": None if self.realization is None else self.realization.to_control()}

    def summary(self) -> str:
        lines = [f"G(s)    = {self.G}   (rho = {self.rho})",
                 f"Gbar(s) = {self.Gbar}   (order {self.order}, p = {self.p}, "
                 f"relative degree {self.gbar_relative_degree})",
                 f"s^r D_L + N_L = {poly_str(self.closed_loop_poly)}: {self.closed_loop.reason}",
                 f"complete: {self.complete};  deg N_ad <= deg D_L: {self.deg_nad_le_deg_dl};  "
                 f"degree rule (29): {self.degree_rule_holds}",
                 f"G_ad(0) = {self.gad_dc:.6g};  G_inf = inf |G_ad(jw)| = {self.G_inf:.6g} "
                 f"at w = {self.G_inf_omega:.6g}",
                 f"||T^-1||_inf = {self.filter.hinf_norm:.6g} (<= 1: {self.filter.hinf_holds}); "
                 f"no overshoot: {self.filter.no_overshoot} ({self.filter.overshoot_reason})"]
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        d = dataclass_to_dict(self, exclude=("N_L", "D_L", "N_ad", "D_ad", "T",
                                             "closed_loop_poly", "cancelled"))
        for key in ("N_L", "D_L", "N_ad", "D_ad", "T", "closed_loop_poly", "cancelled"):
            d[key] = [float(c) for c in getattr(self, key)]
        d["checks"] = self.checks()
        return d | self.protocol_dict()


def error_dynamics(r: int, L, G_ad, T) -> ErrorDynamics:
    """Build the filtered error dynamics of Section 4.2 and check them.

    Parameters
    ----------
    r : int
        Relative degree of the plant (eq. 1), r >= 1.
    L : (N_L, D_L) pair of coefficient lists, or python-control TransferFunction / StateSpace
        Linear compensator u_L = (N_L / D_L) e, eq. (24); must be proper.  A StateSpace is
        converted exactly on its realization (:func:`statespace_tf`).
    G_ad : (N_ad, D_ad) pair, or TransferFunction / StateSpace
        Error filter e~ = (N_ad / D_ad) e, eq. (25); must be proper.
    T : coefficient list or TransferFunction with constant denominator
        The polynomial T(s) of eqs. (29)-(31).

    Returns
    -------
    ErrorDynamics
        G of eq. (27), rho (28), rule (29), Gbar = G T (31), realization (32), checks;
        :meth:`ErrorDynamics.to_control` gives them back as python-control objects.
    """
    r = relative_degree(r, "r")
    Ltf = as_rational(L, name="L")
    Gad = as_rational(G_ad, name="G_ad")
    if not Ltf.num:
        raise InputError("N_L = 0: no linear compensator", "N_L")
    if not Gad.num:
        raise InputError("N_ad = 0: the filtered error e~ would vanish", "N_ad")
    Tp = as_polynomial_tf(T, "T")
    N_L, D_L, N_ad, D_ad = Ltf.num, Ltf.den, Gad.num, Gad.den
    fN_L, fD_L = to_fmpq(N_L), to_fmpq(D_L)
    sr = flint.fmpq_poly([0] * r + [1])
    cl = from_fmpq(sr * fD_L + fN_L)
    cl_h = hurwitz_test(cl, "s^r D_L + N_L")
    complete = all(c != 0 for c in cl)
    G = RationalTF(from_fmpq(fD_L * to_fmpq(N_ad)), from_fmpq(to_fmpq(D_ad) * to_fmpq(cl)))
    Gbar = RationalTF(from_fmpq(to_fmpq(G.num) * to_fmpq(Tp)), G.den)
    red = Gbar.reduced()
    cancelled = RationalTF(Gbar.num, Gbar.den).common_factor()
    notes = []
    if degree(cancelled) > 0:
        notes.append(f"Gbar has the common factor {poly_str(cancelled)} (cancelled; hidden "
                     f"mode(s) {'stable' if hurwitz_test(cancelled).holds else 'UNSTABLE'})")
    realization = None
    if red.num and degree(red.num) < degree(red.den):
        realization = companion_realization(red)
    else:
        notes.append("Gbar is not strictly proper: no realization (32) with D = 0")
    if D_L[-1] == 0:
        notes.append("D_L(0) = 0 (integral action): G(0) = Gbar(0) = 0, so Re Gbar(j0) = 0 and "
                     "Gbar cannot be SPR for any N_ad, T")
    gad_dc = float(N_ad[-1] / D_ad[-1]) if D_ad[-1] != 0 else math.inf
    gad_h = hurwitz_test(D_ad, "D_ad")
    if gad_h.holds:
        ext = ratio_minimum(magnitude_squared(N_ad), magnitude_squared(D_ad))
        g_inf = math.sqrt(max(ext.value, 0.0))
        g_inf_w = math.sqrt(ext.x) if math.isfinite(ext.x) else math.inf
    else:
        g_inf, g_inf_w = math.nan, math.nan
        notes.append("D_ad is not Hurwitz: G_inf undefined")
    return ErrorDynamics(
        r=r, N_L=N_L, D_L=D_L, N_ad=N_ad, D_ad=D_ad, T=Tp, closed_loop_poly=cl,
        closed_loop=cl_h, complete=complete,
        deg_nad_le_deg_dl=degree(N_ad) <= degree(D_L),
        deg_dad_eq_deg_dl=degree(D_ad) == degree(D_L),
        G=G, rho=G.relative_degree, rho_formula=degree(D_L) + r - degree(N_ad),
        degree_rule_holds=degree(N_ad) + degree(Tp) == degree(D_L) + r - 1,
        Gbar=Gbar, p=2 * degree(D_L) + r, order=degree(red.den),
        gbar_relative_degree=Gbar.relative_degree, cancelled=cancelled,
        realization=realization, gad_dc=gad_dc, gad_dc_nonzero=N_ad[-1] != 0,
        G_inf=g_inf, G_inf_omega=g_inf_w, gad_hurwitz=gad_h, filter=check_filter(Tp),
        notes=tuple(notes))


def error_dynamics_from_spec(spec: DesignSpec) -> ErrorDynamics:
    """:func:`error_dynamics` on a :class:`~nmpnn_design.model.spec.DesignSpec`.

    Parameters
    ----------
    spec : DesignSpec
        Its ``plant.r`` and its ``[error_dynamics]`` section (L = N_L/D_L, G_ad = N_ad/D_ad, T).
    """
    lin = spec.linear
    return error_dynamics(spec.plant.r, (lin.N_L, lin.D_L), (lin.N_ad, lin.D_ad), lin.T)
