"""The paper's controller (Sections 4 and 5) assembled into one CasADi Function.

:func:`build_controller` turns a :class:`~nmpnn_design.model.spec.DesignSpec` into a
:class:`Controller` whose ``function`` is ::

    controller(xc, y, eta, taps, u_now, law) -> (xc_dot, u, signals)

(the contract of ``docs/controller-interface.md``), built from

* e = y_d(η) − y, with y_d(η) of eq. (5)/(9) (``reference``);
* u_L = (N_L/D_L) e, eq. (24), and ẽ = G_ad e, eq. (25), realised as states
  (controllable canonical form of the strictly proper part plus the direct
  feedthrough, :func:`realize`);
* ζ, u_ad, ψ, Ψ, the T⁻¹ filters, the adaptation laws (47) and
  u_R = −gφ·sgn(ẽ) from :mod:`nmpnn_design.controller.nn`;
* the pseudo control v = y_d^{(r)} + u_L + a_ad·u_ad − a_R·u_R, eq. (18);
* u = b̂⁻¹(y, v), eq. (15): the spec's closed form when given, otherwise a
  CasADi ``rootfinder`` (Newton) started at the last applied input, whose
  failure shows in the signal ``bhat_residual`` = b̂(y, u) − v.

State layout (``Controller.state_layout``; n_L = order of N_L/D_L, n_ad =
order of G_ad, n_T = deg T, n_ζ = 1 + n1 + (n1 − r), m hidden neurons)::

    u_L     n_L            states of the compensator N_L/D_L
    G_ad    n_ad           states of the error filter N_ad/D_ad
    w       m              output weights
    V       n_ζ·m          input weights, vec(V) column-major (V[i, j] at i + n_ζ·j)
    phi     1              adaptive gain φ of u_R
    psi_f   n_T·m          T⁻¹ψ, channel j (ψ_j) at j·n_T … (j+1)·n_T − 1
    Psi_f   n_T·n_ζ·m      T⁻¹Ψ, channel i + n_ζ·j (Ψ[i, j]) likewise
    Tinv_g  n_T            T⁻¹g

For the paper (n_L = n_ad = 2, n_T = 1, n_ζ = 7, m = 20) that is
2 + 2 + 20 + 140 + 1 + 20 + 140 + 1 = 326 states.

Signals (``Controller.signal_names``)::

    e, e_tilde, y_d, yd_r, v, u_L, u_ad, u_R, g, norm_w, norm_V, phi, loop_gain, bhat_residual

``yd_r`` is the y_d^{(r)} used in v; ``g`` the gain of Lemma 2; ``loop_gain``
= |∂u/∂u(t)| with u(t) the current-input entry of ζ: in ``implicit`` mode the
contraction factor of the algebraic loop (20) (≥ 1: contraction lost), in
``delayed`` mode the sensitivity of u(t_k) to the newest sample u(t_k^-) (the
older u taps act on u(t_k) too, so the tap recursion can grow even below 1).
Note that g of Lemma 2 contains ‖ζ‖ and hence |u(t)|, so for large |u| the
robust term alone contributes ≈ φ(2 + ‖V‖_F + ‖w‖)·|tanh(ẽ/ε)| to this gain:
with the paper's g, contraction is lost once φ(2 + ‖V‖_F + ‖w‖) exceeds about 1,
and φ̇ = γ_φ|ẽ|T⁻¹g grows with |u| as well.

y_d^{(r)} (docs/architecture.md, Semantics) — ``spec.nn.yd_derivative``:

``none``
    y_d^{(r)} = 0 in eq. (18); the true y_d^{(r)} then acts, like Δ, as a
    disturbance in eq. (17) that u_ad must absorb.
``model``
    The r-th Lie derivative of y_d(η) along the *nominal* internal model
    η̇ = Fη + g·y, evaluated at the measured (y, η) with y frozen: only
    measured signals and the known linear part (F, g) are used; Δη (unknown
    by the premise of the paper) and the derivatives ẏ, …, y^{(r−1)}
    (unmeasured under output feedback) are left out.  Exact when Δη = 0 and
    y is constant; otherwise an approximation whose error again goes to u_ad.

Initial state (``Controller.xc0``): compensator and error-filter states 0,
the spec's (or the given) initial weights, φ = ``spec.nn.phi0``, and the
T⁻¹ filter states at the steady state of ψ, Ψ and g for the initial history
(y(t ≤ 0) = y(0) from ``spec.simulation.x0``, u = 0) — the "suitable
initialization of filter states" of Lemma 2, so that T⁻¹g starts at g.
:meth:`Controller.initial_state` recomputes it for another y(0).

``step_function`` is the embedded variant at period Td (always ``delayed``)::

    controller_step(xc, y, eta, taps, law) -> (xc_next, u, signals, taps_next)

u = u(t_k) from xc(t_k) and the samples at t_k, held on [t_k, t_{k+1});
xc_next by ``substeps`` fixed RK4 steps over Td with y, η, taps held;
taps_next the shifted line for t_{k+1}.  Without a closed-form b̂⁻¹ it uses
``newton_iterations`` unrolled Newton steps (CasADi's Newton rootfinder
cannot be code-generated) and reports ``bhat_residual`` likewise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import casadi as ca
import numpy as np

from ..core.errors import InputError, NmpnnError
from ..core.sets import Box
from ..core.validate import positive_integer as _positive_int
from ..core.verdict import Brief, Verdict
from ..error_dynamics.linear import companion_realization
from ..error_dynamics.polynomials import as_poly, degree
from ..error_dynamics.transfer import RationalTF, as_rational
from ..model.spec import FEEDTHROUGH_MODES, LAWS, YD_DERIVATIVE_MODES, DesignSpec
from .nn import (
    MLP,
    PROJECTION_LAYER,
    ChannelFilter,
    DelayLine,
    FeedthroughResult,
    RobustAdaptation,
    adaptation_laws,
    initial_weights,
    nonnegative_number,
    positive_number,
    robust_gain,
    robust_term,
    solve_feedthrough,
)

__all__ = ["LAW_VECTORS", "SIGNAL_NAMES", "INPUT_NAMES", "OUTPUT_NAMES", "STEP_INPUT_NAMES",
           "STEP_OUTPUT_NAMES", "law_vector", "realize", "BhatCheck", "check_bhat", "Controller",
           "yd_derivative_expression", "build_controller", "rk4"]

#: [a_ad, a_R] of the three laws of Fig. 2.
LAW_VECTORS = {"L": (0.0, 0.0), "L+ad": (1.0, 0.0), "L+ad-R": (1.0, 1.0)}
assert tuple(LAW_VECTORS) == LAWS

SIGNAL_NAMES = ("e", "e_tilde", "y_d", "yd_r", "v", "u_L", "u_ad", "u_R", "g", "norm_w",
                "norm_V", "phi", "loop_gain", "bhat_residual")
INPUT_NAMES = ("xc", "y", "eta", "taps", "u_now", "law")
OUTPUT_NAMES = ("xc_dot", "u", "signals")
STEP_INPUT_NAMES = ("xc", "y", "eta", "taps", "law")
STEP_OUTPUT_NAMES = ("xc_next", "u", "signals", "taps_next")


def law_vector(name: str) -> np.ndarray:
    """``[a_ad, a_R]`` of a law of Fig. 2: ``"L"``, ``"L+ad"`` or ``"L+ad-R"``."""
    if name not in LAW_VECTORS:
        raise InputError(f"must be one of {LAWS}, got {name!r}", "law")
    return np.array(LAW_VECTORS[name], dtype=float)


# ----------------------------------------------------------------------------------------
# realisation of the linear parts
# ----------------------------------------------------------------------------------------
def realize(num, den, name: str) -> ChannelFilter:
    """State-space (A, B, C, D) of a proper SISO N/D.

    Common factors are cancelled exactly; the strictly proper remainder is
    realised by :func:`nmpnn_design.error_dynamics.linear.companion_realization`
    (controllable canonical form) and the direct term D = lead(N)/lead(D)
    when deg N = deg D.

    Raises
    ------
    InputError
        Improper (deg N > deg D), zero denominator, non-numbers.
    """
    red = as_rational(num, den, name=name).reduced()
    N, D = red.num, red.den  # D monic
    n = degree(D)
    if not N:
        return ChannelFilter(np.zeros((0, 0)), np.zeros(0), np.zeros(0), 0.0)
    d = N[0] if degree(N) == n else 0
    padded = (0,) * (n + 1 - len(N)) + tuple(N)
    remainder = as_poly([c - d * dc for c, dc in zip(padded, D)], f"{name}.num", allow_zero=True)
    if n == 0 or not remainder:
        return ChannelFilter(np.zeros((0, 0)), np.zeros(0), np.zeros(0), float(d))
    real = companion_realization(RationalTF(remainder, D))
    return ChannelFilter(real.A, real.b, real.c, float(d))


# ----------------------------------------------------------------------------------------
# checks of the model b-hat
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True, repr=False)
class BhatCheck(Verdict):
    """∂b̂/∂u ≠ 0 on the y/u box (needed for u = b̂⁻¹(y, v), eq. 15).

    ``method`` is ``"proved"`` (interval branch and bound,
    :func:`nmpnn_design.proofs.prover.prove`) or ``"sampled"`` (dense grid, when
    the proof is undecided: evidence, not a proof).
    """

    holds: bool
    method: str
    sign: int
    min_abs: Optional[float]
    witness: Optional[dict]
    witness_value: Optional[float]
    box: dict
    reason: str

    _key_numbers = ("sign", "min_abs", "witness_value")


def check_bhat(spec: DesignSpec, *, points_per_axis: int = 201, max_boxes: Optional[int] = None,
               prove: bool = True) -> BhatCheck:
    """Is ∂b̂/∂u of one strict sign on y ∈ Ω_z1, u ∈ U (the spec's box)?

    A dense ``points_per_axis``² grid (containing 0 on every axis whose range
    does) looks for a zero or a sign change first (a counterexample is final:
    ``"sampled"`` with the witness).  Without one,
    :func:`nmpnn_design.proofs.prover.prove` of sign·∂b̂/∂u > 0 decides rigorously
    (``"proved"``, or refuted with a confirmed witness); if the proof stays
    undecided after ``max_boxes`` box evaluations (default :data:`~nmpnn_design.proofs.prover.PROOF_BOXES`; a count,
    not seconds, so the outcome is the same on every machine) the grid's evidence stands (``"sampled"``).
    ``prove=False``: the grid only (``"sampled"``, no search).
    """
    from ..proofs import prover

    model = spec.model
    y, u = model.y, spec.plant.u
    dbdu = ca.jacobian(model.bhat_yu, u)
    box = Box.from_ranges({"y": spec.sets.z.range_of("z1"), "u": spec.sets.u.range_of("u")})
    fn = ca.Function("dbhat_du", [y, u], [dbdu], ["y", "u"], ["dbhat_du"])
    grid = box.grid(points_per_axis)
    values = np.array(fn.map(grid.shape[0])(grid[:, 0], grid[:, 1]), dtype=float).ravel()
    finite = np.isfinite(values)
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        return BhatCheck(holds=False, method="sampled", sign=0, min_abs=None,
                         witness=dict(y=grid[i, 0], u=grid[i, 1]), witness_value=float(values[i]),
                         box=box.to_dict(), reason="∂b̂/∂u is not finite at the witness")
    sign = int(np.sign(values[np.argmax(np.abs(values))]))
    if sign == 0:
        return BhatCheck(holds=False, method="sampled", sign=0, min_abs=0.0,
                         witness=dict(y=grid[0, 0], u=grid[0, 1]), witness_value=0.0,
                         box=box.to_dict(), reason="∂b̂/∂u = 0 on the whole grid")
    signed = sign * values
    worst = int(np.argmin(signed))
    witness = dict(y=float(grid[worst, 0]), u=float(grid[worst, 1]))
    if signed[worst] <= 0:
        return BhatCheck(holds=False, method="sampled", sign=sign, min_abs=float(abs(values[worst])),
                         witness=witness, witness_value=float(values[worst]), box=box.to_dict(),
                         reason=f"∂b̂/∂u = {values[worst]:.6g} at (y, u) = ({witness['y']:.6g}, "
                         f"{witness['u']:.6g}) while it is {'positive' if sign > 0 else 'negative'} "
                         "elsewhere on the box")
    if not prove:
        return BhatCheck(holds=True, method="sampled", sign=sign, min_abs=float(signed[worst]), witness=None,
                         witness_value=None, box=box.to_dict(), reason=f"|∂b̂/∂u| ≥ {signed[worst]:.6g} on a "
                         f"{points_per_axis}×{points_per_axis} grid (no proof asked): sampled, not proved")
    try:
        proof = prover.prove(ca.Function("signed_dbhat_du", [y, u], [sign * dbdu]), box, ">", 0.0,
                               max_boxes=prover.PROOF_BOXES if max_boxes is None else max_boxes)
    except (NmpnnError, NotImplementedError) as exc:   # an operation the interval code lacks
        return BhatCheck(holds=True, method="sampled", sign=sign, min_abs=float(signed[worst]),
                         witness=None, witness_value=None, box=box.to_dict(),
                         reason=f"no interval proof ({exc}); |∂b̂/∂u| ≥ {signed[worst]:.6g} on a "
                         f"{points_per_axis}×{points_per_axis} grid: sampled, not proved")
    if proof.holds is False:
        wv = float(proof.witness_value) * sign
        return BhatCheck(holds=False, method="proved", sign=sign, min_abs=abs(wv),
                         witness=proof.witness, witness_value=wv, box=box.to_dict(),
                         reason=f"∂b̂/∂u = {wv:.6g} at {proof.witness} (interval search): {proof.reason}")
    if proof.holds:
        return BhatCheck(holds=True, method="proved", sign=sign, min_abs=float(proof.min_margin),
                         witness=None, witness_value=None, box=box.to_dict(),
                         reason=f"sign·∂b̂/∂u > 0 proved on the box (rigorous lower bound "
                         f"{proof.min_margin:.6g}); sampled minimum |∂b̂/∂u| = {signed[worst]:.6g}")
    return BhatCheck(holds=True, method="sampled", sign=sign, min_abs=float(signed[worst]),
                     witness=None, witness_value=None, box=box.to_dict(),
                     reason=f"interval proof undecided ({proof.reason}); |∂b̂/∂u| ≥ {signed[worst]:.6g} "
                     f"on a {points_per_axis}×{points_per_axis} grid: sampled, not proved")


# ----------------------------------------------------------------------------------------
# the controller
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, kw_only=True, repr=False)
class Controller(Brief):
    """The assembled controller (module docstring: layout, signals, semantics).

    Attributes
    ----------
    function : casadi.Function
        ``controller(xc, y, eta, taps, u_now, law) -> (xc_dot, u, signals)``.
    step_function : casadi.Function
        ``controller_step(xc, y, eta, taps, law) -> (xc_next, u, signals, taps_next)``.
    feedthrough_function : casadi.Function
        ``feedthrough(xc, y, eta, taps, law, u_guess) -> (u, loop_gain, residual)``:
        the implicit loop u = h(u) solved by a Newton rootfinder.
    xc0 : ndarray (n_xc,)
    mode : str
        ``"delayed"`` or ``"implicit"`` (of ``function``).
    Td, n1, r, n_y_taps, n_u_taps : as in the contract.
    state_layout : dict
        name -> slice into xc.
    signal_names : tuple
    delay_line : DelayLine
    mlp : MLP
    filters : dict
        ``"u_L"``, ``"G_ad"``, ``"Tinv"`` -> :class:`~nmpnn_design.controller.nn.ChannelFilter`.
    yd_derivative : str
    inverse_method : str
        ``"closed_form"`` or ``"rootfinder"``.
    bhat_check : BhatCheck
    w0, V0, phi0 : ndarray, ndarray, float
        Initial weights and gain.
    substeps : int
        RK4 steps per Td in ``step_function``.
    implicit_function : casadi.Function
        ``function`` in ``implicit`` mode (itself when ``mode == "implicit"``).
    initial_state_function : casadi.Function
        ``(y0, taps0, u_hist) -> xc0``.
    """

    function: ca.Function
    step_function: ca.Function
    feedthrough_function: ca.Function
    xc0: np.ndarray
    mode: str
    Td: float
    n1: int
    r: int
    n_y_taps: int
    n_u_taps: int
    state_layout: dict
    signal_names: tuple
    delay_line: DelayLine
    mlp: MLP
    filters: dict
    yd_derivative: str
    inverse_method: str
    bhat_check: BhatCheck
    w0: np.ndarray
    V0: np.ndarray
    phi0: float
    substeps: int
    implicit_function: ca.Function = field(repr=False)
    initial_state_function: ca.Function = field(repr=False)

    _key_numbers = ("n_xc", "n_zeta", "Td", "n1", "r")

    def _headline(self) -> str:
        return (f"{self.mode} feedthrough, b̂⁻¹ by {self.inverse_method}, "
                f"y_d^(r) {self.yd_derivative}, m = {self.mlp.m}")

    @property
    def n_xc(self) -> int:
        return int(self.xc0.size)

    @property
    def n_taps(self) -> int:
        return self.n_y_taps + self.n_u_taps

    @property
    def n_zeta(self) -> int:
        return self.delay_line.n_zeta

    @staticmethod
    def law_vector(name: str) -> np.ndarray:
        """``[a_ad, a_R]`` for ``"L"``, ``"L+ad"``, ``"L+ad-R"``."""
        return law_vector(name)

    def initial_state(self, y0: float, u_history: float = 0.0) -> np.ndarray:
        """xc0 for the initial history y(t ≤ 0) = y0, u(t < 0) = ``u_history``."""
        taps = self.delay_line.initial_taps(y0, u_history)
        return np.array(self.initial_state_function(float(y0), taps, float(u_history)),
                        dtype=float).ravel()

    def initial_taps(self, y0: float, u_history: float = 0.0) -> np.ndarray:
        return self.delay_line.initial_taps(y0, u_history)

    def unpack(self, xc) -> dict:
        """name -> array view of a controller state (V reshaped to n_ζ × m)."""
        xc = np.asarray(xc, dtype=float).ravel()
        if xc.size != self.n_xc:
            raise InputError(f"must have {self.n_xc} entries, got {xc.size}", "xc")
        out = {name: xc[sl] for name, sl in self.state_layout.items()}
        out["V"] = out["V"].reshape((self.n_zeta, self.mlp.m), order="F")
        return out

    def signals_dict(self, signals) -> dict:
        """name -> float of a ``signals`` output."""
        values = np.asarray(signals, dtype=float).ravel()
        return dict(zip(self.signal_names, map(float, values)))

    def solve_feedthrough(self, xc, y, eta, taps, law, u_guess: Optional[float] = None, *,
                          tolerance: float = 1e-12) -> FeedthroughResult:
        """Solve the implicit loop u_now = u(…, u_now) (eq. 20) at one point.

        ``u_guess`` defaults to the last applied input u(t_k^-) (first u tap).
        Works for either mode of ``function`` (the loop is that of ``implicit``).
        """
        taps = np.asarray(taps, dtype=float).ravel()
        if u_guess is None:
            u_guess = float(taps[self.n_y_taps])
        x = ca.MX.sym("u_now")   # MX: the function may contain the b̂⁻¹ rootfinder
        h = ca.Function("h", [x], [self.implicit_function(xc, y, eta, taps, x, law)[1]])
        return solve_feedthrough(h, u_guess, tolerance=tolerance)

    def to_dict(self) -> dict:
        return {"mode": self.mode, "Td": self.Td, "n1": self.n1, "r": self.r,
                "n_y_taps": self.n_y_taps, "n_u_taps": self.n_u_taps, "n_xc": self.n_xc,
                "n_zeta": self.n_zeta, "hidden": self.mlp.m,
                "state_layout": {k: [s.start, s.stop] for k, s in self.state_layout.items()},
                "signal_names": list(self.signal_names),
                "zeta_names": list(self.delay_line.zeta_names),
                "tap_names": list(self.delay_line.tap_names),
                "yd_derivative": self.yd_derivative, "inverse_method": self.inverse_method,
                "substeps": self.substeps, "bhat_check": self.bhat_check.to_dict(),
                "filters": {k: {"A": np.asarray(f.A).tolist(), "B": np.asarray(f.B).tolist(),
                                "C": np.asarray(f.C).tolist(), "D": f.D}
                            for k, f in self.filters.items()}}


def _reference_function(spec: DesignSpec, reference) -> ca.Function:
    n_eta = spec.plant.n_eta
    if not isinstance(reference, ca.Function):
        raise InputError(f"must be a casadi.Function eta -> y_d, got {type(reference).__name__}",
                         "reference")
    if reference.n_in() != 1 or reference.n_out() < 1 or reference.numel_in(0) != n_eta \
            or reference.numel_out(0) != 1:
        raise InputError(f"must map eta ({n_eta} entries) to a scalar y_d; got {reference.n_in()} "
                         f"input(s) of {reference.numel_in(0)} entries and output of "
                         f"{reference.numel_out(0)}", "reference")
    return reference


def _validate_nn(spec: DesignSpec):
    nn = spec.nn
    for key in ("gamma_w", "gamma_v", "gamma_phi", "Td"):
        positive_number(getattr(nn, key), f"nn.{key}")
    for key in ("epsilon", "init_scale"):
        nonnegative_number(getattr(nn, key), f"nn.{key}")
    if isinstance(nn.phi0, bool) or not isinstance(nn.phi0, (int, float)) or not math.isfinite(nn.phi0):
        raise InputError(f"must be a finite number, got {nn.phi0!r}", "nn.phi0")


def yd_derivative_expression(spec: DesignSpec, yd_expr, eta, y, option: str):
    """The y_d^{(r)} used in eq. (18) (module docstring).

    Parameters
    ----------
    spec : DesignSpec
    yd_expr : casadi.SX
        y_d(η) in the symbol ``eta``.
    eta, y : casadi.SX
        Internal-state and measured-output symbols.
    option : {"none", "model"}
        ``none``: 0; ``model``: r-th Lie derivative of y_d along Fη + g·y (y frozen).
    """
    if option == "none":
        return ca.SX(0)
    f_nom = ca.mtimes(ca.DM(spec.plant.F), eta) + ca.DM(spec.plant.g) * y
    lie = yd_expr
    for _ in range(spec.plant.r):
        lie = ca.mtimes(ca.jacobian(lie, eta), f_nom)
    return lie


def build_controller(spec: DesignSpec, *, reference: ca.Function,
                     mode: Optional[str] = None, weights: Optional[dict] = None,
                     substeps: int = 1, newton_iterations: int = 30, prove_bhat: bool = True) -> Controller:
    """Assemble the controller of Sections 4–5 (module docstring).

    Parameters
    ----------
    spec : DesignSpec
    reference : casadi.Function
        η ↦ y_d (eqs. 5, 9): the Section 3 design's ``reference_function`` (``Design.controller`` passes its own;
        the controller designs nothing itself).
    mode : {"delayed", "implicit"}, optional
        Default ``spec.nn.feedthrough``.
    weights : dict, optional
        ``{"w": (m,), "V": (n_ζ, m)}``; default seeded uniform in ±``spec.nn.init_scale``.
    substeps : int
        RK4 steps per Td in ``step_function``.
    newton_iterations : int
        Unrolled Newton steps for b̂⁻¹ in ``step_function`` (no closed form only).
    prove_bhat : bool
        Try to prove b̂'s invertibility (:func:`check_bhat`, a time-budgeted search) after its sampled
        check; False: the sampled check only, deterministic and without a time budget (``verify``
        rebuilds the controller so: the invertibility it needs is Assumption 3's replayed proof).

    Raises
    ------
    InputError
        Wrong weight shapes, non-positive learning rates or Td, n1 < r + 1,
        ∂b̂/∂u = 0 (or of both signs) on the spec's y/u box, improper
        N_L/D_L or G_ad, a non-Hurwitz T(s), a malformed reference.
    """
    if not isinstance(spec, DesignSpec):
        raise InputError(f"must be a DesignSpec (nmpnn_design.model.spec.load_spec), got "
                         f"{type(spec).__name__}", "spec")
    nn = spec.nn
    _validate_nn(spec)
    mode = nn.feedthrough if mode is None else mode
    if mode not in FEEDTHROUGH_MODES:
        raise InputError(f"must be one of {FEEDTHROUGH_MODES}, got {mode!r}", "mode")
    if nn.yd_derivative not in YD_DERIVATIVE_MODES:
        raise InputError(f"must be one of {YD_DERIVATIVE_MODES}, got {nn.yd_derivative!r}",
                         "nn.yd_derivative")
    substeps = _positive_int(substeps, "substeps")
    newton_iterations = _positive_int(newton_iterations, "newton_iterations")
    line = DelayLine(nn.n1, spec.plant.r, nn.Td, mode)
    mlp = MLP(line.n_zeta, nn.hidden, nn.activation)
    w0, V0 = initial_weights(line.n_zeta, mlp.m, scale=nn.init_scale, seed=nn.seed, weights=weights)
    ref = _reference_function(spec, reference)
    lin = spec.linear
    filt_L = realize(lin.N_L, lin.D_L, "N_L/D_L")
    filt_ad = realize(lin.N_ad, lin.D_ad, "N_ad/D_ad")
    T = as_poly(lin.T, "T")
    t_roots = np.roots([float(c) for c in T]) if degree(T) > 0 else np.zeros(0)
    if np.any(t_roots.real >= 0):
        raise InputError(f"T(s) must be Hurwitz (T⁻¹ filters ψ, Ψ and g); roots {t_roots}", "T")
    filt_T = realize([1], list(T), "T^-1")
    bhat = check_bhat(spec, prove=prove_bhat)
    if not bhat.holds:
        raise InputError(f"b̂(y, u) is not invertible in u on the spec's box {bhat.box} "
                         f"({bhat.method}): {bhat.reason}", "model.bhat")

    layout = _layout(filt_L.order, filt_ad.order, mlp.m, line.n_zeta, filt_T.order)
    n_xc = max(s.stop for s in layout.values())
    anchor = (ca.DM(w0), ca.DM(np.asarray(V0).ravel(order="F")), float(nn.phi0))
    _check_projection(nn, w0, V0)
    parts = _Parts(spec, line, mlp, ref, filt_L, filt_ad, filt_T, layout, n_xc, anchor)
    core = parts.core_function()
    inverse_method = "closed_form" if spec.model.bhat_inverse_yv is not None else "rootfinder"

    function = _assemble(parts, core, mode, inverse_method, newton_iterations, "continuous")
    step = _step_function(parts, core, inverse_method, newton_iterations, substeps)
    implicit_fn = function if mode == "implicit" else _assemble(
        _Parts(spec, DelayLine(nn.n1, spec.plant.r, nn.Td, "implicit"), mlp, ref, filt_L,
               filt_ad, filt_T, layout, n_xc, anchor), None, "implicit", inverse_method,
        newton_iterations, "continuous")
    feed = _feedthrough_function(implicit_fn, n_xc, spec.plant.n_eta, line.n_taps)
    init_fn = parts.initial_state_function(w0, V0, float(nn.phi0))
    y0 = float(spec.simulation.x0.get("z1", 0.0))
    xc0 = np.array(init_fn(y0, line.initial_taps(y0), 0.0), dtype=float).ravel()
    return Controller(function=function, step_function=step, feedthrough_function=feed,
                      xc0=xc0, mode=mode, Td=line.Td, n1=line.n1, r=line.r,
                      n_y_taps=line.n_y_taps, n_u_taps=line.n_u_taps, state_layout=layout,
                      signal_names=SIGNAL_NAMES, delay_line=line, mlp=mlp,
                      filters={"u_L": filt_L, "G_ad": filt_ad, "Tinv": filt_T},
                      yd_derivative=nn.yd_derivative, inverse_method=inverse_method,
                      bhat_check=bhat, w0=w0, V0=V0, phi0=float(nn.phi0), substeps=substeps,
                      implicit_function=implicit_fn, initial_state_function=init_fn)



def _layout(n_L: int, n_ad: int, m: int, n_zeta: int, n_T: int) -> dict:
    sizes = [("u_L", n_L), ("G_ad", n_ad), ("w", m), ("V", n_zeta * m), ("phi", 1),
             ("psi_f", n_T * m), ("Psi_f", n_T * n_zeta * m), ("Tinv_g", n_T)]
    layout, start = {}, 0
    for name, size in sizes:
        layout[name] = slice(start, start + size)
        start += size
    return layout


def _check_projection(nn, w0, V0):
    """With ``robust = "projection"`` the initial parameters must lie inside the projection's inner layer
    (0.9 of each bound), where the law is (47)."""
    if nn.robust != "projection":
        return
    for name, value, bound in (("bound_w", np.linalg.norm(w0), nn.bound_w), ("bound_V", np.linalg.norm(V0), nn.bound_V),
                               ("bound_phi", abs(nn.phi0), nn.bound_phi)):
        if not value < PROJECTION_LAYER * bound:
            raise InputError(f"the initial parameter's norm {value:.6g} must be below {PROJECTION_LAYER:g} × {bound:g}",
                             f"nn.{name}")


class _Parts:
    """Symbolic construction shared by the continuous and the discrete Functions."""

    def __init__(self, spec, line, mlp, ref, filt_L, filt_ad, filt_T, layout, n_xc, anchor=None):
        self.spec, self.line, self.mlp, self.ref = spec, line, mlp, ref
        self.anchor = anchor                     # (w0, vec V0, φ0): where a robust law's leakage pulls
        self.filt_L, self.filt_ad, self.filt_T = filt_L, filt_ad, filt_T
        self.layout, self.n_xc = layout, n_xc
        self.xc = ca.SX.sym("xc", n_xc)
        self.y = ca.SX.sym("y")
        self.eta = ca.SX.sym("eta", spec.plant.n_eta)
        self.taps = ca.SX.sym("taps", line.n_taps)
        self.u_now = ca.SX.sym("u_now")
        self.law = ca.SX.sym("law", 2)

    def _split(self, xc):
        return {name: xc[sl] for name, sl in self.layout.items()}

    def _neural(self, x, zeta):
        m, nz = self.mlp.m, self.line.n_zeta
        w, V, phi = x["w"], ca.reshape(x["V"], nz, m), x["phi"]
        return w, V, phi, self.mlp.output(w, V, zeta), self.mlp.psi(w, V, zeta), \
            self.mlp.Psi(w, V, zeta), robust_gain(w, V, zeta, phi)

    def core_function(self) -> ca.Function:
        """core(xc, y, eta, taps, u0, law) -> (xc_dot, v, dv_du0, base signals).

        u0 is the u(t) entry of ζ (u_now or the first u tap, chosen by the caller).
        """
        nn = self.spec.nn
        u0 = ca.SX.sym("u0")
        x = self._split(self.xc)
        yd = self.ref(self.eta)
        e = yd - self.y
        fL, fad, fT = self.filt_L, self.filt_ad, self.filt_T
        u_L = fL.output(x["u_L"], e)
        e_tilde = fad.output(x["G_ad"], e)
        zeta = self.line.zeta_with_u(self.y, self.taps, u0)
        w, V, phi, u_ad, psi, Psi, g = self._neural(x, zeta)
        u_R = robust_term(g, phi, e_tilde, nn.epsilon)
        yd_r = yd_derivative_expression(self.spec, yd, self.eta, self.y, nn.yd_derivative)
        a_ad, a_R = self.law[0], self.law[1]
        v = yd_r + u_L + a_ad * u_ad - a_R * u_R                     # eq. (18)
        psi_f = fT.output(x["psi_f"], psi)
        Psi_f = fT.output(x["Psi_f"], ca.vec(Psi))
        tinv_g = fT.output(x["Tinv_g"], g)
        w_dot, V_dot, phi_dot = adaptation_laws(e_tilde, psi_f, Psi_f, tinv_g,
                                                gamma_w=nn.gamma_w, gamma_v=nn.gamma_v,
                                                gamma_phi=nn.gamma_phi, a_ad=a_ad, a_R=a_R,
                                                robust=RobustAdaptation(nn), state=(x["w"], x["V"], phi),
                                                anchor=self.anchor)
        xc_dot = ca.vertcat(fL.derivative(x["u_L"], e), fad.derivative(x["G_ad"], e), w_dot,
                            V_dot, phi_dot, fT.derivative(x["psi_f"], psi),
                            fT.derivative(x["Psi_f"], ca.vec(Psi)), fT.derivative(x["Tinv_g"], g))
        base = ca.vertcat(e, e_tilde, yd, yd_r, v, u_L, u_ad, u_R, g, ca.norm_2(w),
                          ca.norm_fro(V), phi)
        return ca.Function("controller_core", [self.xc, self.y, self.eta, self.taps, u0, self.law],
                           [xc_dot, v, ca.jacobian(v, u0), base],
                           ["xc", "y", "eta", "taps", "u0", "law"],
                           ["xc_dot", "v", "dv_du0", "base"])

    def u0(self, taps, u_now, mode: str):
        return u_now if mode == "implicit" else taps[self.line.n_y_taps]

    def initial_state_function(self, w0, V0, phi0) -> ca.Function:
        """(y0, taps0, u0) -> xc0 with the T⁻¹ states at the steady state of ψ, Ψ, g."""
        y0, u_hist = ca.SX.sym("y0"), ca.SX.sym("u_hist")
        taps = ca.SX.sym("taps0", self.line.n_taps)
        zeta = self.line.zeta_with_u(y0, taps, u_hist)
        x = {"w": ca.DM(w0), "V": ca.vec(ca.DM(V0)), "phi": ca.DM(phi0)}
        _, _, _, _, psi, Psi, g = self._neural(x, zeta)
        fT = self.filt_T
        ss = (lambda s: ca.kron(s, ca.DM(fT.steady_state([1.0])))) if fT.order else \
            (lambda s: ca.DM(0, 1))
        xc0 = ca.vertcat(ca.DM.zeros(self.filt_L.order + self.filt_ad.order), x["w"], x["V"],
                         x["phi"], ss(psi), ss(ca.vec(Psi)), ss(g))
        return ca.Function("initial_state", [y0, taps, u_hist], [xc0], ["y0", "taps0", "u_hist"],
                           ["xc0"])


def _inverse(spec: DesignSpec, y, v, guess, method: str, newton_iterations: int, kind: str):
    """u = b̂⁻¹(y, v): closed form, rootfinder (continuous) or unrolled Newton (step)."""
    model = spec.model
    if method == "closed_form":
        return ca.substitute(model.bhat_inverse_yv, ca.vertcat(model.y, model.v), ca.vertcat(y, v))
    u = spec.plant.u
    bh = ca.Function("bhat", [model.y, u], [model.bhat_yu, ca.jacobian(model.bhat_yu, u)])
    if kind == "step":
        uk = guess
        for _ in range(newton_iterations):
            b, db = bh(y, uk)
            uk = uk - (b - v) / db
        return uk
    p = ca.SX.sym("p", 2)
    rf = ca.rootfinder("bhat_inverse", "newton",
                       {"x": u, "p": p, "g": ca.substitute(model.bhat_yu, model.y, p[0]) - p[1]},
                       {"error_on_fail": False, "abstol": 1e-13, "max_iter": 100})
    return rf(guess, ca.vertcat(y, v))


def _finish(parts: _Parts, core, xc, y, eta, taps, u0, law, inverse_method, newton_iterations,
            kind):
    """(xc_dot, u, signals) from the core outputs."""
    spec = parts.spec
    xc_dot, v, dv_du0, base = core(xc, y, eta, taps, u0, law)
    guess = taps[parts.line.n_y_taps]
    u = _inverse(spec, y, v, guess, inverse_method, newton_iterations, kind)
    bh = ca.Function("bhat_du", [spec.model.y, spec.plant.u],
                     [spec.model.bhat_yu, ca.jacobian(spec.model.bhat_yu, spec.plant.u)])
    b_at, db_at = bh(y, u)
    loop_gain = ca.fabs(dv_du0 / db_at)        # |∂u/∂u0| = |∂v/∂u0| / |∂b̂/∂u| (implicit fn thm)
    signals = ca.vertcat(base, loop_gain, b_at - v)
    return xc_dot, u, signals


def _assemble(parts: _Parts, core, mode, inverse_method, newton_iterations, kind) -> ca.Function:
    core = parts.core_function() if core is None else core
    if inverse_method == "rootfinder":
        sym = ca.MX.sym
        xc, y = sym("xc", parts.n_xc), sym("y")
        eta, taps = sym("eta", parts.spec.plant.n_eta), sym("taps", parts.line.n_taps)
        u_now, law = sym("u_now"), sym("law", 2)
    else:
        xc, y, eta, taps, u_now, law = (parts.xc, parts.y, parts.eta, parts.taps, parts.u_now,
                                        parts.law)
    u0 = parts.u0(taps, u_now, mode)
    xc_dot, u, signals = _finish(parts, core, xc, y, eta, taps, u0, law, inverse_method,
                                 newton_iterations, kind)
    return ca.Function("controller", [xc, y, eta, taps, u_now, law], [xc_dot, u, signals],
                       list(INPUT_NAMES), list(OUTPUT_NAMES))


def rk4(f, x, span: float, substeps: int):
    """``substeps`` classical Runge–Kutta 4 steps of ẋ = f(x) over ``span`` (symbolic or numeric x)."""
    h = span / substeps
    for _ in range(substeps):
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def _step_function(parts: _Parts, core, inverse_method, newton_iterations, substeps) -> ca.Function:
    """RK4 over Td (``substeps`` steps), delayed mode, SX (code-generatable)."""
    xc, y, eta, taps, law = parts.xc, parts.y, parts.eta, parts.taps, parts.law
    u0 = parts.u0(taps, None, "delayed")
    _, u, signals = _finish(parts, core, xc, y, eta, taps, u0, law, inverse_method,
                            newton_iterations, "step")
    x = rk4(lambda x: core(x, y, eta, taps, u0, law)[0], xc, parts.line.Td, substeps)
    taps_next = parts.line.shift(taps, y, u)
    return ca.Function("controller_step", [xc, y, eta, taps, law], [x, u, signals, taps_next],
                       list(STEP_INPUT_NAMES), list(STEP_OUTPUT_NAMES))


def _feedthrough_function(implicit_fn: ca.Function, n_xc: int, n_eta: int, n_taps: int) -> ca.Function:
    """(xc, y, eta, taps, law, u_guess) -> (u, loop_gain, residual) of u = h(u)."""
    xc, y, eta = ca.MX.sym("xc", n_xc), ca.MX.sym("y"), ca.MX.sym("eta", n_eta)
    taps, law, guess = ca.MX.sym("taps", n_taps), ca.MX.sym("law", 2), ca.MX.sym("u_guess")
    un = ca.MX.sym("u_now")
    p = ca.vertcat(xc, y, eta, taps, law)
    res = un - implicit_fn(xc, y, eta, taps, un, law)[1]
    rf = ca.rootfinder("implicit_loop", "newton", {"x": un, "p": p, "g": res},
                       {"error_on_fail": False, "abstol": 1e-12, "max_iter": 50})
    u = rf(guess, p)
    out = implicit_fn(xc, y, eta, taps, u, law)
    gain = out[2][SIGNAL_NAMES.index("loop_gain")]
    return ca.Function("feedthrough", [xc, y, eta, taps, law, guess], [u, gain, u - out[1]],
                       ["xc", "y", "eta", "taps", "law", "u_guess"], ["u", "loop_gain", "residual"])
