"""Section 3: the reference y_d(η) that makes the internal dynamics ISPS (eqs. 2, 5–14).

Steps of :func:`design_internal`:

1. gain k with F + gk Hurwitz (user-given and checked, LQR or pole placement);
2. sector constants c0, c1, c2 of (2) by an LP over a dense sample, then proved on
   the whole box (inflated until proved), Assumption 1's c1 < ‖g‖, β1 and β2 of (8);
3. P1, Q1 of (7) by an LMI (cvxpy + Clarabel) or from the Lyapunov equation for a
   user Q1; re-checked in floating point and exactly (rational arithmetic);
4. the admissible k_c from the corrected (13) beside the printed one, and the
   choice or check of k_c;
5. v(η) (9) and y_d(η) = kη + v(η) (5) as CasADi Functions;
6. the ISPS certificate of :mod:`nmpnn_design.section3.isps`.

Scale of P1.  Only κ = k_c/(‖g‖²(1 − β2σ_min(P1))) times P1 enters v(η), so the
printed k_c and its bound depend on the arbitrary scale of P1: minimising the
k_c bound over that scale drives σ_min(P1) to the hidden limit 1/β2 of (9),
where the factor 1/(1 − β2σ_min) is infinite.  The LMI therefore fixes the scale
by σ_max(P1) ≤ 1 (which also gives β2σ_min(P1) ≤ β2 < 1 under Assumption 1) and
chooses the *shape* of P1 to maximise λ_min(Q1), the k_c-independent decay
½λ_min(Q1) − β1σ_max(P1) of the corrected chain; in the scalar case this is the
same for every P1, and the correct bound becomes k_c > β1 − |F + gk| (β1 ≥ |F+gk|).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Mapping, Optional, Sequence, Union

import casadi as ca
import numpy as np
import scipy.linalg

from ..core import format as _format
from ..core.errors import AssumptionError, InputError, SolverError
from ..core.jsonable import dataclass_to_dict
from ..core.memo import Memo
from ..core.progress import Progress, Reporter
from ..core.sets import Box
from ..core.validate import finite_square_matrix
from ..core.verdict import Brief, Verdict, all_of, exceeds
from ..model.plant import check_stabilizability
from ..proofs.exact import fmpq_matrix, is_symmetric, prove_positive_definite
from .isps import (
    ISPSCertificate,
    admissible_kappa,
    certify_isps,
    chain_decays,
    closed_loop_expressions,
    inner_error_range,
    level_in_box,
)

if TYPE_CHECKING:
    from ..model.spec import DesignSpec

__all__ = ["LMI_MARGIN_P", "LMI_MARGIN_Q", "LQR_WEIGHTS_R", "SECTOR_INFLATIONS", "GainDesign", "design_gain",
           "choose_lqr_gain", "sector_betas",
           "SectorFit", "sector_margin_function", "sector_samples", "sector_lp", "sector_bump", "inflated", "prove_sector",
           "fit_sector",
           "LyapunovDesign", "design_lyapunov", "KcBound", "kc_bounds", "KcChoice", "choose_kc",
           "reference_functions", "y_d_function", "InternalDesign", "design_internal"]

#: Strictness margins of the LMI (7): P1 ⪰ δ_P I, Q1 ⪰ μ I with μ ≥ δ_Q.
LMI_MARGIN_P = 1e-6
LMI_MARGIN_Q = 1e-6
#: The family of ``k = "lqr"`` (:func:`choose_lqr_gain`): Q = I and these R, the plain R = 1 first.
LQR_WEIGHTS_R = (1.0, 10.0, 100.0, 1000.0, 0.1, 0.01)
#: Relative band of the k_c decisions (an end of the corrected (13)'s intervals, the sign of the tolerable
#: |e| relative to the z1 box): a k_c within it of a boundary is undecided (:func:`~nmpnn_design.core.verdict.exceeds`).
KC_BAND = 1e-9
#: Relative tolerance of the k_c = "auto" optimum: ``verify`` accepts a stored k_c whose tolerable |e| is
#: within it of the recomputed maximum (the maximiser of a flat t(κ) moves with the last bits of its inputs).
KC_OPTIMALITY_TOLERANCE = 1e-6
#: Inflations ρ tried when proving the sector bound: c ← (1+ρ)c + ρ·(1e-2 max‖Δη‖, 0, 0).
SECTOR_INFLATIONS = (0.0, 1e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0)


# -- 1. the gain k -------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True, repr=False)
class GainDesign(Brief):
    """k of eq. (5) with F + gk Hurwitz.

    ``method`` is ``"user"``, ``"lqr"`` (the CARE solution of scipy, K = R⁻¹gᵀX, with Q = I and weight
    ``lqr_R``, k = −K) or ``"place"`` (``control.place`` at ``poles``) -- how k was chosen,
    not a verdict method: a k that is not stabilizing raises :class:`AssumptionError`.
    """

    k: np.ndarray
    method: str
    poles: Optional[list]
    eigenvalues: np.ndarray
    hurwitz: bool
    reason: str
    lqr_R: Optional[float] = None

    _key_numbers = ("k", "eigenvalues")

    def _headline(self) -> str:
        return f"k by {self.method}, F + gk {'Hurwitz' if self.hurwitz else 'NOT Hurwitz'}"

    def to_dict(self) -> dict:
        return dataclass_to_dict(self)


def design_gain(F, g, k: Union[str, Sequence[float]] = "lqr", poles=None, *, lqr_R: float = 1.0) -> GainDesign:
    """Gain k with F + gk Hurwitz (Assumption 1 guarantees one exists).

    ``k = "lqr"`` is the LQR gain for Q = I and R = ``lqr_R`` (:func:`choose_lqr_gain` chooses
    R from :data:`LQR_WEIGHTS_R` for the Section 3 constraints).

    Raises
    ------
    AssumptionError
        (F, g) not stabilizable (parameter ``"F, g"``), or a user k that does not
        make F + gk Hurwitz (parameter ``"internal.k"``, eigenvalues in the message).
    InputError
        Wrong shapes or values of ``k`` / ``poles``.
    """
    F = np.atleast_2d(np.asarray(F, dtype=float))
    g = np.asarray(g, dtype=float).ravel()
    n = F.shape[0]
    if F.shape != (n, n) or g.shape != (n,) or not (np.all(np.isfinite(F)) and np.all(np.isfinite(g))):
        raise InputError(f"need finite F (n×n) and g (n,), got shapes {F.shape}, {g.shape}", "F, g")
    stab = check_stabilizability(F, g)
    if not stab.holds:
        raise AssumptionError(f"(F, g) is not stabilizable (Assumption 1): {stab.reason}", "F, g", stab)
    if isinstance(k, str):
        if k == "lqr":     # K = R⁻¹ gᵀX with X the stabilising solution of the CARE (scipy; no control import)
            X = scipy.linalg.solve_continuous_are(F, g.reshape(n, 1), np.eye(n), lqr_R * np.eye(1))
            gain, method, poles = -(g @ X) / lqr_R, "lqr", None
        elif k == "place":
            if poles is None:
                raise InputError("k = 'place' needs the closed-loop poles", "internal.poles")
            poles = [float(p) for p in np.ravel(poles)]
            if len(poles) != n or any(not p < 0 for p in poles):
                raise InputError(f"need {n} poles with negative real part, got {poles}", "internal.poles")
            import control

            try:
                K = control.place(F, g.reshape(n, 1), poles)
            except (ValueError, np.linalg.LinAlgError) as exc:
                raise AssumptionError(f"pole placement failed ({exc}); (F, g) must be controllable "
                                      "for 'place' — use 'lqr'", "internal.poles") from None
            gain, method = -np.asarray(K, float).ravel(), "place"
        else:
            raise InputError(f"must be a list of {n} numbers, 'lqr' or 'place', got {k!r}", "internal.k")
    else:
        gain = np.asarray(k, dtype=float).ravel()
        if gain.shape != (n,) or not np.all(np.isfinite(gain)):
            raise InputError(f"must be {n} finite numbers, got {k!r}", "internal.k")
        method, poles = "user", None
    eigs = np.linalg.eigvals(F + np.outer(g, gain))
    hurwitz = bool(np.all(eigs.real < 0))
    text = _format.eigenvalues(eigs)
    lqr_R = float(lqr_R) if method == "lqr" else None
    if not hurwitz:
        raise AssumptionError(f"k = {gain.tolist()} does not make F + gk Hurwitz: eigenvalues {text}",
                              "internal.k", GainDesign(k=gain, method=method, poles=poles,
                                                       eigenvalues=eigs, hurwitz=False, reason=""))
    return GainDesign(k=gain, method=method, poles=poles, eigenvalues=eigs, hurwitz=True, lqr_R=lqr_R,
                      reason=f"F + gk Hurwitz ({method}{'' if lqr_R is None else f', R = {lqr_R:g}'}): "
                             f"eigenvalues {text}")


# -- 2. sector fit -------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True, repr=False)
class SectorFit(Verdict):
    """Sector constants of (2): ‖Δη(z1, η)‖ ≤ c0 + c1|z1| + c2‖η‖ on ``box``.

    Verdict: ``holds`` is True when the bound is proved on the box *and* c1 < ‖g‖
    (Assumption 1), False when a counterexample to the bound remains or c1 ≥ ‖g‖
    with proved constants, None when the proof stayed undecided.

    Attributes
    ----------
    c0, c1, c2 : float
        The constants used downstream (the LP constants inflated until proved).
    c_lp : tuple
        The LP optimum on the sample.
    inflation : float
        ρ with c = (1+ρ)c_lp + ρ·(c0_bump, 0, 0).
    c0_bump : float
        Added to c0 per unit ρ (1 % of the sampled max ‖Δη‖; needed when Δη(0, 0) = 0
        and c0 = 0, where the bound is tight at the origin and cannot be proved strictly).
    proof_verdict : {"proved", "refuted", "undecided"}
        The interval proof of the accepted constants; ``"undecided"``: undecided at
        the largest inflation (constants of that inflation kept); ``"refuted"``: a
        counterexample remains (see ``reason`` and ``witness``).  The ISPS
        certificate does not rely on these constants: it is verified with the true Δη.
    method : {"proved", "sampled"}
        ``"proved"`` when the prover decided (proved or refuted), else ``"sampled"``.
    proof : dict or None
        The :class:`~nmpnn_design.proofs.prover.ProofResult` of the accepted constants.
    search_boxes : int
        Boxes evaluated by the proofs of every inflation tried (the work done; :func:`prove_sector`).
    assumption1 : bool
        c1 < ‖g‖ (Assumption 1).
    """

    c0: float
    c1: float
    c2: float
    c_lp: tuple
    objective: Any
    inflation: float
    c0_bump: float
    proof_verdict: str
    proof: Optional[dict]
    search_boxes: int
    n_samples: int
    sampled_max_norm: float
    box: dict
    g_norm: float
    assumption1: bool
    reason: str

    _key_numbers = ("c0", "c1", "c2", "g_norm", "inflation")

    @property
    def method(self) -> str:
        return "sampled" if self.proof_verdict == "undecided" else "proved"

    @property
    def holds(self) -> Optional[bool]:
        return {"proved": self.assumption1, "refuted": False}.get(self.proof_verdict)

    @property
    def witness(self) -> Optional[dict]:
        return (self.proof or {}).get("witness") if self.proof_verdict == "refuted" else None

    @property
    def c(self) -> tuple:
        return (self.c0, self.c1, self.c2)

    def _headline(self) -> str:
        return (f"‖Δη‖ ≤ {self.c0:.4g} + {self.c1:.4g}|z1| + {self.c2:.4g}‖η‖ {self.proof_verdict}, "
                f"c1 {'<' if self.assumption1 else '≥'} ‖g‖")


def sector_margin_function(plant, c) -> ca.Function:
    """The statement of the sector bound (2): ``c0 + c1|z1| + c2‖η‖ − ‖Δη(z1, η)‖ > 0``, as the
    Function the prover and the verifier both use (``(z1, η) -> margin``)."""
    z1, eta = plant.z[0], plant.eta
    norm_eta = ca.fabs(eta[0]) if plant.n_eta == 1 else ca.norm_2(eta)
    norm_delta = ca.fabs(plant.delta_eta[0]) if plant.n_eta == 1 else ca.norm_2(plant.delta_eta)
    margin = c[0] + c[1] * ca.fabs(z1) + c[2] * norm_eta - norm_delta
    return ca.Function("sector_margin", [z1, eta], [margin], ["z1", "eta"], ["margin"])


def _objective_weights(objective, samples_abs_z1, samples_norm_eta) -> list:
    """List of weight vectors for (c0, c1, c2), minimised lexicographically."""
    mean = np.array([1.0, samples_abs_z1.mean(), samples_norm_eta.mean()])
    names = ("c0", "c1", "c2")
    if isinstance(objective, str):
        if objective == "mean":
            return [mean]
        raise InputError(f"unknown objective {objective!r}; use 'mean', a dict of weights "
                         "or a list of names for lexicographic order", "objective")
    if isinstance(objective, Mapping):
        bad = set(objective) - set(names)
        if bad:
            raise InputError(f"weights only for c0, c1, c2, got {sorted(bad)}", "objective")
        w = np.array([float(objective.get(n, 0.0)) for n in names])
        if np.any(w < 0) or not np.any(w > 0) or not np.all(np.isfinite(w)):
            raise InputError(f"weights must be finite, ≥ 0 and not all 0, got {w.tolist()}", "objective")
        return [w, mean]
    order = list(objective)
    if not order or any(n not in names for n in order) or len(set(order)) != len(order):
        raise InputError(f"lexicographic order must list distinct names of {names}, got {order}",
                         "objective")
    return [np.eye(3)[names.index(n)] for n in order] + [mean]


def sector_samples(plant, z1_range: tuple, eta_box: Box, *, n_random: int = 20000,
                   seed: int = 0) -> tuple:
    """The deterministic sample of the sector LP: ``(box, points, ‖Δη‖ at the points)``.

    A tensor grid of z1-range × Ω_η (containing 0 on every axis), the corners and
    ``n_random`` seeded random points.  Shared with the certificate verifier, which
    re-checks on the same points that c0 is the tightest constant for the stored c1, c2.
    """
    lo, hi = (float(v) for v in z1_range)
    box = Box(("z1",), np.array([lo]), np.array([hi])).product(eta_box)
    per_axis = max(3, min(81, int(40000 ** (1.0 / box.dim))))
    points = np.vstack([box.grid(per_axis), box.corners(), box.sample(n_random, seed)])
    norm_fn = ca.Function("norm_delta", [ca.vertcat(plant.z[0], plant.eta)], [ca.norm_2(plant.delta_eta)])
    norms = np.array(norm_fn.map(points.shape[0])(points.T)).ravel()
    if not np.all(np.isfinite(norms)):
        i = int(np.flatnonzero(~np.isfinite(norms))[0])
        raise InputError(f"Δη is not finite at {dict(zip(box.names, points[i]))}", "plant.delta_eta")
    return box, points, norms


def sector_bump(norms) -> float:
    """Amount added to c0 per unit inflation: 1 % of the sampled max ‖Δη‖ (1e-6 if Δη ≡ 0)."""
    return 1e-2 * float(np.max(norms)) if np.max(norms) > 0 else 1e-6


def sector_lp(plant, z1_range: tuple, eta_box: Box, *, objective="mean", n_random: int = 20000,
              seed: int = 0) -> tuple:
    """The LP of :func:`fit_sector` alone (deterministic, no proof): ``(box, points, norms, c_lp)``,
    c_lp the LP optimum with c0 lifted until every sample holds in floating point."""
    import cvxpy as cp

    box, points, norms = sector_samples(plant, z1_range, eta_box, n_random=n_random, seed=seed)
    abs_z1 = np.abs(points[:, 0])
    norm_eta = np.linalg.norm(points[:, 1:], axis=1)
    X = np.column_stack([np.ones(len(points)), abs_z1, norm_eta])
    c = cp.Variable(3, nonneg=True)
    fixed = []
    for w in _objective_weights(objective, abs_z1, norm_eta):
        prob = cp.Problem(cp.Minimize(w @ c), [X @ c >= norms] + fixed)
        try:
            prob.solve(solver=cp.CLARABEL)
        except cp.SolverError as exc:
            raise SolverError(f"Clarabel failed on the sector LP: {exc}", "objective") from None
        if prob.status != cp.OPTIMAL:
            raise SolverError(f"sector LP status {prob.status!r} (not optimal)", "objective")
        opt = float(prob.value)
        fixed = fixed + [w @ c <= opt + 1e-9 * (1 + abs(opt))]
    c_lp = np.maximum(np.asarray(c.value, float), 0.0)
    # the LP optimum is feasible to solver tolerance: lift c0 until every sample holds in floats
    c_lp[0] += max(0.0, float(np.max(norms - X @ c_lp)))
    return box, points, norms, c_lp


def inflated(c_lp, bump: float, rho: float) -> np.ndarray:
    """The sector constants (c0, c1, c2) = (1 + ρ) c_lp + ρ (bump, 0, 0) of inflation ρ (:data:`SECTOR_INFLATIONS`)."""
    return (1 + rho) * np.asarray(c_lp, float) + rho * np.array([bump, 0.0, 0.0])


def prove_sector(plant, c_lp, bump: float, box: Box, *, max_boxes: Optional[int] = None) -> tuple:
    """The proof of (2) for the LP constants ``c_lp``, inflated by :data:`SECTOR_INFLATIONS` until proved:
    ``(proof, rho, c, n_boxes)`` of the first inflation ρ whose c = (1 + ρ) c_lp + ρ (bump, 0, 0) is proved, else
    of the largest, with the boxes evaluated by all the proofs tried (the work done).  Each proof has the budget
    ``max_boxes`` (default :data:`~nmpnn_design.proofs.prover.PROOF_BOXES`), so the search and its outcome are the same on
    every machine (``verify`` re-runs it for an undecided claim)."""
    from ..proofs.prover import PROOF_BOXES, prove

    n_boxes = 0
    for rho in SECTOR_INFLATIONS:
        c = inflated(c_lp, bump, rho)
        proof = prove(sector_margin_function(plant, c), box, ">", 0.0,
                      max_boxes=PROOF_BOXES if max_boxes is None else max_boxes)
        n_boxes += proof.n_boxes
        if proof.holds:
            break
    return proof, rho, c, n_boxes


def fit_sector(plant, z1_range: tuple, eta_box: Box, *, objective="mean", n_random: int = 20000,
               seed: int = 0, max_boxes: Optional[int] = None) -> SectorFit:
    """Fit and prove the conic sector bound (2) on z1_range × eta_box.

    LP (cvxpy + Clarabel) over a tensor grid (containing 0 on every axis), the
    corners and ``n_random`` random points: c ≥ 0, c0 + c1|z1_i| + c2‖η_i‖ ≥
    ‖Δη(z1_i, η_i)‖, minimising the objective:

    * ``"mean"`` (default): the sample mean of the bound (tightest on average);
    * a dict of weights on ``c0``, ``c1``, ``c2``;
    * a list of names, e.g. ``["c1", "c2"]``: lexicographic (min c1, then c2 …);

    ties are broken by ``"mean"``.  Then c0 + c1|z1| + c2‖η‖ − ‖Δη‖ > 0 is proved by
    :func:`~nmpnn_design.proofs.prover.prove` on the whole box, inflating by
    :data:`SECTOR_INFLATIONS` until proved (:func:`prove_sector`, ``max_boxes`` per proof).
    """
    box, points, norms, c_lp = sector_lp(plant, z1_range, eta_box, objective=objective, n_random=n_random,
                                         seed=seed)
    g_norm = float(np.linalg.norm(plant.g))
    bump = sector_bump(norms)
    proof, rho, cc, n_boxes = prove_sector(plant, c_lp, bump, box, max_boxes=max_boxes)
    method = {True: "proved", False: "refuted", None: "sampled"}[proof.holds]
    proof_verdict = {True: "proved", False: "refuted", None: "undecided"}[proof.holds]
    a1 = bool(cc[1] < g_norm)
    reason = (f"‖Δη‖ ≤ {cc[0]:.6g} + {cc[1]:.6g}|z1| + {cc[2]:.6g}‖η‖ {method} on {box.to_dict()}"
              f" (LP on {len(points)} points, inflation ρ = {rho:g}); "
              + (f"c1 = {cc[1]:.6g} < ‖g‖ = {g_norm:.6g} (Assumption 1)" if a1 else
                 f"c1 = {cc[1]:.6g} ≥ ‖g‖ = {g_norm:.6g}: Assumption 1 fails"))
    if not proof.holds:
        reason += (f"; not proved even at the largest inflation ({n_boxes} boxes evaluated over "
                   f"{len(SECTOR_INFLATIONS)} inflations): {proof.reason}")
    return SectorFit(c0=float(cc[0]), c1=float(cc[1]), c2=float(cc[2]), c_lp=tuple(map(float, c_lp)),
                     objective=objective if isinstance(objective, str) else
                     dict(objective) if isinstance(objective, Mapping) else list(objective),
                     inflation=float(rho), c0_bump=bump, proof_verdict=proof_verdict,
                     proof=proof.to_dict(), search_boxes=n_boxes, n_samples=len(points),
                     sampled_max_norm=float(norms.max()),
                     box=box.to_dict(), g_norm=g_norm, assumption1=a1, reason=reason)


# -- 3. P1 and Q1 --------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True, repr=False)
class LyapunovDesign(Verdict):
    """P1, Q1 of eq. (7): (F+gk)ᵀP1 + P1(F+gk) = −Q1, P1 ≻ 0, Q1 ≻ 0.

    Attributes
    ----------
    holds : bool
        True only for solver status ``optimal`` *and* every re-check passing.
    method : {"exact", "numeric"}
        ``"exact"`` when the returned matrices were checked in exact rational
        arithmetic, ``"numeric"`` when the solver (or the Hurwitz test of F + gk)
        already said no.
    construction : {"lmi", "lyapunov"}
        How P1 was obtained (the LMI or the Lyapunov equation for a user Q1).
    status : str
        cvxpy status (``"lmi"``) or ``"solved"`` (``"lyapunov"``).
    residual : float
        ‖AᵀP1 + P1A + Q1‖_F / max(1, ‖Q1‖_F) with the returned matrices.
    eig_P1, eig_Q1 : ndarray
    exact_pd : bool
        P1 ≻ 0 and Q1 = −(AᵀP1 + P1A) ≻ 0 decided in exact rational arithmetic
        for the stored float matrices (LDLᵀ pivots, :mod:`nmpnn_design.proofs.exact`);
        ``min_pivot_P1``, ``min_pivot_Q1`` the smallest pivots.
    hidden_condition : bool
        β2 σ_min(P1) < 1, needed for the factor of (9) to be positive.
    """

    holds: bool
    method: str
    construction: str
    status: str
    P1: Optional[np.ndarray]
    Q1: Optional[np.ndarray]
    residual: Optional[float]
    eig_P1: Optional[np.ndarray]
    eig_Q1: Optional[np.ndarray]
    exact_pd: bool
    min_pivot_P1: Optional[float]
    min_pivot_Q1: Optional[float]
    sigma_min: Optional[float]
    sigma_max: Optional[float]
    hidden_condition: bool
    reason: str

    _key_numbers = ("sigma_min", "sigma_max", "residual", "min_pivot_Q1")

    @property
    def witness(self) -> None:
        return None

    def to_dict(self) -> dict:
        return dataclass_to_dict(self) | {"feasible": self.holds} | self.protocol_dict()


def _infeasible_lyapunov(construction: str, status: str, reason: str) -> LyapunovDesign:
    return LyapunovDesign(holds=False, method="numeric", construction=construction, status=status,
                          P1=None, Q1=None, residual=None, eig_P1=None, eig_Q1=None, exact_pd=False,
                          min_pivot_P1=None, min_pivot_Q1=None, sigma_min=None, sigma_max=None,
                          hidden_condition=False, reason=reason)


def _checked_lyapunov(A, P1, Q1, method, status, beta2) -> LyapunovDesign:
    P1 = 0.5 * (P1 + P1.T)
    Q1 = 0.5 * (Q1 + Q1.T)
    residual = float(np.linalg.norm(A.T @ P1 + P1 @ A + Q1) / max(1.0, np.linalg.norm(Q1)))
    eig_p, eig_q = np.linalg.eigvalsh(P1), np.linalg.eigvalsh(Q1)
    Aq, Pq = fmpq_matrix(np.asarray(A, float)), fmpq_matrix(P1)
    q_exact = -(Aq.transpose() * Pq + Pq * Aq)          # −(AᵀP1 + P1A), exact
    p_ok, p_piv, _ = prove_positive_definite(Pq)
    q_ok, q_piv, _ = prove_positive_definite(q_exact)
    exact = is_symmetric(Pq) and p_ok and q_ok
    s_min, s_max = float(eig_p.min()), float(eig_p.max())
    hidden = bool(beta2 * s_min < 1)
    problems = []
    if residual > 1e-8:
        problems.append(f"Lyapunov residual {residual:.3g} > 1e-8")
    if eig_p.min() <= 0:
        problems.append(f"P1 not positive definite (λ_min = {eig_p.min():.3g})")
    if eig_q.min() <= 0:
        problems.append(f"Q1 not positive definite (λ_min = {eig_q.min():.3g})")
    if not exact:
        problems.append("exact rational check of P1 ≻ 0, Q1 ≻ 0 failed")
    if not hidden:
        problems.append(f"hidden condition of (9) fails: β2 σ_min(P1) = {beta2 * s_min:.4g} ≥ 1")
    feasible = not problems
    reason = ("P1 ≻ 0, Q1 ≻ 0 (floating point and exact), residual "
              f"{residual:.2e}, λ(P1) ∈ [{s_min:.6g}, {s_max:.6g}], λ_min(Q1) = {eig_q.min():.6g}, "
              f"β2σ_min(P1) = {beta2 * s_min:.4g} < 1") if feasible else "; ".join(problems)
    return LyapunovDesign(holds=feasible, method="exact", construction=method, status=status, P1=P1,
                          Q1=Q1, residual=residual, eig_P1=eig_p, eig_Q1=eig_q, exact_pd=exact,
                          min_pivot_P1=p_piv, min_pivot_Q1=q_piv, sigma_min=s_min, sigma_max=s_max,
                          hidden_condition=hidden, reason=reason)


def design_lyapunov(A, *, Q1=None, beta2: float = 0.0,
                    solver_options: Optional[dict] = None) -> LyapunovDesign:
    """P1 and Q1 of eq. (7) for A = F + gk.

    With ``Q1`` given: P1 from the Lyapunov equation (``scipy.linalg.solve_continuous_lyapunov``).
    Otherwise the LMI (cvxpy + Clarabel)::

        maximise μ  s.t.  AᵀP1 + P1A + Q1 = 0,  Q1 ⪰ μI,  μ ≥ δ_Q,  δ_P I ⪯ P1 ⪯ I

    (scale fixed by σ_max(P1) ≤ 1, see the module docstring).  Any status other
    than ``optimal`` gives ``feasible=False``; the returned matrices are re-checked.
    """
    A = np.atleast_2d(np.asarray(A, float))
    n = A.shape[0]
    if Q1 is not None:
        Q1 = finite_square_matrix(Q1, n, "internal.Q1")
        if not np.allclose(Q1, Q1.T, rtol=0, atol=1e-12 * max(1.0, np.abs(Q1).max())):
            raise InputError("must be symmetric", "internal.Q1")
        if np.linalg.eigvalsh(0.5 * (Q1 + Q1.T)).min() <= 0:
            raise InputError(f"must be positive definite, eigenvalues {np.linalg.eigvalsh(Q1).tolist()}",
                             "internal.Q1")
        if np.any(np.linalg.eigvals(A).real >= 0):
            return _infeasible_lyapunov("lyapunov", "not Hurwitz",
                                        "F + gk is not Hurwitz: (7) has no P1 ≻ 0")
        P1 = scipy.linalg.solve_continuous_lyapunov(A.T, -Q1)
        return _checked_lyapunov(A, P1, Q1, "lyapunov", "solved", beta2)
    import cvxpy as cp

    P = cp.Variable((n, n), symmetric=True)
    Q = cp.Variable((n, n), symmetric=True)
    mu = cp.Variable()
    eye = np.eye(n)
    cons = [A.T @ P + P @ A + Q == 0, Q >> mu * eye, mu >= LMI_MARGIN_Q,
            P >> LMI_MARGIN_P * eye, P << eye]
    prob = cp.Problem(cp.Maximize(mu), cons)
    try:
        prob.solve(solver=cp.CLARABEL, **(solver_options or {}))
    except cp.SolverError as exc:
        raise SolverError(f"Clarabel could not solve the LMI (7): {exc}", "internal.Q1") from None
    if prob.status != cp.OPTIMAL:
        return _infeasible_lyapunov("lmi", str(prob.status),
                                    f"LMI (7) solver status {prob.status!r}: not feasible"
                                    + (" (F + gk not Hurwitz?)" if "infeasible" in str(prob.status) else ""))
    design = _checked_lyapunov(A, np.asarray(P.value, float), np.asarray(Q.value, float), "lmi",
                               str(prob.status), beta2)
    if not design.holds:
        return design
    # downstream numbers use Q1 := −(AᵀP1 + P1A) as defined by (7), from the stored P1
    P1 = design.P1
    return _checked_lyapunov(A, P1, -(A.T @ P1 + P1 @ A), "lmi", str(prob.status), beta2)


# -- 4. k_c --------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True, repr=False)
class KcBound(Verdict):
    """Admissible k_c: the corrected (13) beside the printed one.

    Verdict: ``holds`` is True when the corrected (13) admits some k_c (``intervals``
    non-empty); ``method`` "numeric" (generalised eigenvalues in floating point).

    Attributes
    ----------
    intervals : list of (lo, hi)
        Open k_c-intervals with m(κ) > 0 (corrected chain, :mod:`nmpnn_design.section3.isps`).
    lower : float or None
        Their infimum (the correct lower bound).
    paper_lower : float
        The printed (13): k_c > β1 + (2 − λ_min(Q1))/σ_min(P1).
    paper_condition_kc_gt_beta1 : float
        Theorem 1's k_c > β1.
    factor : float
        k_c = factor·κ, factor = ‖g‖²(1 − β2σ_min(P1)).
    scalar_closed_form : float or None
        dim η = 1: k_c > (β1 − |a|)(1 − β2p)/((1 − β2)p) if β1 ≥ |a|, else
        −(|a| − β1)(1 − β2p)/((1 + β2)p) (p = P1, a = F + gk).
    operating_interval : (lo, hi) or None
        Open k_c-interval on which y_d(η) stays inside the z1 range for every η in
        the η-box (else z1 = y_d − e leaves its operating set even for e = 0); None
        when empty.  Only k_c in both sets can get a non-vacuous ISPS certificate.
    """

    intervals: list
    lower: Optional[float]
    paper_lower: float
    paper_condition_kc_gt_beta1: float
    factor: float
    scalar_closed_form: Optional[float]
    operating_interval: Optional[tuple]
    reason: str

    _key_numbers = ("lower", "paper_lower", "factor")

    @property
    def holds(self) -> bool:
        return bool(self.intervals)

    @property
    def method(self) -> str:
        return "numeric"

    @property
    def witness(self) -> None:
        return None

    def admits(self, k_c: float) -> Optional[bool]:
        """Is ``k_c`` in the corrected (13)'s set?  Decided with the band :data:`KC_BAND` relative to each
        interval end (None: on an end, within the band)."""
        verdicts = [all_of(exceeds(k_c, lo, KC_BAND * max(1.0, abs(lo))),
                           exceeds(hi, k_c, KC_BAND * max(1.0, abs(hi)) if math.isfinite(hi) else 0.0))
                    for lo, hi in self.intervals]
        return True if True in verdicts else (None if None in verdicts else False)


def kc_bounds(A, P1, Q1, g, beta1: float, beta2: float, c1: float, *, k=None,
              eta_box: Optional[Box] = None, z1_range: Optional[tuple] = None) -> KcBound:
    """The admissible k_c of Theorem 1, corrected (13) and printed (13).

    With ``k``, ``eta_box`` and ``z1_range`` also the k_c-interval keeping
    y_d(Ω_η) inside the z1 range (``operating_interval``).
    """
    g = np.asarray(g, float).ravel()
    s_min = float(np.linalg.eigvalsh(P1).min())
    factor = float(g @ g) * (1.0 - beta2 * s_min)
    kappa = admissible_kappa(P1, Q1, g, beta1, c1)
    intervals = [(factor * lo, factor * hi) for lo, hi in kappa]
    lower = intervals[0][0] if intervals else None
    paper = beta1 + (2.0 - float(np.linalg.eigvalsh(Q1).min())) / s_min
    closed = None
    if len(g) == 1:
        p, a_abs = float(P1[0, 0]), -float(np.asarray(A).ravel()[0])
        closed = ((beta1 - a_abs) * (1 - beta2 * p) / ((1 - beta2) * p) if beta1 >= a_abs
                  else -(a_abs - beta1) * (1 - beta2 * p) / ((1 + beta2) * p))
    operating = None
    if k is not None and eta_box is not None and z1_range is not None:
        operating = _operating_interval(np.asarray(k, float).ravel(), np.asarray(P1) @ g, eta_box,
                                        z1_range, factor)
    reason = (f"corrected (13): k_c ∈ {_format.intervals(intervals)}; printed (13): k_c > {paper:.6g}; "
              f"Theorem 1 as printed: k_c > β1 = {beta1:.6g}") if intervals else \
        "corrected (13) admits no k_c (m(κ) ≤ 0 for every κ): ISPS cannot be shown by the chain"
    if k is not None and eta_box is not None and z1_range is not None:
        reason += ("; y_d(Ω_η) stays in the z1 range for k_c ∈ " + _format.intervals([operating])
                   if operating else "; y_d(Ω_η) leaves the z1 range for every k_c")
    return KcBound(intervals=intervals, lower=lower, paper_lower=paper,
                   paper_condition_kc_gt_beta1=beta1, factor=factor, scalar_closed_form=closed,
                   operating_interval=operating, reason=reason)


def _operating_interval(k, h, eta_box: Box, z1_range: tuple, factor: float) -> Optional[tuple]:
    """k_c with z1_lo < (k − κhᵀ)η < z1_hi at every corner of the η-box (linear in κ)."""
    lo_k, hi_k = -math.inf, math.inf
    z_lo, z_hi = z1_range
    for corner in eta_box.corners():
        alpha, beta = float(k @ corner), float(h @ corner)
        if beta == 0.0:
            if not z_lo < alpha < z_hi:
                return None
            continue
        ends = sorted(((alpha - z_hi) / beta, (alpha - z_lo) / beta))
        lo_k, hi_k = max(lo_k, ends[0]), min(hi_k, ends[1])
    if not lo_k < hi_k:
        return None
    return (factor * lo_k, factor * hi_k)


@dataclass(frozen=True, kw_only=True, repr=False)
class KcChoice(Verdict):
    """The k_c used: user-given (checked) or ``"auto"`` (chosen by a constrained optimisation).

    The feasible set of Theorem 1 (corrected) is

        K = {k_c : corrected (13) (m(κ) > 0), y_d(Ω_η) ⊂ z1 box, the chain tolerates some |e| > 0},

    with the chain's tolerable |e| at κ = k_c/factor

        t(κ) = min(E(κ), (m(κ)·r_box − D)/L),

    E(κ) the largest |e| keeping z1 = y_d(η) − e in the z1 box on Ω_η (positive exactly on the
    operating interval), r_box = sqrt(2ℓ_box/σ_max) the radius whose L1-level fits the η-box,
    D = c0σ_max, L = ‖P1g‖ + c1σ_max (corrected (11)–(12)).

    Verdict: ``holds`` -- k_c ∈ K (``method`` "numeric", eigenvalues
    in floating point; None when k_c lies within the band :data:`KC_BAND` of K's boundary).  ``"auto"`` maximises t over K; when K is empty it falls back to
    the maximiser of t over the corrected (13)'s set (:data:`FALLBACK_RULE`, so that y_d can still be built and
    simulated): ``source`` is then ``"fallback"``, ``holds`` is False and ``reason`` names the constraints that
    conflict and the rule.

    Attributes
    ----------
    tolerable_error : float or None
        t at the k_c used (≤ 0 when k_c ∉ K; None when m(κ) ≤ 0).
    predicted_tolerable_error : float or None
        The same when positive, else None.
    feasible_intervals : list of (lo, hi)
        corrected (13) ∩ operating interval (K ⊂ these pieces).
    """

    k_c: float
    kappa: float
    source: str
    holds: Optional[bool]
    tolerable_error: Optional[float]
    feasible_intervals: list
    reason: str

    _key_numbers = ("k_c", "kappa", "tolerable_error")

    @property
    def method(self) -> str:
        return "numeric"

    @property
    def predicted_tolerable_error(self) -> Optional[float]:
        t = self.tolerable_error
        return t if t is not None and t > 0 else None

    @property
    def witness(self) -> Optional[dict]:
        return None if self.holds else {"k_c": self.k_c}

    def to_dict(self) -> dict:
        return (dataclass_to_dict(self) | {"admissible": self.holds,
                                           "predicted_tolerable_error": self.predicted_tolerable_error}
                | self.protocol_dict())


def _feasible_pieces(bound: KcBound) -> list:
    """corrected (13) ∩ operating interval, as k_c-intervals."""
    op = bound.operating_interval
    if op is None:
        return []
    pieces = [(max(lo, op[0]), min(hi, op[1])) for lo, hi in bound.intervals]
    return [(lo, hi) for lo, hi in pieces if lo < hi]


def _conflict(bound: KcBound, pieces: list, best: float) -> str:
    """Which constraints of K conflict (K empty)."""
    i13 = f"corrected (13) needs k_c ∈ {_format.intervals(bound.intervals)}"
    op = bound.operating_interval
    if op is None:
        return f"{i13}; y_d(Ω_η) ⊂ z1 box holds for no k_c"
    op_text = f"y_d(Ω_η) ⊂ z1 box needs k_c ∈ {_format.intervals([op])}"
    if not pieces:
        return f"{i13}; {op_text}: disjoint"
    return (f"{i13}; {op_text}; on their intersection {_format.intervals(pieces)} the chain's tolerable |e| is "
            f"at most {best:.4g} ≤ 0 (its ultimate set (D + L|e|)/m does not fit in the η-box)")


def _maximise(values_at, pieces_kappa: list) -> tuple:
    """(max, argmax) of a function over open κ-intervals: a grid (linear on finite intervals, logarithmic
    towards an infinite end), then bounded Brent between the best grid point's neighbours; ``values_at``
    gives the function at every point of an array at once."""
    from scipy.optimize import minimize_scalar

    def fn(x):
        return values_at([x])[0]

    best = (-math.inf, None)
    for lo_k, hi_k in pieces_kappa:
        unit = max(abs(lo_k) if math.isfinite(lo_k) else 0.0, abs(hi_k) if math.isfinite(hi_k) else 0.0, 1.0)
        if math.isfinite(lo_k) and math.isfinite(hi_k):
            grid = np.linspace(lo_k, hi_k, 402)[1:-1]
        else:
            base = lo_k if math.isfinite(lo_k) else hi_k
            side = 1.0 if math.isfinite(lo_k) else -1.0
            grid = base + side * unit * np.logspace(-6, 4, 400)
        values = np.asarray(values_at(grid), float)
        i = int(np.argmax(values))
        lo_r, hi_r = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        res = minimize_scalar(lambda x: -fn(x), bounds=(min(lo_r, hi_r), max(lo_r, hi_r)),
                              method="bounded", options={"xatol": 1e-10 * unit})
        x, val = (float(res.x), -float(res.fun)) if -res.fun >= values[i] else (float(grid[i]), values[i])
        if val > best[0]:
            best = (val, x)
    return best


#: How ``k_c = "auto"`` picks the value it falls back to when the feasible set K is empty (:func:`choose_kc`).
FALLBACK_RULE = "the maximiser of the chain's tolerable |e| over the corrected (13)'s set"


def choose_kc(spec_kc, bound: KcBound, *, k, P1, Q1, g, beta1, c, eta_box, z1_range) -> KcChoice:
    """Check a user k_c, or choose one (``"auto"``), against the feasible set K of :class:`KcChoice`.

    ``"auto"`` maximises the chain's tolerable |e| t(κ) over the corrected (13)'s intervals
    (t ≤ 0 outside K, so its maximiser lies in K when K is not empty); when that search finds no
    t > 0 it also searches corrected (13) ∩ operating interval with a linear grid (K lies inside,
    and may be too narrow for the logarithmic grid of an unbounded interval).

    Raises
    ------
    AssumptionError
        ``"auto"`` and the corrected (13) admits no k_c at all (parameter ``"internal.k_c"``).
    """
    c0, c1, _ = c
    s_max, h = float(np.linalg.eigvalsh(P1).max()), P1 @ g
    D, L = c0 * s_max, float(np.linalg.norm(h)) + c1 * s_max
    r_box = math.sqrt(2 * level_in_box(P1, eta_box) / s_max)
    corners, k_vec = eta_box.corners(), np.asarray(k)

    def tolerable_at(kappas):
        """t(κ) at every κ of ``kappas``: the chain's decay m(κ) of all at once (:func:`chain_decays`)."""
        ms, _ = chain_decays(P1, Q1, g, beta1, c1, kappas)
        return [min(inner_error_range(k_vec - kappa * h, eta_box, z1_range, corners),
                    (m * r_box - D) / L) if m > 0 else -math.inf for kappa, m in zip(kappas, ms.tolist())]

    pieces = _feasible_pieces(bound)
    i13 = _format.intervals(bound.intervals) or "∅"
    if spec_kc == "auto":
        if not bound.intervals:
            raise AssumptionError(bound.reason, "internal.k_c")
        best, kappa = _maximise(tolerable_at, [(lo / bound.factor, hi / bound.factor) for lo, hi in bound.intervals])
        if not best > 0 and pieces:
            best_k, kappa_k = _maximise(tolerable_at, [(lo / bound.factor, hi / bound.factor) for lo, hi in pieces])
            if best_k > best:
                best, kappa = best_k, kappa_k
        k_c, source = kappa * bound.factor, "auto"
    else:
        k_c, source = float(spec_kc), "user"
        kappa = k_c / bound.factor
        best = tolerable_at([kappa])[0]
    admits = bound.admits(k_c)
    op = bound.operating_interval
    in_op = op is not None and op[0] < k_c < op[1]
    # t > 0 decided with a band relative to the z1 box (the scale of the tolerable |e|)
    holds = all_of(admits, exceeds(best, 0.0, KC_BAND * 0.5 * (z1_range[1] - z1_range[0])))
    tol = best if math.isfinite(best) else None
    feasible = (f"K = corrected (13) {i13} ∩ y_d(Ω_η) ⊂ z1 box "
                f"{_format.intervals([op]) if op else '∅'} ∩ {{tolerable |e| > 0}}")
    if holds is None:
        reason = (f"undecided: k_c = {k_c:.6g} lies on the edge of the feasible set {feasible} within the relative "
                  f"band {KC_BAND:g} (tolerable |e| = {best:.4g})")
    elif source == "auto" and holds:
        reason = f"k_c = {k_c:.6g} maximises the chain's tolerable |e| ({best:.4g}) over the feasible set {feasible}"
    elif source == "auto":
        source = "fallback"
        reason = (f"no k_c satisfies every constraint: {_conflict(bound, pieces, best)}; k_c = {k_c:.6g} is a "
                  f"FALLBACK (rule: {FALLBACK_RULE}; tolerable |e| = {best:.4g}), used for y_d so that the design "
                  "can be studied, but the Section 3 constraints do not hold")
    elif holds:
        reason = f"k_c = {k_c:.6g} is in the feasible set {feasible} (tolerable |e| = {best:.4g})"
    else:
        failed = ([] if admits else [f"corrected (13) needs k_c ∈ {i13}"]) + \
            ([] if in_op else [f"y_d(Ω_η) leaves the z1 box (needs k_c ∈ {_format.intervals([op]) if op else '∅'})"]) + \
            ([] if best > 0 or not (admits and in_op) else
             [f"the chain's tolerable |e| is {best:.4g} ≤ 0 (its ultimate set does not fit in the η-box)"])
        reason = f"k_c = {k_c:.6g} is NOT admissible: " + "; ".join(failed)
    return KcChoice(k_c=k_c, kappa=kappa, source=source, holds=holds, tolerable_error=tol,
                    feasible_intervals=pieces, reason=reason)


# -- 5. v and y_d --------------------------------------------------------------------
def reference_functions(eta, k, P1, g, kappa: float) -> tuple:
    """v(η) = −κ gᵀP1η (9) and y_d(η) = kη + v(η) (5) as named CasADi Functions.

    Parameters
    ----------
    eta : casadi.SX (n×1)
        The internal-state symbol (``plant.eta``).
    """
    h = np.asarray(P1, float) @ np.asarray(g, float).ravel()
    v = -kappa * ca.mtimes(ca.DM(h).T, eta)
    return (ca.Function("v", [eta], [v], ["eta"], ["v"]),
            y_d_function(eta, np.asarray(k, float).ravel() - kappa * h))


def y_d_function(eta, gain) -> ca.Function:
    """y_d(η) = gain·η as the named CasADi Function ``y_d(eta) -> y_d`` (one construction for the
    design and for ``verify``, which rebuilds the closed loop from a stored gain)."""
    return ca.Function("y_d", [eta], [ca.mtimes(ca.DM(np.asarray(gain, float).ravel()).T, eta)],
                       ["eta"], ["y_d"])


# -- the whole of Section 3 ----------------------------------------------------------
@dataclass(frozen=True, kw_only=True, repr=False)
class InternalDesign(Brief):
    """Result of :func:`design_internal` (Section 3).

    Attributes
    ----------
    reference_function : casadi.Function
        ``y_d(eta) -> y_d`` (eq. 5), consumed by the controller.
    v_function : casadi.Function
        ``v(eta) -> v`` (eq. 9).
    closed_loop_function : casadi.Function
        ``eta_dot(eta, e) -> eta_dot``: (6) with the true Δη and z1 = y_d(η) − e.
    k, P1, Q1 : ndarray
    k_c, kappa : float
        k_c used and κ = k_c/(‖g‖²(1 − β2σ_min(P1))) (v = −κ gᵀP1η).
    kc_bound : KcBound
    kc_choice : KcChoice
    sector : SectorFit
    beta1, beta2 : float
        Eq. (8).
    isps : ISPSCertificate or None
    """

    k: np.ndarray
    g: np.ndarray
    P1: np.ndarray
    Q1: np.ndarray
    k_c: float
    kappa: float
    beta1: float
    beta2: float
    gain: GainDesign
    sector: SectorFit
    lyapunov: LyapunovDesign
    kc_bound: KcBound
    kc_choice: KcChoice
    isps: Optional[ISPSCertificate]
    reference_function: Any = field(repr=False)
    v_function: Any = field(repr=False)
    closed_loop_function: Any = field(repr=False)

    _key_numbers = ("k_c", "kappa", "beta1", "beta2", "kc_lower_bound")

    def _headline(self) -> str:
        isps = "no ISPS certificate" if self.isps is None else f"ISPS {self.isps.verdict_word}"
        return f"y_d(η) = {_format.value(self.y_d_gain)}·η, {isps}"

    @property
    def kc_lower_bound(self) -> Optional[float]:
        """Correct lower bound of k_c (corrected (13))."""
        return self.kc_bound.lower

    @property
    def kc_lower_bound_paper(self) -> float:
        """The printed (13)'s lower bound."""
        return self.kc_bound.paper_lower

    @property
    def sector_constants(self) -> tuple:
        return self.sector.c

    @property
    def y_d_gain(self) -> np.ndarray:
        """y_d(η) = y_d_gain · η (linear)."""
        return self.k - self.kappa * (self.P1 @ self.g)

    def to_dict(self) -> dict:
        d = dataclass_to_dict(self, exclude=("reference_function", "v_function", "closed_loop_function"))
        d["reference_expression"] = str(self.reference_function(ca.SX.sym("eta", self.P1.shape[0])))
        return d


def sector_betas(c, k, g) -> tuple:
    """β1 = c2 + c1‖k‖ and β2 = c1/‖g‖ of (8)."""
    return (float(c[2] + c[1] * np.linalg.norm(k)), float(c[1] / np.linalg.norm(g)))


def _section3_for_gain(plant, k, c, eta_box: Box, z1_range: tuple, Q1, k_c) -> tuple:
    """(LMI (7), corrected (13) bound, k_c choice) for the gain k and proved sector constants c;
    the bound and the choice are None when (7) has no solution."""
    A = plant.F + np.outer(plant.g, k)
    beta1, beta2 = sector_betas(c, k, plant.g)
    lyap = design_lyapunov(A, Q1=Q1, beta2=beta2)
    if not lyap.holds:
        return lyap, None, None
    bound = kc_bounds(A, lyap.P1, lyap.Q1, plant.g, beta1, beta2, c[1], k=k, eta_box=eta_box, z1_range=z1_range)
    choice = choose_kc(k_c, bound, k=k, P1=lyap.P1, Q1=lyap.Q1, g=plant.g, beta1=beta1, c=c, eta_box=eta_box,
                       z1_range=z1_range)
    return lyap, bound, choice


def choose_lqr_gain(plant, c, eta_box: Box, z1_range: tuple, *, Q1=None) -> GainDesign:
    """``k = "lqr"`` as a constrained choice over the family Q = I, R ∈ :data:`LQR_WEIGHTS_R`.

    For each R: the LQR gain, the LMI (7) (or the Lyapunov equation for a user ``Q1``), the
    corrected (13) and the automatic k_c (:func:`choose_kc`); the gain whose k_c lies in the feasible
    set K with the largest tolerable |e| wins (ties: the earlier R, the plain R = 1 first).  When no R
    gives a non-empty K the plain LQR gain (R = 1) is returned, with the family's outcome in
    ``reason``.  The sector constants ``c`` do not depend on k (fitted once); each candidate costs an
    LMI and a k_c search (about 0.1 s).  The choice ranks by the automatic k_c even when the spec
    gives k_c: it asks whether the Section 3 constraints can hold for this k at all.
    """
    tried, best = [], None
    for R in LQR_WEIGHTS_R:
        gain = design_gain(plant.F, plant.g, "lqr", lqr_R=R)
        try:
            lyap, _, choice = _section3_for_gain(plant, gain.k, c, eta_box, z1_range, Q1, "auto")
        except AssumptionError as exc:
            tried.append(f"R = {R:g}: {exc}")
            continue
        if choice is None:
            tried.append(f"R = {R:g}: (7) {lyap.reason}")
            continue
        tol = choice.tolerable_error
        tried.append(f"R = {R:g}: tolerable |e| {'n/a' if tol is None else f'{tol:.4g}'}")
        if choice.holds and (best is None or tol > best[0]):
            best = (tol, gain)
    family = f"LQR family Q = I, R ∈ {list(LQR_WEIGHTS_R)} ({'; '.join(tried)})"
    if best is None:
        plain = design_gain(plant.F, plant.g, "lqr")
        return dataclasses.replace(plain, reason=f"{plain.reason}; no R of the {family} gives a feasible k_c: the "
                                                 "plain LQR gain (R = 1) is used")
    tol, gain = best
    return dataclasses.replace(gain, reason=f"{gain.reason}; chosen for the largest tolerable |e| ({tol:.4g}) "
                                            f"over the {family}")


def design_internal(spec: DesignSpec, *, e_range: Optional[tuple] = None, sector_objective: str = "mean",
                    proof_boxes: Optional[int] = None, certify: bool = True, n_random: int = 20000,
                    seed: int = 0, progress: Progress = None,
                    memo: Optional[Memo] = None) -> InternalDesign:
    """Design and verify Section 3 for a :class:`~nmpnn_design.model.spec.DesignSpec`.

    Parameters
    ----------
    spec : DesignSpec
        Uses ``spec.plant``, ``spec.sets.z`` (z1 range), ``spec.sets.eta`` and
        ``spec.internal`` (k, poles, Q1, k_c).  ``k = "lqr"`` is chosen by
        :func:`choose_lqr_gain`, ``k_c = "auto"`` by :func:`choose_kc`.
    e_range : (lo, hi), optional
        e-interval of the ISPS certificate (default: from the z1 box, see
        :func:`nmpnn_design.section3.isps.certify_isps`).
    sector_objective : see :func:`fit_sector`.
    proof_boxes : int, optional
        Budget of each branch-and-bound proof, in box evaluations (default
        :data:`~nmpnn_design.proofs.prover.PROOF_BOXES`; a count, not seconds: the design is the same on every machine).
    certify : bool
        Build the ISPS certificate (slowest step).
    n_random, seed : int
        Seeded random points added to the deterministic grids of the sector LP and the ISPS samples.
    progress : None, bool or callable, optional
        Told each step as ``progress("Section 3: step", fraction done, 1)`` (:mod:`nmpnn_design.core.progress`).
    memo : Memo, optional
        Where the sector fit (2) is kept by plant and box (:class:`~nmpnn_design.core.memo.Memo`): the designs of
        one tune search share it.  Default: a fresh one (nothing shared).

    Raises
    ------
    AssumptionError
        (F, g) not stabilizable, user k not stabilizing, c1 ≥ ‖g‖ (``plant.delta_eta``),
        the LMI infeasible or its re-check failing (``internal.Q1``), no admissible
        k_c for ``"auto"`` (``internal.k_c``).  A k_c outside the feasible set is a verdict
        (``kc_choice.holds``), not an error.
    """
    reporter = Reporter(progress)

    def report(stage, fraction):
        reporter(stage, fraction, 1.0)

    plant = spec.plant
    internal = spec.internal
    gain = design_gain(plant.F, plant.g, internal.k, internal.poles)
    z1_range = spec.sets.z.range_of("z1")
    report("Section 3: sector bound (2)", 0.0)
    eta_box = spec.sets.eta
    memo = Memo() if memo is None else memo     # the sector depends on Δη and the box only: one proof for many designs
    sector = memo(("fit_sector", str(plant.delta_eta), plant.g.tobytes(), z1_range, eta_box.lower.tobytes(),
                       eta_box.upper.tobytes(), repr(sector_objective), proof_boxes, n_random, seed),
                      lambda: fit_sector(plant, z1_range, eta_box, objective=sector_objective,
                                         max_boxes=proof_boxes, n_random=n_random, seed=seed))
    if not sector.assumption1:
        raise AssumptionError(sector.reason, "plant.delta_eta", sector)
    if internal.k == "lqr":
        report("Section 3: LQR family for k", 0.1)
        gain = choose_lqr_gain(plant, sector.c, spec.sets.eta, z1_range, Q1=internal.Q1)
    report("Section 3: LMI (7) and k_c", 0.15)
    beta1, beta2 = sector_betas(sector.c, gain.k, plant.g)
    lyap, bound, choice = _section3_for_gain(plant, gain.k, sector.c, spec.sets.eta, z1_range, internal.Q1,
                                             internal.k_c)
    if not lyap.holds:
        raise AssumptionError(f"eq. (7): {lyap.reason}", "internal.Q1", lyap)
    P1, Q1 = lyap.P1, lyap.Q1
    v_fn, yd_fn = reference_functions(plant.eta, gain.k, P1, plant.g, choice.kappa)
    eta, e, eta_dot, _ = closed_loop_expressions(plant, gain.k, P1, choice.kappa)
    cl_fn = ca.Function("eta_dot", [eta, e], [eta_dot], ["eta", "e"], ["eta_dot"])
    cert = None
    if certify:
        cert = certify_isps(plant, k=gain.k, P1=P1, Q1=Q1, kappa=choice.kappa, k_c=choice.k_c,
                            c=sector.c, beta1=beta1, eta_box=spec.sets.eta, z1_range=z1_range,
                            e_range=e_range, max_boxes=proof_boxes, n_random=n_random, seed=seed,
                            progress=reporter.part("Section 3: ", 0.2, 0.8))
    report("Section 3: done", 1.0)
    return InternalDesign(k=gain.k, g=plant.g.copy(), P1=P1, Q1=Q1, k_c=choice.k_c, kappa=choice.kappa,
                          beta1=beta1, beta2=beta2, gain=gain, sector=sector, lyapunov=lyap,
                          kc_bound=bound, kc_choice=choice, isps=cert, reference_function=yd_fn,
                          v_function=v_fn, closed_loop_function=cl_fn)
