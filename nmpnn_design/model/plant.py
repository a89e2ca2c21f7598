"""The plant in normal form, eq. (1), and Assumptions 1 and 2.

.. math::

    \\dot z_i = z_{i+1} \\; (1 \\le i \\le r-1), \\quad
    \\dot z_r = b(z, \\eta, u), \\quad
    \\dot\\eta = F\\eta + g z_1 + \\Delta_\\eta(z_1, \\eta), \\quad y = z_1 .

Two ways in:

* :meth:`NormalFormPlant.from_linear_part` — F, g and Δη(z1, η) given;
* :meth:`NormalFormPlant.from_internal_dynamics` — only f_η(z1, η) given; the
  toolbox derives F = ∂f_η/∂η(0, 0), g = ∂f_η/∂z1(0, 0) and
  Δη = f_η − Fη − g z1 symbolically, and checks that Δη vanishes to first
  order at the origin.

Construction checks shapes and symbol usage and the stabilizability of
(F, g) (Assumption 1, PBH test); the sign-definiteness of ∂b/∂u
(Assumption 2) needs a bounded box and is a *result*:
:meth:`NormalFormPlant.check_input_sign`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Optional, Sequence

import casadi as ca
import numpy as np

from ..core import format as _format
from ..core.errors import AssumptionError, InputError
from ..core.sets import Box
from ..core.validate import positive_integer
from ..core.verdict import Verdict
from .expressions import free_symbol_names

if TYPE_CHECKING:
    from ..core.types import ArrayLike, Matrix

__all__ = ["state_symbol_names", "chain_rates", "NormalFormSymbols", "StabilizabilityResult",
           "check_stabilizability", "InputSignResult", "NormalFormPlant"]


def state_symbol_names(r: int, n_eta: int) -> tuple:
    """Names of z and η in the package's convention: ``z1..zr`` and ``eta``
    (one internal state) or ``eta1..eta{n}``."""
    z_names = tuple(f"z{i + 1}" for i in range(r))
    eta_names = ("eta",) if n_eta == 1 else tuple(f"eta{i + 1}" for i in range(n_eta))
    return z_names, eta_names


def chain_rates(z) -> ca.SX:
    """ż_1, …, ż_{r−1} = z_2, …, z_r of the integrator chain of eq. (1), an (r − 1) × 1 column.

    Indexed ``z[1:, 0]``, not ``z[1:]``: CasADi slices a 1 × 1 matrix like a row vector, so for
    r = 1 ``z[1:]`` is 1 × 0, and ``vertcat`` turns that into one structural-zero *row*
    (``vertcat(z[1:], b)`` is 2 × 1).  ``z[1:, 0]`` is 0 × 1 for r = 1.
    """
    return z[1:, 0]


@dataclass(frozen=True)
class NormalFormSymbols:
    """The CasADi symbols of a normal-form plant (build expressions with these).

    Parameters
    ----------
    r : int
        Relative degree (≥ 1).
    n_eta : int
        Dimension of the internal state η (≥ 1).
    """

    r: int
    n_eta: int

    def __post_init__(self):
        for name, value in (("r", self.r), ("n_eta", self.n_eta)):
            positive_integer(value, name)
        z_names, eta_names = state_symbol_names(int(self.r), int(self.n_eta))
        object.__setattr__(self, "z", ca.vertcat(*[ca.SX.sym(n) for n in z_names]))
        object.__setattr__(self, "eta", ca.vertcat(*[ca.SX.sym(n) for n in eta_names]))
        object.__setattr__(self, "u", ca.SX.sym("u"))

    @property
    def z_names(self) -> tuple:
        """Names of z1 … zr."""
        return state_symbol_names(self.r, self.n_eta)[0]

    @property
    def eta_names(self) -> tuple:
        """Names of the internal states η."""
        return state_symbol_names(self.r, self.n_eta)[1]

    def by_name(self) -> dict:
        """``{"z1": SX, ..., "eta": SX, ..., "u": SX}``."""
        names = self.z_names + self.eta_names + ("u",)
        values = [self.z[i] for i in range(self.r)] + [self.eta[i] for i in range(self.n_eta)] + [self.u]
        return dict(zip(names, values))


@dataclass(frozen=True, kw_only=True, repr=False)
class StabilizabilityResult(Verdict):
    """PBH test of (F, g) (Assumption 1).

    ``holds`` is False when some eigenvalue λ of F with Re λ > 0 makes
    ``[F − λI, g]`` rank deficient, None when that is decided only within the bands of
    :func:`check_stabilizability`; ``witness`` is ``{"eigenvalue": λ}`` for that
    eigenvalue (``witness_eigenvalue`` the bare complex number) and
    ``smallest_singular_value`` the relative smallest singular value of the PBH
    matrix that decided it (rank tolerance ``tolerance``).  ``method`` is
    ``"numeric"`` (an SVD rank decision in floating point).
    """

    holds: Optional[bool]
    eigenvalues: np.ndarray
    witness: Optional[dict]
    smallest_singular_value: float
    tolerance: float
    reason: str

    _key_numbers = ("smallest_singular_value", "witness_eigenvalue")

    @property
    def method(self) -> str:
        return "numeric"

    @property
    def witness_eigenvalue(self) -> Optional[complex]:
        """The uncontrollable eigenvalue λ (Re λ ≥ 0), or None."""
        return None if self.witness is None else self.witness["eigenvalue"]


#: Band of the PBH test's decisions (:func:`check_stabilizability`): an eigenvalue with |Re λ| within it of the
#: imaginary axis (relative to max(1, |λ|)) is marginal; a relative singular value within a factor of it
#: above the rank tolerance is undecided.
PBH_BAND = 1e-9


def check_stabilizability(F, g, tolerance: float = 1e-9) -> StabilizabilityResult:
    """PBH test: (F, g) is stabilizable iff rank[F − λI, g] = n for every
    eigenvalue λ of F with Re λ ≥ 0.

    Decided with bands (floating point; a number on a threshold decides nothing): every eigenvalue with
    Re λ ≥ −PBH_BAND·max(1, |λ|) is tested (one on the imaginary axis may come out at −1e-17); its PBH matrix
    is rank deficient when its relative smallest singular value is ≤ ``tolerance``, of full rank when it is
    above 100·``tolerance``.  Not stabilizable (False): a rank-deficient eigenvalue with Re λ beyond the band;
    undecided (None): a rank-deficient eigenvalue within the band of the axis, or a singular value between
    the two limits.

    Parameters
    ----------
    F : array_like, shape (n, n)
    g : array_like, shape (n,)
    tolerance : float
        Relative rank tolerance on the singular values of ``[F − λI, g]``
        (relative to its largest singular value).
    """
    F = np.asarray(F, dtype=float)
    g = np.asarray(g, dtype=float).reshape(-1, 1)
    n = F.shape[0]
    eigenvalues = np.linalg.eigvals(F)
    worst_sv, witness, open_ = np.inf, None, None
    for lam in eigenvalues:
        band = PBH_BAND * max(1.0, abs(lam))
        if lam.real < -band:
            continue
        pbh = np.hstack([F - lam * np.eye(n), g])
        sv = np.linalg.svd(pbh, compute_uv=False)
        rel = sv[-1] / max(sv[0], 1.0) if n > 0 else 1.0
        worst_sv = min(worst_sv, rel)
        if rel > 100 * tolerance:
            continue
        if rel <= tolerance and lam.real > band and witness is None:
            witness = complex(lam)
        elif open_ is None:
            open_ = (complex(lam), rel)
    if witness is not None:
        holds = False
        reason = (f"eigenvalue {_format.complex_number(witness, zero=1e-14)} of F (Re > 0) is not controllable "
                  f"through g: rank[F − λI, g] < {n} (relative smallest singular value {worst_sv:.3g})")
    elif open_ is not None:
        holds = None
        reason = (f"undecided: eigenvalue {_format.complex_number(open_[0], zero=1e-14)} of F lies on the imaginary "
                  f"axis within {PBH_BAND:g} or its PBH matrix is nearly rank deficient (relative smallest singular "
                  f"value {open_[1]:.3g}, rank tolerance {tolerance:g})")
    else:
        holds = True
        reason = "every eigenvalue of F with Re ≥ 0 is controllable through g (PBH test)"
    return StabilizabilityResult(
        holds=holds, eigenvalues=eigenvalues,
        witness=None if witness is None else {"eigenvalue": witness},
        smallest_singular_value=float(worst_sv) if np.isfinite(worst_sv) else 1.0,
        tolerance=tolerance, reason=reason)


@dataclass(frozen=True, kw_only=True, repr=False)
class InputSignResult(Verdict):
    """Assumption 2 on a box: is ∂b/∂u strictly of one sign?

    Attributes
    ----------
    holds : bool
        True when no sampled point has ∂b/∂u of the wrong sign or zero
        (``method == "sampled"``: evidence, not a proof).
    sign : int
        +1 or −1, the sign found at the box center (0 if ∂b/∂u vanishes there).
    witness : dict or None
        A point (axis name -> value) where ∂b/∂u is zero or has the other sign.
    witness_value : float or None
        ∂b/∂u at the witness.
    min_abs_value : float
        Smallest |∂b/∂u| over the evaluated points (signed margin of the sign found).
    proved_lower_bound : float or None
        Rigorous lower bound of sign·∂b/∂u over the whole box when ``method == "proved"``
        and the assumption holds.
    n_points : int
        Number of points evaluated.
    method : str
        ``"proved"`` (interval branch and bound decided it) or ``"sampled"``.
    proof : ProofResult or None
        The branch-and-bound result of sign·∂b/∂u > 0 on the box
        (:meth:`NormalFormPlant.signed_db_du_function`), with its stored cover when proved.
    """

    holds: bool
    sign: int
    witness: Optional[dict]
    witness_value: Optional[float]
    min_abs_value: float
    proved_lower_bound: Optional[float]
    n_points: int
    method: str
    box: dict
    reason: str
    proof: Any = None

    _key_numbers = ("sign", "min_abs_value", "proved_lower_bound", "n_points")


class NormalFormPlant:
    """A SISO plant in normal form, eq. (1).

    Use :meth:`from_linear_part` or :meth:`from_internal_dynamics`; the
    expressions must be built from ``symbols`` (a :class:`NormalFormSymbols`).

    Attributes
    ----------
    symbols : NormalFormSymbols
    r, n_eta : int
    z, eta, u : casadi.SX
        The symbols (r×1, n_eta×1, 1×1).
    b, db_du : casadi.SX
        ż_r = b(z, η, u) and its derivative ∂b/∂u (Assumption 2).
    F : ndarray (n_eta, n_eta)
    g : ndarray (n_eta,)
    delta_eta : casadi.SX (n_eta×1)
        Modelling error Δη(z1, η) of the internal dynamics.
    f_eta : casadi.SX (n_eta×1)
        F η + g z1 + Δη(z1, η).
    stabilizability : StabilizabilityResult
    input_sign : InputSignResult or None
        Assumption 2 decided on the ``box`` given at construction (a result,
        never an exception), None without a box.

    Parameters
    ----------
    symbols : NormalFormSymbols
    b, F, g, delta_eta
        As the attributes of the same names.
    derived : bool
        F, g and Δη were derived from a given f_η (:meth:`from_internal_dynamics`) rather than given.
    require_stabilizable : bool
        Raise :class:`~nmpnn_design.core.errors.AssumptionError` when (F, g) is not stabilizable (Assumption 1);
        False keeps the verdict in :attr:`stabilizability` only.
    expressions : dict, optional
        The source text of the expressions (a spec's), kept for reports.
    box : Box, optional
        An operating box (z, η, u) on which Assumption 2 is decided at once (:attr:`input_sign`).
    """

    def __init__(self, symbols: NormalFormSymbols, b: ca.SX, F: Matrix, g: ArrayLike, delta_eta: ca.SX, *,
                 derived: bool = False, require_stabilizable: bool = True,
                 expressions: Optional[dict] = None, box: Optional[Box] = None):
        if not isinstance(symbols, NormalFormSymbols):
            raise InputError("must be a NormalFormSymbols instance", "symbols")
        self.symbols = symbols
        self.r, self.n_eta = symbols.r, symbols.n_eta
        self.z, self.eta, self.u = symbols.z, symbols.eta, symbols.u
        self.derived = derived
        #: The source text of the expressions when the plant came from a spec.
        self.expressions = dict(expressions or {})

        z_names, eta_names = symbols.z_names, symbols.eta_names
        self.b = _checked_scalar(b, "b", set(z_names) | set(eta_names) | {"u"})
        self.F = _checked_matrix(F, (self.n_eta, self.n_eta), "F")
        self.g = _checked_matrix(g, (self.n_eta,), "g")
        self.delta_eta = _checked_vector(delta_eta, self.n_eta, "delta_eta", {"z1"} | set(eta_names))
        z1 = self.z[0]
        self.f_eta = ca.mtimes(ca.DM(self.F), self.eta) + ca.DM(self.g) * z1 + self.delta_eta
        self.db_du = ca.jacobian(self.b, self.u)

        self.stabilizability = check_stabilizability(self.F, self.g)
        if require_stabilizable and not self.stabilizability.holds:
            raise AssumptionError(f"(F, g) is not stabilizable (Assumption 1): "
                                  f"{self.stabilizability.reason}", "F, g", self.stabilizability)

        self.b_function = ca.Function("b", [self.z, self.eta, self.u], [self.b],
                                      ["z", "eta", "u"], ["b"])
        self.db_du_function = ca.Function("db_du", [self.z, self.eta, self.u], [self.db_du],
                                          ["z", "eta", "u"], ["db_du"])
        self.delta_eta_function = ca.Function("delta_eta", [z1, self.eta], [self.delta_eta],
                                              ["z1", "eta"], ["delta_eta"])
        self.f_eta_function = ca.Function("f_eta", [z1, self.eta], [self.f_eta],
                                          ["z1", "eta"], ["f_eta"])
        x = ca.vertcat(self.z, self.eta)
        xdot = ca.vertcat(chain_rates(self.z), self.b, self.f_eta)
        self.state = x
        self.dynamics_function = ca.Function("plant", [x, self.u], [xdot, z1],
                                             ["x", "u"], ["xdot", "y"])
        #: Assumption 2 on ``box`` when one was given at construction, else None.
        self.input_sign = None if box is None else self.check_input_sign(box)

    # -- constructors --------------------------------------------------------------
    @classmethod
    def from_linear_part(cls, symbols: NormalFormSymbols, b, F, g, delta_eta, **kwargs):
        """Plant from b(z, η, u), F, g and Δη(z1, η) (way (a) of the issue).

        Δη need not vanish at the origin (the sector bound (2) allows c0 > 0).
        """
        return cls(symbols, b, F, g, delta_eta, derived=False, **kwargs)

    @classmethod
    def from_internal_dynamics(cls, symbols: NormalFormSymbols, b, f_eta, *,
                               tolerance: float = 1e-12, **kwargs):
        """Plant from b(z, η, u) and f_η(z1, η) (way (b)).

        F = ∂f_η/∂η and g = ∂f_η/∂z1 at (z1, η) = (0, 0);
        Δη = f_η − Fη − g z1 symbolically.  Raises :class:`InputError`
        (parameter ``f_eta``) when f_η(0, 0) ≠ 0, i.e. when Δη cannot vanish
        to first order at the origin.
        """
        eta_names = set(symbols.eta_names)
        f_eta = _checked_vector(f_eta, symbols.n_eta, "f_eta", {"z1"} | eta_names)
        z1, eta = symbols.z[0], symbols.eta
        origin = {"z1": 0.0, "eta": np.zeros(symbols.n_eta)}
        jac = ca.Function("jac_f_eta", [z1, eta],
                          [f_eta, ca.jacobian(f_eta, eta), ca.jacobian(f_eta, z1)])
        f0, F, g = (np.array(v, dtype=float) for v in jac(origin["z1"], origin["eta"]))
        if not (np.all(np.isfinite(F)) and np.all(np.isfinite(g)) and np.all(np.isfinite(f0))):
            raise InputError("f_eta or its Jacobian is not finite at the origin (z1, eta) = (0, 0)",
                             "f_eta")
        if np.max(np.abs(f0)) > tolerance:
            raise InputError(f"f_eta(0, 0) = {f0.ravel().tolist()} ≠ 0: the origin must be an "
                             "equilibrium for Δη = f_η − Fη − g z1 to vanish to first order", "f_eta")
        F = F.reshape(symbols.n_eta, symbols.n_eta)
        g = g.reshape(symbols.n_eta)
        delta_eta = ca.simplify(f_eta - ca.mtimes(ca.DM(F), eta) - ca.DM(g) * z1)
        plant = cls(symbols, b, F, g, delta_eta, derived=True, **kwargs)
        d0, dJ = plant._delta_eta_first_order()
        if max(d0, dJ) > 1e3 * tolerance:
            raise InputError(f"derived Δη does not vanish to first order at the origin "
                             f"(|Δη(0)| = {d0:.3g}, |∂Δη(0)| = {dJ:.3g})", "f_eta")
        return plant

    def _delta_eta_first_order(self) -> tuple:
        """(‖Δη(0, 0)‖∞, ‖∂Δη/∂(z1, η)(0, 0)‖∞)."""
        z1 = self.z[0]
        args = ca.vertcat(z1, self.eta)
        fn = ca.Function("d0", [args], [self.delta_eta, ca.jacobian(self.delta_eta, args)])
        d0, dj = fn(np.zeros(1 + self.n_eta))
        return float(np.max(np.abs(np.array(d0)))), float(np.max(np.abs(np.array(dj))))

    # -- names ---------------------------------------------------------------------
    @property
    def state_names(self) -> tuple:
        """The plant state names [z1 … zr, η…] in the order of x = [z; η]."""
        return self.symbols.z_names + self.symbols.eta_names

    @property
    def n(self) -> int:
        """Plant order n = r + dim η."""
        return self.r + self.n_eta

    # -- Assumption 2 --------------------------------------------------------------
    def check_input_sign(self, box: Box, *, points_per_axis: int = 11, n_random: int = 5000,
                         seed: int = 0, max_boxes: Optional[int] = None, prove: bool = True) -> InputSignResult:
        """Assumption 2: is ∂b/∂u strictly positive or strictly negative on ``box``?

        First sampled: a tensor grid (which always contains 0 on every axis whose
        range contains it), the corners, ``n_random`` random points, and a local
        minimisation of sign·∂b/∂u started from the best points; a wrong-signed
        or zero value is a counterexample (``holds=False``).  Without one,
        sign·∂b/∂u > 0 is proved on the whole box with the interval prover
        (:func:`nmpnn_design.proofs.prover.prove`, budget ``max_boxes`` box evaluations):
        ``method="proved"`` when it succeeds, ``"sampled"`` (evidence, not a
        proof) when it stays undecided.

        Parameters
        ----------
        box : Box
            Must have the axes z1..zr, η.., u (any order); a finite u-range is
            required (the paper's u ∈ R cannot be checked).
        max_boxes : int, optional
            Budget of the proof; default :data:`nmpnn_design.proofs.prover.PROOF_BOXES`.  A count, not seconds:
            the verdict is the same on every machine, and ``verify`` re-runs this search for a claim stored
            as only sampled.
        points_per_axis : int
            Points per axis of the tensor grid of the sampling.
        n_random : int
            Seeded uniform points added to the grid.
        seed : int
            Their seed (the sampling is deterministic).
        prove : bool
            False: stop after the (deterministic) sampling.
        """
        names = self.state_names + ("u",)
        if not isinstance(box, Box):
            raise InputError("must be a Box with axes " + ", ".join(names), "box")
        missing = [n for n in names if n not in box.names]
        if missing:
            raise InputError(f"box lacks the axes {missing}; Assumption 2 needs a bounded range "
                             "for every z, η and for u (u ∈ R cannot be checked)", "box")
        box = box.select(names)
        fn = self._db_du_flat
        points = np.vstack([box.grid(_grid_size(points_per_axis, box.dim)), box.corners(),
                            box.center[None, :], box.sample(n_random, seed)])
        values = np.array(fn.map(points.shape[0])(points.T)).ravel()
        if np.any(~np.isfinite(values)):
            i = int(np.flatnonzero(~np.isfinite(values))[0])
            return self._sign_result(False, 0, box, points[i], values[i], np.nan, len(values),
                                     "∂b/∂u is not finite at the witness point")
        center_value = float(np.array(fn(box.center)).ravel()[0])
        sign = int(np.sign(center_value))
        if sign == 0:
            return self._sign_result(False, 0, box, box.center, center_value, 0.0, len(values),
                                     "∂b/∂u = 0 at the box center")
        signed = sign * values
        order = np.argsort(signed)
        best = order[0]
        if signed[best] > 0:
            best_point, best_value = _local_min_signed(fn, sign, box, points[order[:5]])
            if best_value is not None and sign * best_value < signed[best]:
                points = np.vstack([points, best_point])
                values = np.append(values, best_value)
                signed = np.append(signed, sign * best_value)
                best = len(values) - 1
        if signed[best] > 0 and not prove:
            return self._sign_result(True, sign, box, None, None, float(signed[best]), len(values),
                                     f"∂b/∂u {'>' if sign > 0 else '<'} 0 at all {len(values)} sampled points "
                                     f"(min |∂b/∂u| = {signed[best]:.6g}): sampled, not proved")
        if signed[best] > 0:
            return self._prove_sign(sign, box, float(signed[best]), len(values), max_boxes)
        kind = "vanishes" if values[best] == 0 else "changes sign"
        return self._sign_result(False, sign, box, points[best], float(values[best]), float(signed[best]),
                                 len(values), f"∂b/∂u {kind}: {values[best]:.6g} at the witness "
                                              f"while {center_value:.6g} at the center")

    @property
    def _db_du_flat(self) -> ca.Function:
        return ca.Function("db_du_flat", [ca.vertcat(self.z, self.eta, self.u)], [self.db_du])

    def signed_db_du_function(self, sign: int) -> ca.Function:
        """sign·∂b/∂u as a Function of the flat point (z1..zr, η.., u): the statement that
        Assumption 2 proves positive on a box (used by the prover and the verifier alike).

        Parameters
        ----------
        sign : {1, -1}
            The sign of ∂b/∂u at the box centre.
        """
        x = ca.SX.sym("x", self.n + 1)
        return ca.Function("signed_db_du", [x], [sign * self._db_du_flat(x)])

    def _prove_sign(self, sign, box, sampled_min, n, max_boxes) -> InputSignResult:
        """No sampled counterexample: try to prove sign·∂b/∂u > 0 on the whole box."""
        from ..proofs.prover import PROOF_BOXES, prove

        proof = prove(self.signed_db_du_function(sign), box, ">", 0.0,
                      max_boxes=PROOF_BOXES if max_boxes is None else max_boxes)
        rel = ">" if sign > 0 else "<"
        if proof.is_proved:
            return self._sign_result(True, sign, box, None, None, sampled_min, n,
                                     f"∂b/∂u {rel} 0 proved on the box (interval branch and bound, "
                                     f"{proof.n_boxes} boxes, rigorous lower bound of |∂b/∂u| "
                                     f"{proof.min_margin:.6g}; smallest sampled {sampled_min:.6g})",
                                     method="proved", proved_bound=proof.min_margin, proof=proof)
        if proof.is_refuted:
            point = np.array([proof.witness[name] for name in box.names])
            return self._sign_result(False, sign, box, point, sign * proof.witness_value, 0.0, n,
                                     f"∂b/∂u {rel} 0 refuted by branch and bound: "
                                     f"{sign * proof.witness_value:.6g} at the witness", method="proved",
                                     proof=proof)
        return self._sign_result(True, sign, box, None, None, sampled_min, n,
                                 f"∂b/∂u {rel} 0 at all {n} sampled points (min |∂b/∂u| = "
                                 f"{sampled_min:.6g}); the rigorous proof was undecided after "
                                 f"{proof.n_boxes} boxes: sampled, not proved", proof=proof)

    def _sign_result(self, holds, sign, box, point, value, margin, n, reason, method="sampled",
                     proved_bound=None, proof=None) -> InputSignResult:
        witness = None if point is None else dict(zip(box.names, map(float, point)))
        return InputSignResult(holds=bool(holds), sign=int(sign), witness=witness,
                               witness_value=None if value is None else float(value),
                               min_abs_value=float(margin),
                               proved_lower_bound=None if proved_bound is None else float(proved_bound),
                               n_points=int(n), method=method, box=box.to_dict(), reason=reason,
                               proof=proof)

    # -- misc -----------------------------------------------------------------------
    def expression_strings(self) -> dict:
        """CasADi's printed form of every symbolic part (used for hashing)."""
        return {"b": str(self.b), "delta_eta": str(self.delta_eta), "F": self.F.tolist(),
                "g": self.g.tolist(), "r": self.r, "n_eta": self.n_eta}

    def __repr__(self) -> str:
        return (f"NormalFormPlant(r={self.r}, n_eta={self.n_eta}, b={self.b}, F={self.F.tolist()}, "
                f"g={self.g.tolist()}, delta_eta={self.delta_eta})")


# -- validation helpers ------------------------------------------------------------
def _as_sx(expr, parameter: str) -> ca.SX:
    if isinstance(expr, (ca.SX, float, int, np.floating, np.integer)) and not isinstance(expr, bool):
        return ca.SX(expr)
    if isinstance(expr, (list, tuple, np.ndarray)):
        try:
            return ca.vertcat(*[_as_sx(e, parameter) for e in np.ravel(np.array(expr, dtype=object))])
        except InputError:
            raise
    raise InputError(f"must be a casadi SX expression (or numbers), got {type(expr).__name__}; "
                     "MX is not supported", parameter)


def _check_symbols(expr: ca.SX, allowed: set, parameter: str):
    extra = free_symbol_names(expr) - allowed
    if extra:
        raise InputError(f"depends on symbols {sorted(extra)} that it may not use "
                         f"(allowed: {sorted(allowed)})", parameter)
    if expr.is_constant():
        values = np.array(ca.DM(expr), dtype=float)
        if not np.all(np.isfinite(values)):
            raise InputError(f"is not finite: {values.ravel().tolist()}", parameter)


def _checked_scalar(expr, parameter: str, allowed: set) -> ca.SX:
    sx = _as_sx(expr, parameter)
    if sx.numel() != 1:
        raise InputError(f"must be a scalar expression, got shape {sx.shape}", parameter)
    _check_symbols(sx, allowed, parameter)
    return sx


def _checked_vector(expr, n: int, parameter: str, allowed: set) -> ca.SX:
    sx = _as_sx(expr, parameter)
    if sx.numel() != n:
        raise InputError(f"must have {n} entries (one per internal state), got shape {sx.shape}",
                         parameter)
    sx = ca.reshape(sx, n, 1)
    _check_symbols(sx, allowed, parameter)
    return sx


def _checked_matrix(value, shape: tuple, parameter: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"must be numeric with shape {shape}, got {value!r}", parameter) from None
    if arr.size != int(np.prod(shape)) or (arr.ndim > len(shape) and arr.squeeze().ndim > len(shape)):
        raise InputError(f"must have shape {shape}, got {arr.shape}", parameter)
    if len(shape) == 2 and arr.ndim != 2 and not (arr.size == 1 and shape == (1, 1)):
        raise InputError(f"must have shape {shape}, got {arr.shape}", parameter)
    arr = arr.reshape(shape)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"must be finite, got {arr.tolist()}", parameter)
    return arr


def _grid_size(points_per_axis: int, dim: int, budget: int = 200_000) -> int:
    """Points per axis so that the grid stays within ``budget`` points."""
    return max(2, min(int(points_per_axis), int(budget ** (1.0 / max(dim, 1)))))


def _local_min_signed(fn: ca.Function, sign: int, box: Box, starts: Sequence) -> tuple:
    """Minimise sign·∂b/∂u from a few start points with L-BFGS-B on the box."""
    from scipy.optimize import minimize

    x = ca.SX.sym("x", box.dim)
    val = sign * fn(x)
    both = ca.Function("vg", [x], [val, ca.gradient(val, x)])

    def objective(p):
        v, gr = both(p)
        return float(v), np.array(gr, dtype=float).ravel()

    best_p, best_v = None, None
    bounds = list(zip(box.lower, box.upper))
    for p0 in starts:
        try:
            res = minimize(objective, np.asarray(p0, dtype=float), jac=True, method="L-BFGS-B",
                           bounds=bounds, options={"maxiter": 200})
        except (ValueError, FloatingPointError):
            continue
        if np.isfinite(res.fun) and (best_v is None or res.fun < best_v):
            best_p, best_v = res.x, float(res.fun)
    if best_p is None:
        return None, None
    return best_p, sign * best_v
