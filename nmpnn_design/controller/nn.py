"""Section 4.3 and Theorem 2: the neural part of the paper's controller.

* :class:`DelayLine` — the tapped delay line ζ = [1, ȳ, ū] of eq. (35) and
  its two feedthrough modes;
* :class:`MLP` — u_ad = wᵀσ(Vᵀζ), eq. (37), with the Lemma 1 signals
  ψ = σ − σ′Vᵀζ and Ψ = ζ wᵀσ′;
* :class:`ChannelFilter` — the low-pass filter T⁻¹(s) applied channel-wise,
  giving ψ_f = T⁻¹ψ, Ψ_f = T⁻¹Ψ and T⁻¹g as *states* (eq. 44, 47);
* :func:`adaptation_laws` — eq. (47) with ψ_f in the law for w (erratum 3), or a robust modification of it
  beyond the paper (:class:`RobustAdaptation`: σ-modification, e-modification, projection, dead zone);
* :func:`robust_gain`, :func:`robust_term` — g of Lemma 2 and
  u_R = −gφ·sgn(ẽ) of eq. (40), with the tanh(ẽ/ε) smoothing of Section 6;
* :func:`initial_weights` — seeded random or explicit (validated) weights;
* :func:`solve_feedthrough` — the algebraic loop of the ``implicit`` mode
  (the fixed point (20)) with its contraction factor.

Every symbolic helper works on CasADi ``SX`` (and ``MX``) and on numbers.

Tapped delay line (docs/architecture.md, Semantics)
-----------------------------
ζ = [1, y(t), y(t−Td), …, y(t−(n1−1)Td), u(t), u(t−Td), …, u(t−(n1−r−1)Td)]
has ``1 + n1 + (n1 − r)`` entries (7 for the paper: n1 = 4, r = 2).  The
delayed entries come from a line sampled at t_k = k·Td and held on
[t_k, t_{k+1}): the tap vector is ::

    taps = [y(t_{k-1}), ..., y(t_{k-n1+1}),  u(t_k^-), u(t_{k-1}^-), ..., u(t_{k-(n1-r-1)}^-)]

(``n1 − 1`` y taps, ``n1 − r`` u taps; samples of u are left limits).  At
every t_{k+1} the line shifts: y taps ← [y(t_k), y taps[:-1]], u taps ←
[u(t_{k+1}^-), u taps[:-1]] (:meth:`DelayLine.shift`).  Before t = 0 the
history is y(0) and u = 0 (:meth:`DelayLine.initial_taps`).

The entry u(t) of ζ makes an algebraic loop (u depends on u_ad, which
depends on u(t)), eq. (20).  Two modes:

``delayed`` (default)
    u(t) inside ζ is replaced by u(t_k^-), the last applied value (the first
    u tap).  The controller is then an explicit map, code-generatable, and
    runs unchanged on an embedded target sampling at Td; the price is a
    delay of at most Td on one input of the network.  This is the default
    because it is what any implementation at period Td does anyway and
    because it needs no contraction hypothesis for the loop to be
    well posed.
``implicit`` (paper-faithful)
    u(t) is the current input: the controller Function takes it as the
    input ``u_now`` and the closed loop imposes u_now = u, solved at every
    evaluation (an IDAS algebraic variable in the simulator, or
    :func:`solve_feedthrough`).  The fixed-point iteration u ← h(u) is a
    contraction iff |∂h/∂u_now| < 1; the controller reports this factor as the
    signal ``loop_gain`` and :func:`solve_feedthrough` flags its loss.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import casadi as ca
import numpy as np

from ..core.errors import InputError
from ..core.jsonable import dataclass_to_dict
from ..core.validate import integer as _integer
from ..core.validate import nonnegative_number, positive_number  # noqa: F401  (used by the controller too)
from ..core.verdict import Verdict
from ..model.spec import ACTIVATIONS, FEEDTHROUGH_MODES, ROBUST_LAWS, NNSpec

__all__ = ["DelayLine", "MLP", "initial_weights", "robust_gain", "switching", "robust_term",
           "ChannelFilter", "adaptation_laws", "FeedthroughResult", "solve_feedthrough", "ROBUST_LAWS",
           "RobustAdaptation"]


# ----------------------------------------------------------------------------------------
# tapped delay line, eq. (35)
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DelayLine:
    """The tapped delay line ζ of eq. (35) (layout in the module docstring).

    Parameters
    ----------
    n1 : int
        Number of output samples in ζ; n1 ≥ r + 1 so that ζ holds at least
        one input sample (eq. 35 has n1 − r of them).
    r : int
        Relative degree of the plant.
    Td : float
        Sampling period of the line, > 0.
    mode : {"delayed", "implicit"}
        What the u(t) entry of ζ is (module docstring).
    """

    n1: int
    r: int
    Td: float
    mode: str = "delayed"

    def __post_init__(self):
        r = _integer(self.r, "r", 1)
        n1 = _integer(self.n1, "nn.n1", 1)
        if n1 < r + 1:
            raise InputError(f"n1 = {n1} must be at least r + 1 = {r + 1} so that the delay line "
                             "holds at least one input sample (eq. 35)", "nn.n1")
        object.__setattr__(self, "r", r)
        object.__setattr__(self, "n1", n1)
        object.__setattr__(self, "Td", positive_number(self.Td, "nn.Td"))
        if self.mode not in FEEDTHROUGH_MODES:
            raise InputError(f"must be one of {FEEDTHROUGH_MODES}, got {self.mode!r}", "mode")

    @property
    def n_y_taps(self) -> int:
        """n1 − 1 delayed output samples."""
        return self.n1 - 1

    @property
    def n_u_taps(self) -> int:
        """n1 − r input samples u(t_k^-), …, u(t_{k-(n1-r-1)}^-)."""
        return self.n1 - self.r

    @property
    def n_taps(self) -> int:
        return self.n_y_taps + self.n_u_taps

    @property
    def n_zeta(self) -> int:
        """Length of ζ: 1 + n1 + (n1 − r)."""
        return 1 + self.n1 + self.n_u_taps

    @property
    def u_slot(self) -> int:
        """Index of the u(t) entry inside ζ."""
        return 1 + self.n1

    @property
    def zeta_names(self) -> tuple:
        ys = ["y(t)"] + [f"y(t-{j}Td)" for j in range(1, self.n1)]
        us = ["u(t)"] + [f"u(t-{j}Td)" for j in range(1, self.n_u_taps)]
        return tuple(["1"] + ys + us)

    @property
    def tap_names(self) -> tuple:
        ys = [f"y(t_k-{j})" for j in range(1, self.n1)]
        us = ["u(t_k^-)"] + [f"u(t_k-{j}^-)" for j in range(1, self.n_u_taps)]
        return tuple(ys + us)

    def zeta(self, y, taps, u_now):
        """ζ of eq. (35) from the live output, the taps and u_now.

        ``u_now`` fills the u(t) entry in ``implicit`` mode; in ``delayed``
        mode it is ignored and the first u tap u(t_k^-) is used.
        """
        ny = self.n_y_taps
        u0 = u_now if self.mode == "implicit" else taps[ny]
        return self.zeta_with_u(y, taps, u0)

    def zeta_with_u(self, y, taps, u0):
        """ζ with the u(t) entry set to ``u0`` explicitly (any mode)."""
        ny = self.n_y_taps
        parts = [1.0, y, taps[:ny], u0]
        if self.n_u_taps > 1:
            parts.append(taps[ny + 1:])
        return ca.vertcat(*parts)

    def shift(self, taps, y_k, u_next):
        """The taps for [t_{k+1}, t_{k+2}) from those of [t_k, t_{k+1}).

        y taps ← [y(t_k), y taps[:-1]] and u taps ← [u(t_{k+1}^-), u taps[:-1]].
        Works on numbers (returns an ndarray) and on CasADi symbols.
        """
        ny = self.n_y_taps
        symbolic = isinstance(taps, (ca.SX, ca.MX))
        taps_c = taps if symbolic else ca.DM(np.asarray(taps, dtype=float).ravel())
        new = ca.vertcat(y_k, taps_c[:ny - 1], u_next, taps_c[ny:ny + self.n_u_taps - 1])
        return new if symbolic else np.array(new, dtype=float).ravel()

    def initial_taps(self, y0: float, u_history: float = 0.0) -> np.ndarray:
        """Taps at t = 0 with the history y(t < 0) = y(0) and u(t < 0) = ``u_history``."""
        return np.concatenate([np.full(self.n_y_taps, float(y0)),
                               np.full(self.n_u_taps, float(u_history))])

    def to_dict(self) -> dict:
        d = dataclass_to_dict(self)
        d.update(n_zeta=self.n_zeta, zeta_names=list(self.zeta_names),
                 tap_names=list(self.tap_names))
        return d


# ----------------------------------------------------------------------------------------
# the MLP, eq. (37), and Lemma 1
# ----------------------------------------------------------------------------------------
_ACTIVATIONS = {
    "tanh": (ca.tanh, lambda a: 1.0 - ca.tanh(a) ** 2),
}
assert set(_ACTIVATIONS) == set(ACTIVATIONS)


@dataclass(frozen=True)
class MLP:
    """One-hidden-layer perceptron u_ad = wᵀσ(Vᵀζ), eq. (37).

    Parameters
    ----------
    n_zeta : int
        Length of the input ζ (including the constant 1).
    m : int
        Number of hidden neurons.
    activation : str
        ``"tanh"`` (the paper's choice).

    Notes
    -----
    Shapes: w is (m,), V is (n_zeta, m) so that Vᵀζ ∈ R^m.  σ′ is the
    diagonal matrix of derivatives of σ at Vᵀζ (the paper's σ̇).
    """

    n_zeta: int
    m: int
    activation: str = "tanh"

    def __post_init__(self):
        object.__setattr__(self, "n_zeta", _integer(self.n_zeta, "n_zeta", 1))
        object.__setattr__(self, "m", _integer(self.m, "nn.hidden", 1))
        if self.activation not in _ACTIVATIONS:
            raise InputError(f"must be one of {tuple(_ACTIVATIONS)}, got {self.activation!r}",
                             "nn.activation")

    def _pre(self, V, zeta):
        return ca.mtimes(ca.transpose(V), zeta)

    def sigma(self, a):
        return _ACTIVATIONS[self.activation][0](a)

    def sigma_prime(self, a):
        """Diagonal of σ′ at ``a`` (vector)."""
        return _ACTIVATIONS[self.activation][1](a)

    def output(self, w, V, zeta):
        """u_ad = wᵀσ(Vᵀζ), eq. (37)."""
        return ca.dot(w, self.sigma(self._pre(V, zeta)))

    def psi(self, w, V, zeta):
        """ψ = σ − σ′Vᵀζ (Lemma 1, vector of length m); w only fixes the shapes."""
        a = self._pre(V, zeta)
        return self.sigma(a) - self.sigma_prime(a) * a

    def Psi(self, w, V, zeta):
        """Ψ = ζ wᵀσ′ (Lemma 1, n_zeta × m) = ∂u_ad/∂V."""
        a = self._pre(V, zeta)
        return ca.mtimes(zeta, ca.transpose(w * self.sigma_prime(a)))

    def function(self) -> ca.Function:
        """``casadi.Function("mlp", [w, V, zeta], [u_ad, psi, Psi])``."""
        w = ca.SX.sym("w", self.m)
        V = ca.SX.sym("V", self.n_zeta, self.m)
        zeta = ca.SX.sym("zeta", self.n_zeta)
        return ca.Function("mlp", [w, V, zeta],
                           [self.output(w, V, zeta), self.psi(w, V, zeta), self.Psi(w, V, zeta)],
                           ["w", "V", "zeta"], ["u_ad", "psi", "Psi"])


def initial_weights(n_zeta: int, m: int, *, scale: float, seed: int,
                    weights: Optional[dict] = None) -> tuple:
    """Initial (w, V): explicit and validated, or seeded uniform random.

    Parameters
    ----------
    n_zeta, m : int
        Shapes: w is (m,), V is (n_zeta, m).
    scale : float
        Random weights are drawn uniformly from [−scale, scale] (the paper:
        "initialised randomly with small numbers"), ≥ 0.
    seed : int
        Seed of ``numpy.random.default_rng``.
    weights : dict, optional
        ``{"w": array (m,), "V": array (n_zeta, m)}``; replaces the random draw.

    Returns
    -------
    (w, V) : tuple of ndarray
    """
    if weights is None:
        scale = nonnegative_number(scale, "nn.init_scale")
        rng = np.random.default_rng(_integer(seed, "nn.seed", 0))
        w = rng.uniform(-scale, scale, size=m)
        V = rng.uniform(-scale, scale, size=(n_zeta, m))
        return w, V
    if not isinstance(weights, dict):
        raise InputError(f"must be a dict with keys 'w' and 'V', got {type(weights).__name__}",
                         "weights")
    unknown = set(weights) - {"w", "V"}
    missing = {"w", "V"} - set(weights)
    if unknown or missing:
        raise InputError(f"must have exactly the keys 'w' and 'V' (missing {sorted(missing)}, "
                         f"unknown {sorted(unknown)})", "weights")
    out = []
    for key, shape in (("w", (m,)), ("V", (n_zeta, m))):
        try:
            arr = np.array(weights[key], dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"must be numeric with shape {shape}", f"weights.{key}") from None
        if key == "w" and arr.ndim == 2 and 1 in arr.shape:
            arr = arr.ravel()
        if arr.shape != shape:
            raise InputError(f"must have shape {shape} (m = {m} hidden neurons, "
                             f"{n_zeta} entries in zeta), got {arr.shape}", f"weights.{key}")
        if not np.all(np.isfinite(arr)):
            raise InputError("must be finite", f"weights.{key}")
        out.append(arr)
    return tuple(out)


# ----------------------------------------------------------------------------------------
# robust term, eq. (40) and Lemma 2
# ----------------------------------------------------------------------------------------
def robust_gain(w, V, zeta, phi):
    """g = (2 + ‖V‖_F + ‖w‖)(1 + ‖ζ‖) + |φ| (Lemma 2)."""
    return (2 + ca.norm_fro(V) + ca.norm_2(w)) * (1 + ca.norm_2(zeta)) + ca.fabs(phi)


def switching(e_tilde, epsilon: float):
    """sgn(ẽ) for ``epsilon == 0``, else the smoothing tanh(ẽ/ε) (Section 6)."""
    epsilon = nonnegative_number(epsilon, "nn.epsilon")
    return ca.sign(e_tilde) if epsilon == 0 else ca.tanh(e_tilde / epsilon)


def robust_term(g, phi, e_tilde, epsilon: float):
    """u_R = −g φ sgn(ẽ), eq. (40) (sgn smoothed by :func:`switching`)."""
    return -g * phi * switching(e_tilde, epsilon)


# ----------------------------------------------------------------------------------------
# T^{-1}(s) filters and the adaptation laws (47)
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ChannelFilter:
    """A SISO filter ẋ = A x + B s, y = C x + D s applied to k channels at once.

    The states of channel j are ``X[j*n:(j+1)*n]`` (n = order): the stacked
    state is vec of the n×k matrix [x_1 … x_k] (column-major, CasADi's
    ``reshape`` convention).  Used with T⁻¹(s) for ψ_f, Ψ_f and T⁻¹g.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: float

    @property
    def order(self) -> int:
        return int(np.asarray(self.A).shape[0])

    def _mats(self):
        n = self.order
        return (ca.DM(np.asarray(self.A, float).reshape(n, n)),
                ca.DM(np.asarray(self.B, float).reshape(n, 1)),
                ca.DM(np.asarray(self.C, float).reshape(1, n)))

    def derivative(self, X, s):
        """Ẋ for the channel inputs ``s`` (length k)."""
        n = self.order
        if n == 0:
            return ca.SX(0, 1) if isinstance(s, ca.SX) else ca.MX(0, 1)
        k = s.numel()
        A, B, _ = self._mats()
        Xm = ca.reshape(X, n, k)
        return ca.vec(ca.mtimes(A, Xm) + ca.mtimes(B, ca.reshape(s, 1, k)))

    def output(self, X, s):
        """Filtered channels (length k, shape of ``s`` flattened)."""
        n = self.order
        k = s.numel()
        s_row = ca.reshape(s, 1, k)
        if n == 0:
            return ca.vec(self.D * s_row)
        _, _, C = self._mats()
        return ca.vec(ca.mtimes(C, ca.reshape(X, n, k)) + self.D * s_row)

    @property
    def dc_gain(self) -> float:
        """C(−A)⁻¹B + D (requires A invertible)."""
        n = self.order
        if n == 0:
            return float(self.D)
        A = np.asarray(self.A, float)
        return float(np.asarray(self.C, float) @ np.linalg.solve(-A, np.asarray(self.B, float))
                     + self.D)

    def steady_state(self, s) -> np.ndarray:
        """The stacked state with Ẋ = 0 for constant channel inputs ``s``."""
        s = np.asarray(s, dtype=float).ravel(order="F")
        n = self.order
        if n == 0:
            return np.zeros(0)
        x1 = np.linalg.solve(-np.asarray(self.A, float), np.asarray(self.B, float).reshape(n))
        return np.kron(s, x1)


#: Where the smooth projection starts to act: a fraction of the bound (the boundary layer is [0.9 M, M]).
PROJECTION_LAYER = 0.9


@dataclass(frozen=True)
class RobustAdaptation:
    """A robust modification of the adaptive law (47) — beyond the paper: no theorem of the paper covers it.

    With θ ∈ {w, V, φ}, θ0 its initial value, γ its gain and ẽ_d = ẽ − clip(ẽ, −δ, δ) (``dead_zone`` δ ≥ 0: no
    adaptation while |ẽ| ≤ δ), the law (47) with ẽ_d is modified by (Ioannou & Sun, *Robust Adaptive Control*,
    1996, ch. 8; Narendra & Annaswamy, IEEE TAC 32, 1987):

    * ``"sigma"`` (σ-modification, a leakage towards θ0): θ̇ = (47) − γσ(θ − θ0);
    * ``"e-mod"`` (e-modification, a leakage that vanishes with the error): θ̇ = (47) − γν|ẽ_d|(θ − θ0);
    * ``"projection"`` (smooth projection onto ‖θ‖ ≤ M): the outward part of (47) along θ is removed
      progressively on the boundary layer ‖θ‖ ∈ [0.9 M, M] (θ̇ = y − c(θ)·max(θᵀy, 0)·θ/‖θ‖²,
      c = 0 inside 0.9 M, 1 on ‖θ‖ = M); φ̇ ≥ 0, so φ's only bound is from above;
    * ``"none"``: (47) itself (a dead zone may still be given).

    Any of them removes the drift of (47) under a persistent small error (the leakage and the projection
    bound the parameters, the dead zone stops adapting on what it cannot distinguish from noise), at the cost
    of a steady-state error: with leakage ẽ = 0 is no longer an equilibrium of the weights unless u_ad(θ0)
    already meets the plant, so the loop settles with a small e ≠ 0.
    """

    #: The spec's ``[nn]`` section: its ``robust`` law and constants ``sigma``, ``nu``, ``bound_w``, ``bound_V``,
    #: ``bound_phi``, ``dead_zone`` (:class:`~nmpnn_design.model.spec.NNSpec`, which checks them).
    nn: NNSpec = field(default_factory=NNSpec)

    @property
    def law(self) -> str:
        return self.nn.robust

    @property
    def is_paper(self) -> bool:
        """True for the paper's law (47) exactly (no modification, no dead zone)."""
        return self.law == "none" and self.nn.dead_zone == 0.0

    def error(self, e_tilde):
        """ẽ_d = ẽ − clip(ẽ, −δ, δ), the error the laws adapt on (ẽ itself when δ = 0)."""
        if self.nn.dead_zone == 0.0:
            return e_tilde
        return e_tilde - ca.fmin(ca.fmax(e_tilde, -self.nn.dead_zone), self.nn.dead_zone)

    def modify(self, rate, theta, theta0, gamma: float, e_d, bound: float):
        """θ̇ of one parameter (``rate`` = its (47) term with ẽ_d, ``theta`` its current value as an SX column,
        ``theta0`` the initial value, ``bound`` its projection radius)."""
        if self.law == "sigma":
            return rate - gamma * self.nn.sigma * (theta - theta0)
        if self.law == "e-mod":
            return rate - gamma * self.nn.nu * ca.fabs(e_d) * (theta - theta0)
        if self.law == "projection":
            return _projected(theta, rate, bound)
        return rate


def _projected(theta, rate, bound: float):
    """The smooth projection of ``rate`` at ``theta`` onto ‖θ‖ ≤ bound (:class:`RobustAdaptation`)."""
    inner = PROJECTION_LAYER * bound
    square = ca.dot(theta, theta)
    c = ca.fmin(ca.fmax((square - inner ** 2) / (bound ** 2 - inner ** 2), 0), 1)
    return rate - c * ca.fmax(ca.dot(theta, rate), 0) * theta / ca.fmax(square, inner ** 2)


def adaptation_laws(e_tilde, psi_f, Psi_f, tinv_g, *, gamma_w: float, gamma_v: float,
                    gamma_phi: float, a_ad=1.0, a_R=1.0, robust: Optional[RobustAdaptation] = None,
                    state: Optional[tuple] = None, anchor: Optional[tuple] = None) -> tuple:
    """Eq. (47): ẇ = γ_w ẽ ψ_f, V̇ = γ_v ẽ Ψ_f, φ̇ = γ_φ |ẽ| T⁻¹g, or a robust modification of it.

    The paper prints Ψ_f in the law for w; ẇ must have the shape of w (m),
    which is that of ψ_f, not of Ψ_f (n_zeta × m), and the Lyapunov
    argument of Theorem 2 cancels w̃ᵀψ_f ẽ (erratum 3).  ``a_ad`` and ``a_R``
    switch the laws on (1) or freeze them (0), as in the three laws of Fig. 2.

    Parameters
    ----------
    robust : RobustAdaptation, optional
        A modification beyond the paper (default: none, (47) exactly).
    state, anchor : tuple, optional
        (w, vec V, φ) now and initially (θ and θ0 of the modification; needed unless ``robust`` is the paper's).

    Returns
    -------
    (w_dot, V_dot, phi_dot)
        Same shapes as ψ_f, Ψ_f and a scalar.
    """
    gamma_w = positive_number(gamma_w, "nn.gamma_w")
    gamma_v = positive_number(gamma_v, "nn.gamma_v")
    gamma_phi = positive_number(gamma_phi, "nn.gamma_phi")
    robust = RobustAdaptation() if robust is None else robust
    e_d = robust.error(e_tilde)
    rates = (gamma_w * e_d * psi_f, gamma_v * e_d * Psi_f, gamma_phi * ca.fabs(e_d) * tinv_g)
    if robust.law != "none":
        if state is None or anchor is None:
            raise InputError("a robust adaptive law needs the parameters' current and initial values", "state")
        rates = tuple(robust.modify(rate, theta, theta0, gamma, e_d, bound) for rate, theta, theta0, gamma, bound in
                      zip(rates, state, anchor, (gamma_w, gamma_v, gamma_phi),
                          (robust.nn.bound_w, robust.nn.bound_V, robust.nn.bound_phi)))
    return a_ad * rates[0], a_ad * rates[1], a_R * rates[2]


# ----------------------------------------------------------------------------------------
# implicit feedthrough: the fixed point (20)
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True, repr=False)
class FeedthroughResult(Verdict):
    """Solution of the algebraic loop u = h(u) of the ``implicit`` mode, eq. (20).

    Attributes
    ----------
    holds : bool
        The loop was solved to ``tolerance`` *and* is a contraction there
        (|h′(u)| < 1, Assumption 3 for the controller's own loop); ``method``
        "numeric" (Newton in floating point); ``witness`` ``{"u", "loop_gain",
        "residual"}`` when it fails.
    converged : bool
        Newton's method reached |u − h(u)| ≤ tolerance.
    u : float
        The solution (the last iterate when not converged).
    residual : float
        |u − h(u)|.
    loop_gain : float
        |∂h/∂u_now| at ``u``: the contraction factor of the fixed-point
        iteration u ← h(u); ≥ 1 means contraction is lost (the fixed point
        may be non-unique and the plain iteration diverges).
    iterations : int
    tolerance : float
    reason : str
    """

    holds: bool
    converged: bool
    u: float
    residual: float
    loop_gain: float
    iterations: int
    tolerance: float
    reason: str

    _key_numbers = ("u", "loop_gain", "residual", "iterations")

    @property
    def method(self) -> str:
        return "numeric"

    @property
    def witness(self) -> Optional[dict]:
        if self.holds:
            return None
        return {"u": self.u, "loop_gain": self.loop_gain, "residual": self.residual}

    @property
    def is_contraction(self) -> bool:
        return bool(self.loop_gain < 1.0)


def solve_feedthrough(h: ca.Function, u_guess: float = 0.0, *, tolerance: float = 1e-12,
                      max_iter: int = 50) -> FeedthroughResult:
    """Solve u = h(u) by Newton's method and report the contraction factor.

    Parameters
    ----------
    h : casadi.Function
        Scalar → scalar: u_now ↦ u (the controller with every other input bound).
    u_guess : float
        Start (the last applied input is a good one).
    tolerance : float
        On |u − h(u)|.
    max_iter : int

    Returns
    -------
    FeedthroughResult
        Never raises on non-convergence: the failure is the result.
    """
    if not isinstance(h, ca.Function) or h.n_in() != 1 or h.n_out() < 1 or h.numel_in(0) != 1:
        raise InputError("must be a casadi.Function of one scalar input", "h")
    tolerance = positive_number(tolerance, "tolerance")
    x = ca.MX.sym("u_now")   # MX works for SX and MX Functions (also with a rootfinder inside)
    hx = h(x)
    residual = x - (hx[0] if isinstance(hx, (list, tuple)) else hx)
    if ca.jacobian(residual, x).nnz() == 0:
        return FeedthroughResult(holds=False, converged=False, u=float(u_guess), residual=math.nan,
                                 loop_gain=1.0, iterations=0, tolerance=tolerance,
                                 reason="u − h(u) does not depend on u (h(u) = u + const): no "
                                        "isolated fixed point, |∂h/∂u_now| = 1")
    rf = ca.rootfinder("feedthrough", "newton", {"x": x, "g": residual},
                       {"error_on_fail": False, "abstol": tolerance, "max_iter": int(max_iter)})
    u = float(rf(x0=float(u_guess))["x"])
    stats = rf.stats()
    dh = ca.Function("dh", [x], [residual, 1 - ca.jacobian(residual, x)])
    res, gain = (float(v) for v in dh(u))
    res, gain = abs(res), abs(gain)
    converged = bool(math.isfinite(res) and res <= tolerance)
    contraction = bool(math.isfinite(gain) and gain < 1.0)
    iterations = int(stats.get("iter_count", stats.get("n_iter", -1)))
    if not converged:
        reason = (f"Newton did not solve u = h(u): |u − h(u)| = {res:.3g} > {tolerance:.1g} after "
                  f"{iterations} iterations (status {stats.get('return_status', '?')})")
    elif not contraction:
        reason = (f"loss of contraction: |∂h/∂u_now| = {gain:.6g} ≥ 1 at u = {u:.6g} — the fixed "
                  "point (20) need not be unique and the iteration u ← h(u) diverges")
    else:
        reason = f"solved to {res:.3g}; contraction factor |∂h/∂u_now| = {gain:.6g} < 1"
    return FeedthroughResult(holds=converged and contraction, converged=converged, u=u, residual=res,
                             loop_gain=gain, iterations=iterations, tolerance=tolerance,
                             reason=reason)
