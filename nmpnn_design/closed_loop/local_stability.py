"""Local stability of the sampled-data closed loop, decided from its one-period map.

The toolbox's own claim about the closed loop (``docs/local-stability.md`` has the reasoning):
plant (1) + the controller Function with the delay line at Td, in the simulator's feedthrough
mode, for one law [a_ad, a_R] of eq. (18).  The state of the loop at the sample instants is
S = [x; xc; taps] and one sample interval is the map S_{k+1} = Φ(S_k)
(:attr:`Simulator.interval_function <nmpnn_design.closed_loop.simulate.Simulator.interval_function>`).

1. **Equilibrium**, found, not assumed: an equilibrium of the held-tap vector field with
   every y tap = y*, every u tap = u* and u* = controller(..) is a fixed point of Φ.  It is
   solved from these algebraic equations (:mod:`nmpnn_design.closed_loop.equilibrium`): scaled
   Gauss–Newton from the spec's nominal start (plant at 0, xc from
   ``ClosedLoop.initial_controller_state``), the states the law keeps constant and φ pinned, then a
   Newton polish, accepted by a residual scaled by the size of each equation's terms.  φ is
   analysed at φ0, on the reachable side of the kink of |φ| when φ0 = 0.  Φ(S*) − S* is then
   evaluated with the simulator's own map and reported.  When no root is accepted and a plant box
   is given, the rootfinder is run from its centre and corners and the landscape reported.
2. **M = ∂Φ/∂S at S\\***, by CasADi AD through the integrator (forward sensitivities), and
   independently from the held-tap linearisation: ẋ = A δX + B δtaps over [0, Td] is exact at
   an equilibrium, so [[E, Γ], [0, I]] = expm([[A, B], [0, 0]]·Td) (``scipy.linalg.expm``)
   plus the tap shift gives M again.  The two must agree.
3. **Manifold of equilibria**, from the equations, not from eigenvalues near 1: its tangent space
   is the null space of the algebraic Jacobian ∂r/∂Z at the root (exact AD, no integrator;
   singular values separated by a gap of 10⁵–10¹¹ on the plant library).  With adaptation (47) on,
   every weight vector with ẽ = 0 and u_ad(W) = v* is an equilibrium, and so is every φ; with a law
   that freezes the weights they are constants.  The manifold is confirmed by re-solving from
   S* + εv for tangent v (the distance to the new root must be O(ε²)) and M must fix its tangent
   space T (``invariance``).  Then [T C]ᵀ M [T C] = [[I, ·], [0, CᵀMC]] (C the orthonormal
   complement): the transverse spectrum is that of CᵀMC.
4. **Verdict** on the transverse spectrum, each eigenvalue with a band of width tol plus its
   AD/expm uncertainty; ρ_t, the largest transverse |λ|, carries the error estimate τ (the largest
   band of the eigenvalues that may be the largest).  :func:`decide` takes the verdict from these
   numbers alone: ρ_t < 1 − τ: locally stable (every nearby trajectory converges to some point of
   the manifold); ρ_t > 1 + τ: unstable, with the eigenvalue, log(λ)/Td and its mode; otherwise
   undecided.  ``verify`` recomputes the numbers and requires the stored verdict to be :func:`decide`
   of the stored ones (docs/certificate.md, "Portable verdicts"), so a machine whose ρ_t lands a
   hair away cannot flip a certificate.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple, Optional, Sequence, Union

import numpy as np
import scipy.linalg

from ..core import format as _format
from ..core.errors import InputError
from ..core.jsonable import to_jsonable
from ..core.progress import Progress, Reporter
from ..core.validate import positive_number
from ..core.verdict import Verdict, exceeds
from .equilibrium import (
    GAP_LIMIT,
    NULL_RELATIVE,
    PHI_REACHABLE_SIDE,
    SCALED_RESIDUAL_LIMIT,
    dense,
    equations_of,
    landscape,
    phi_is_free,
    solve_equilibrium,
    start_point,
    tangent_space,
)

if TYPE_CHECKING:
    from .options import SimulationOptions

__all__ = ["DECIDING_NUMBERS", "SEPARATION", "transverse_spectrum", "INVARIANCE_LIMIT", "MISMATCH_LIMIT", "ORDER_LIMIT", "RADIUS_TOLERANCE_FLOOR", "RESIDUAL_LIMIT", "LocalStability", "decide",
           "local_stability", "local_stability_of_design", "state_labels"]

#: Largest relative ‖Φ(S*) − S*‖∞/(1 + ‖S*‖∞) of a fixed point.
RESIDUAL_LIMIT = 1e-8
#: Largest relative difference of the AD and expm transition matrices that confirms M.
MISMATCH_LIMIT = 1e-5
#: Least first non-null singular value of the algebraic Jacobian, relative to its largest, of a confirmed manifold:
#: GAP_LIMIT times the null threshold NULL_RELATIVE (:mod:`~nmpnn_design.closed_loop.equilibrium`).
SEPARATION = GAP_LIMIT * NULL_RELATIVE
#: Largest relative max |M T − T| (T the tangent basis of the manifold of equilibria): the one-period map
#: fixes the manifold's tangent space, so CᵀMC is the map transverse to it.
INVARIANCE_LIMIT = 1e-5
#: Smallest order in ε of the re-solve distances that confirms a manifold of fixed points (tangent
#: directions give 2, transverse ones 1; a distance at the rootfinder's noise counts as 2).
ORDER_LIMIT = 1.5
#: Floor of the error estimate τ of the transverse spectral radius (the default ``tol`` of
#: :func:`local_stability`): with Td = 0.01 a continuous rate of 1e-6 /s.
RADIUS_TOLERANCE_FLOOR = 1e-8


@dataclass(frozen=True, eq=False, kw_only=True, repr=False)
class LocalStability(Verdict):
    """Local stability of the sampled-data loop at its equilibrium (module docstring).

    Attributes
    ----------
    holds : bool or None
        :func:`decide` of the numbers: True: every transverse eigenvalue (of CᵀMC, C orthogonal to the
        manifold of equilibria) has |λ| < 1 − τ; False: one has |λ| > 1 + τ (``witness``); None: no
        equilibrium found, the manifold not confirmed, the two Jacobians disagree, or ρ_t within τ of 1.
    method : str
        ``"numeric"`` (floating point: rootfinder, integrator sensitivities, eigenvalues).
    witness : dict or None
        The unstable eigenvalue: ``eigenvalue`` [re, im], ``modulus``, ``rate`` = log|λ|/Td,
        ``frequency`` = arg λ/Td (rad/s), ``mode`` {state name: |component|} (the largest, the
        eigenvector scaled to max 1).
    law, mode : str
        Control law and feedthrough mode analysed.
    law_vector : tuple
        [a_ad, a_R].
    Td : float
    equilibrium : dict
        Plant state by name, ``u`` (u*) and ``y`` (y*); None when none was found.
    residual : float or None
        ‖Φ(S*) − S*‖_∞ / (1 + ‖S*‖_∞) with the simulator's one-period map.
    equation_residual : float
        ‖·‖_∞ of the equilibrium equations at the last iterate.
    scaled_residual : float
        The same relative to the size of each equation's terms
        (:func:`~nmpnn_design.closed_loop.equilibrium.scaled_residual`): the root is accepted at
        :data:`~nmpnn_design.closed_loop.equilibrium.SCALED_RESIDUAL_LIMIT`.
    iterations : int
        Gauss–Newton and Newton-polish iterations.
    spectral_radius, transverse_spectral_radius : float or None
        max |λ| of M, and of the transverse block CᵀMC.
    radius_tolerance : float or None
        τ, the error estimate of the transverse spectral radius ρ_t: the largest band (below) of the
        transverse eigenvalues that may be the largest.  The verdict is :func:`decide` of the numbers:
        ρ_t > 1 + τ unstable, ρ_t < 1 − τ stable (with the manifold confirmed), else undecided.
    manifold_dimension : int or None
        k = dimension of the null space of the algebraic Jacobian ∂r/∂Z at the root (S part): the
        manifold of equilibria (:func:`~nmpnn_design.closed_loop.equilibrium.tangent_space`).
    transverse_singular_value : float or None
        The algebraic Jacobian's first non-null singular value over its largest: how clearly the manifold's
        dimension is a fact of the equations (≥ :data:`SEPARATION`; 1 when nothing is null).
    invariance : float or None
        max |M T − T| / max(1, max |M|) for the tangent basis T (≤ :data:`INVARIANCE_LIMIT`).
    frozen_states : int
        States the law keeps constant (their equation vanishes identically: the weights and φ
        when adaptation is off); they are pinned in the rootfinder and are part of the k
        manifold directions.
    manifold_check : dict or None
        The re-solve test: ``epsilon``, ``distances`` (one per tangent direction, at ε and
        ε/10), ``order`` (observed order of the distance in ε), ``passed``.
    eigenvalues : ndarray (complex)
        Eigenvalues of M sorted by decreasing modulus.
    transverse_eigenvalues : ndarray (complex)
        Eigenvalues of CᵀMC sorted by decreasing modulus (spec M = {1 (k times)} ∪ these).
    jacobian_mismatch : float or None
        max |M_AD − M_expm| / max(1, max |M|) over the plant and controller rows whose
        equations are differentiable at S* (at a kink the two pick different one-sided
        derivatives).
    spectrum_mismatch : float or None
        max over the transverse eigenvalues of the distance to the nearest eigenvalue of CᵀM_expm C.
        Each eigenvalue's own distance widens its undecided band (10×): a Jordan block of a
        repeated root of T(s) scatters like √eps, far from the unit circle, without widening
        the band of the others.
    fixed_point : ndarray or None
        S* = [x*; xc*; taps*] (not in ``to_dict``).
    landscape : list or None
        When no root was accepted and a ``box`` was given: the rootfinder from the box's centre and
        corners, each ``start``, ``end`` (plant state), ``scaled_residual``, ``converged``, ``stop``.
    along : tuple
        The transverse spectrum along φ ≥ φ0 (:func:`~nmpnn_design.closed_loop.manifold.along_phi`) when the
        analysis was asked for it (the claims do), else empty.
    state_names : tuple
        Names of the entries of S.
    wall_time : float
        Seconds.
    """

    holds: Optional[bool]
    method: str
    reason: str
    witness: Optional[dict]
    law: str
    law_vector: tuple
    mode: str
    Td: float
    equilibrium: Optional[dict]
    residual: Optional[float]
    equation_residual: float
    scaled_residual: float
    iterations: int
    spectral_radius: Optional[float]
    transverse_spectral_radius: Optional[float]
    radius_tolerance: Optional[float]
    manifold_dimension: Optional[int]
    transverse_singular_value: Optional[float]
    invariance: Optional[float]
    frozen_states: int
    manifold_check: Optional[dict]
    eigenvalues: np.ndarray
    transverse_eigenvalues: np.ndarray
    jacobian_mismatch: Optional[float]
    spectrum_mismatch: Optional[float]
    fixed_point: Optional[np.ndarray]
    landscape: Optional[list]
    state_names: tuple
    along: tuple = ()
    wall_time: float

    _key_numbers = ("transverse_spectral_radius", "radius_tolerance", "manifold_dimension", "residual")

    def to_dict(self) -> dict:
        """JSON types; eigenvalues as [re, im] pairs; ``fixed_point`` and ``state_names`` left
        out (S has hundreds of entries)."""
        out = {"holds": self.holds, "method": self.method, "reason": self.reason,
               "witness": to_jsonable(self.witness), "law": self.law,
               "law_vector": list(self.law_vector), "mode": self.mode, "Td": self.Td}
        for name in ("equilibrium", "residual", "equation_residual", "scaled_residual", "iterations",
                     "spectral_radius", "transverse_spectral_radius", "radius_tolerance", "manifold_dimension",
                     "transverse_singular_value", "invariance", "frozen_states", "manifold_check", "jacobian_mismatch",
                     "spectrum_mismatch", "landscape", "wall_time"):
            out[name] = to_jsonable(getattr(self, name))
        for name in ("eigenvalues", "transverse_eigenvalues"):
            out[name] = [[float(z.real), float(z.imag)] for z in getattr(self, name)]
        out["along"] = [point.to_dict() for point in self.along]
        return out


# ---------------------------------------------------------------------------------------
# names of the entries of S
# ---------------------------------------------------------------------------------------
def state_labels(closed_loop, state_layout: Optional[dict] = None) -> tuple:
    """Names of S = [x; xc; taps]: plant states by ``ClosedLoop.state_names``, controller states
    by block of ``state_layout`` (``"w[3]"``, ``"V[i,j]"`` column-major, ``"phi"``; ``"xc[i]"``
    without a layout), taps ``y_tap_1 …``, ``u_tap_1 …`` (newest first)."""
    cl = closed_loop
    xc = [f"xc[{i}]" for i in range(cl.n_xc)]
    if state_layout:
        sizes = {name: sl.stop - sl.start for name, sl in state_layout.items()}
        n_zeta = sizes.get("V", 0) // max(sizes.get("w", 1), 1)
        for name, sl in state_layout.items():
            for j, i in enumerate(range(sl.start, sl.stop)):
                if sizes[name] == 1:
                    xc[i] = name
                elif name == "V" and n_zeta:
                    xc[i] = f"V[{j % n_zeta},{j // n_zeta}]"
                else:
                    xc[i] = f"{name}[{j}]"
    taps = [f"y_tap_{i + 1}" for i in range(cl.n_y_taps)] + \
        [f"u_tap_{i + 1}" for i in range(cl.n_u_taps)]
    return tuple(cl.state_names) + tuple(xc) + tuple(taps)


# ---------------------------------------------------------------------------------------
# the analysis
# ---------------------------------------------------------------------------------------
def local_stability(simulator, law="L+ad-R", *, state_layout: Optional[dict] = None,
                    tol: float = RADIUS_TOLERANCE_FLOOR, epsilon: float = 1e-3, directions: int = 3,
                    max_iter: int = 60, x_start=None, phi: Optional[float] = None, pin: Optional[tuple] = None,
                    box=None, seed: int = 0, progress: Progress = None) -> LocalStability:
    """Decide local stability of the sampled-data loop of ``simulator`` for ``law``.

    Parameters
    ----------
    simulator : Simulator
        The closed loop (its mode, Td and integrator tolerances are those analysed; tight
        tolerances, e.g. ``SimulationOptions(rtol=1e-10, atol=1e-12)``, sharpen M).
    law : str or array_like
        ``"L"``, ``"L+ad"``, ``"L+ad-R"`` or [a_ad, a_R] (eq. 18).
    state_layout : dict, optional
        ``Controller.state_layout`` to name controller states in the mode of ``witness``.
    tol : float
        Floor of each transverse eigenvalue's band around |λ| = 1 where the verdict is undecided,
        widened to 10× the AD/expm mismatch of M when that is larger, plus 10× the eigenvalue's
        distance to the expm spectrum; with Td = 0.01 the default is a continuous rate of 1e-6 /s.
    epsilon : float
        Size of the tangent perturbations of the re-solve test.
    directions : int
        Tangent directions tested (random combinations of the tangent space, ``seed``).
    max_iter : int
        Gauss–Newton iterations allowed.
    x_start : array_like, optional
        Plant state to start the rootfinder from (default 0; xc from
        ``ClosedLoop.initial_controller_state``).
    phi : float, optional
        The point of the manifold to analyse along φ (default φ0 of the controller's initial state,
        taken as φ0⁺ = :data:`~nmpnn_design.closed_loop.equilibrium.PHI_REACHABLE_SIDE` when φ0 = 0).
    pin : tuple of str, optional
        Entries of S (by :func:`state_labels` name) held at their start value by the
        rootfinder.  Default ``("phi",)`` when φ is a direction of the manifold (its equation does not
        depend on it: (47), projection): φ̇ = γ_φ|ẽ|T⁻¹g ≥ 0 (47), so only φ ≥ φ0 is reachable, and a
        free φ lets the minimal-norm step meet u = v* with φ < 0 (an anti-robust term); none under σ- or
        e-modification, whose leakage decides φ.
    box : array_like, optional
        (n_x, 2) bounds of the plant state: when no root is found from the nominal start, the
        rootfinder is run from the box's centre and corners too, and the result's ``landscape``
        says where each ended (the "no equilibrium in the box" reason rests on it).
    seed : int
        Seed of the random points of the frozen-state test and of the tangent directions.
    progress : None, bool or callable, optional
        Told ``progress(phase, fraction, 1)`` at the start of each phase (equilibrium, Jacobian, spectrum and
        manifold test; :mod:`nmpnn_design.core.progress`).

    Returns
    -------
    LocalStability
        A result in every case (no equilibrium: ``holds`` None with the reason).
    """
    t0 = time.perf_counter()
    report = Reporter(progress)
    tol = positive_number(tol, "tol")
    epsilon = positive_number(epsilon, "epsilon")
    if not hasattr(simulator, "interval_function") or not hasattr(simulator, "closed_loop"):
        raise InputError(f"must be a Simulator, got {type(simulator).__name__}", "simulator")
    cl = simulator.closed_loop
    law_name, law_vec = cl.law(law)
    equations = equations_of(simulator)
    names = state_labels(cl, state_layout)
    Z0 = start_point(equations, law_vec, names, x_start=x_start, phi=phi)
    box = None if box is None else _box(box, cl)
    bound = simulator.options.bound
    pin = _pin_names(pin, names, phi_is_free(equations, Z0, law_vec, names))
    report("equilibrium (Gauss–Newton, Newton polish)", 0.0, 1.0)
    frozen = equations.frozen(Z0, law_vec, seed)
    pinned = frozen | np.isin(np.array(names), list(pin))
    root = solve_equilibrium(equations, Z0, law_vec, max_iter=max_iter, bound=bound, pinned=pinned)
    common = dict(method="numeric", law=law_name, law_vector=tuple(map(float, law_vec)),
                  mode=cl.mode, Td=cl.Td, equation_residual=root.residual, scaled_residual=root.scaled_residual,
                  iterations=root.iterations, frozen_states=int(frozen.sum()), state_names=names)
    if not root.converged:
        found = None if box is None else landscape(equations, law_vec, box, pinned=pinned, bound=bound,
                                                    max_iter=max_iter)
        return _no_equilibrium(root, found, common, t0)
    Z = root.Z
    S, u_star = Z[:-1], float(Z[-1])
    equilibrium = {n: float(v) for n, v in zip(cl.state_names, S[:cl.n_x])} | {"u": u_star, "y": float(S[0])}
    residual = float(np.max(np.abs(dense(equations.phi(S, law_vec)).ravel() - S)) / (1.0 + np.max(np.abs(S))))
    report("one-period Jacobian (sensitivities, expm cross-check)", 0.4, 1.0)
    M, M_ref, mismatch, kink_columns = _one_period_jacobian(equations, Z, law_vec, cl.Td)
    tangent = tangent_space(equations.evaluate(Z, law_vec)[1])
    spectrum = _spectrum(M, M_ref, tangent, mismatch, tol=tol)
    k = tangent.dimension
    report(f"spectrum and manifold of equilibria (dimension {k})", 0.7, 1.0)
    check = _manifold_check(equations, Z, tangent.basis, law_vec, epsilon=epsilon, directions=directions,
                            seed=seed, bound=bound, pinned=pinned, kinks=kink_columns, names=names) if k else None
    result = dict(equilibrium=equilibrium, residual=residual, spectral_radius=spectrum.radius,
                  transverse_spectral_radius=spectrum.transverse_radius, radius_tolerance=spectrum.radius_tolerance,
                  manifold_dimension=k, transverse_singular_value=tangent.transverse_singular_value, invariance=spectrum.invariance,
                  manifold_check=check, eigenvalues=spectrum.eigenvalues,
                  transverse_eigenvalues=spectrum.transverse, jacobian_mismatch=mismatch,
                  spectrum_mismatch=spectrum.mismatch, fixed_point=S, landscape=None)
    at = _equilibrium_text(S, u_star, residual, k, names, pinned_phi="phi" in pin and law_vec[1] != 0)
    return _verdict(result, spectrum, at, names, cl.Td, common, t0)


def _box(box, cl) -> np.ndarray:
    """``box`` as checked (n_x, 2) finite bounds with lower ≤ upper."""
    arr = np.asarray(box, dtype=float)
    if arr.shape != (cl.n_x, 2) or not np.all(np.isfinite(arr)) or np.any(arr[:, 0] > arr[:, 1]):
        raise InputError(f"must be {cl.n_x} finite [lower, upper] pairs for {cl.state_names}", "box")
    return arr


def _pin_names(pin, names, free_phi: bool) -> tuple:
    """The entries of S held at their start value: ``pin``, checked against ``names``; default φ when it is a
    direction of the manifold (``free_phi``: :func:`~nmpnn_design.closed_loop.equilibrium.phi_is_free`)."""
    pin = (("phi",) if free_phi else ()) if pin is None else tuple(pin)
    unknown = sorted(set(pin) - set(names))
    if unknown:
        raise InputError(f"unknown state names {unknown}", "pin")
    return pin


def _no_equilibrium(root, found, common, t0) -> LocalStability:
    """The undecided result when no root was accepted (``found``: the landscape from the box, or None)."""
    reason = (f"no equilibrium found: from the nominal start the rootfinder stopped ({root.stop}) after "
              f"{root.iterations} iterations at scaled residual {root.scaled_residual:.3g} (limit "
              f"{SCALED_RESIDUAL_LIMIT:g}; |S| up to {np.max(np.abs(root.Z)):.3g})")
    if found:
        best = found[0]
        reason += (f"; from the centre and the {len(found) - 1} corners of the plant box none converged either: "
                   f"the least scaled residual is {best['scaled_residual']:.3g}, ending at plant state "
                   f"{_format.value(best['end'], 4, max_items=8)} ({best['stop']})") if not best["converged"] else \
            (f"; a root exists in the box (from plant state {_format.value(best['start'], 4, max_items=8)}), "
             "not reached from the nominal start")
    return LocalStability(
        holds=None, witness=None, equilibrium=None, residual=None, fixed_point=None,
        spectral_radius=None, transverse_spectral_radius=None, radius_tolerance=None,
        manifold_dimension=None, transverse_singular_value=None, invariance=None, manifold_check=None,
        eigenvalues=np.zeros(0, complex), transverse_eigenvalues=np.zeros(0, complex), jacobian_mismatch=None,
        spectrum_mismatch=None, landscape=found, wall_time=time.perf_counter() - t0, **common, reason=reason)


def _one_period_jacobian(equations, Z, law_vec, Td) -> tuple:
    """M = ∂Φ/∂S at the equilibrium Z = [S*; u*] by AD through the integrator, its expm
    cross-check M_ref (module docstring, step 2) and their relative mismatch over the rows that
    are differentiable at S*; returns (M, M_ref, mismatch, kink coordinates)."""
    S, u_star = Z[:-1], float(Z[-1])
    M = dense(equations.jacobian(S, law_vec))
    M_ref, A = equations.expm_transition(S, u_star, law_vec, Td)
    kink_columns, kink_rows = equations.kinks(Z, law_vec)
    smooth = np.setdiff1d(np.arange(equations.nX), _downstream(A, kink_rows))
    mismatch = float(np.max(np.abs(M[smooth] - M_ref[smooth]), initial=0.0)
                     / max(1.0, np.max(np.abs(M))))
    return M, M_ref, mismatch, kink_columns


class _Spectrum(NamedTuple):
    """The spectrum of M and of its transverse block C_ᵀMC (C orthonormal, orthogonal to the tangent space)."""

    eigenvalues: np.ndarray       # of M, by decreasing modulus
    transverse: np.ndarray        # of CᵀMC, by decreasing modulus
    vectors: np.ndarray           # their eigenvectors in S coordinates (columns): C times those of CᵀMC
    radius: float                 # ρ = max |λ(M)|
    transverse_radius: float      # ρ_t = max |λ(CᵀMC)|
    radius_tolerance: float       # τ
    invariance: float             # max |M T − T| / max(1, max |M|): the tangent space is fixed by M
    mismatch: float               # largest distance of a transverse eigenvalue to those of CᵀM_ref C


def transverse_spectrum(M, tangent) -> tuple:
    """The eigenvalues of CᵀMC (C the orthonormal complement of the manifold's tangent space), by decreasing
    modulus, and their eigenvectors in S coordinates (C times those of CᵀMC)."""
    C = tangent.complement
    t_eig, t_vec = np.linalg.eig(C.T @ M @ C)
    order = np.argsort(-np.abs(t_eig), kind="stable")
    return t_eig[order], C @ t_vec[:, order]


def _spectrum(M, M_ref, tangent, mismatch, *, tol) -> _Spectrum:
    """The transverse spectrum: with T the tangent basis and C its orthonormal complement, M T = T makes
    [T C]ᵀ M [T C] = [[I, TᵀMC], [0, CᵀMC]], so spec M = {1 (k times)} ∪ spec CᵀMC, and the eigenvalues of
    CᵀMC are the transverse ones (none is picked by its distance to 1).  Each has the band
    max(tol, 10·mismatch) + 10× its distance to the nearest eigenvalue of CᵀM_ref C; ρ_t and τ from them."""
    T, C = tangent.basis, tangent.complement
    eig = np.linalg.eigvals(M)
    eig = eig[np.argsort(-np.abs(eig), kind="stable")]
    t_eig, t_vec = transverse_spectrum(M, tangent)
    delta = np.min(np.abs(t_eig[:, None] - np.linalg.eigvals(C.T @ M_ref @ C)[None, :]), axis=1, initial=np.inf) \
        if t_eig.size else np.zeros(0)
    band = max(tol, 10 * mismatch) + 10 * delta
    invariance = float(np.max(np.abs(M @ T - T), initial=0.0) / max(1.0, np.max(np.abs(M))))
    return _Spectrum(
        eigenvalues=eig, transverse=t_eig, vectors=t_vec, radius=float(np.max(np.abs(eig))),
        transverse_radius=float(np.abs(t_eig[0])) if t_eig.size else 0.0,
        radius_tolerance=_radius_tolerance(t_eig, band, tol), invariance=invariance,
        mismatch=float(np.max(delta, initial=0.0)))


def _equilibrium_text(S, u_star, residual, k, names, *, pinned_phi: bool) -> str:
    """The part of the reason that says where the loop was analysed (and, with φ pinned under
    adaptation, what the linearisation does not see)."""
    at = (f"equilibrium y* = {S[0]:.4g}, u* = {u_star:.4g} (‖Φ(S*) − S*‖ = {residual:.2g}·(1 + ‖S*‖)); "
          f"manifold of equilibria of dimension {k}")
    if "phi" in names:
        at += f", analysed at φ = {_phi_text(S[names.index('phi')])}"
    if pinned_phi:
        at += ("; φ̇ = γ_φ|ẽ|T⁻¹g ≥ 0 (47) moves nearby trajectories to larger φ, "
               "which the linearisation does not see")
    return at


def _phi_text(value: float) -> str:
    return "0⁺" if value == PHI_REACHABLE_SIDE else f"{value:.6g}"


def _verdict(result, spectrum, at, names, Td, common, t0) -> LocalStability:
    """The result: :func:`decide` of the numbers in ``result``, with the unstable eigenvalue's
    witness or the problems in the reason."""
    check = result["manifold_check"]
    holds, problems = decide(
        manifold_order=None if check is None else check["order"],
        **{name: result[name] for name in DECIDING_NUMBERS if name != "manifold_order"})
    witness, tau = None, result["radius_tolerance"]
    if holds is False:
        lam = spectrum.transverse[0]
        witness = _witness(lam, spectrum.vectors[:, 0], names, Td)
        reason = (f"unstable: transverse eigenvalue λ = {_format.complex_number(lam, 6)} of "
                  f"the one-period map, |λ| = {abs(lam):.8g} > 1 + {tau:.2g} (rate "
                  f"{witness['rate']:.4g} /s), mode {_mode_text(witness['mode'])}; {at}")
    elif problems:
        reason = "undecided: " + "; ".join(problems) + f"; {at}"
    else:
        reason = (f"locally stable: transverse spectral radius {spectrum.transverse_radius:.8g} < 1 − {tau:.2g} "
                  f"(every trajectory near S* converges to an equilibrium of the manifold); {at}")
    return LocalStability(holds=holds, witness=witness, reason=reason,
                          wall_time=time.perf_counter() - t0, **common, **result)


def _radius_tolerance(eig, band, tol: float) -> float:
    """τ of the transverse spectral radius ρ_t: the largest band of the transverse eigenvalues whose band
    reaches ρ_t (any of them may be the largest one); ``tol`` when there is none."""
    if not eig.size:
        return float(tol)
    moduli = np.abs(eig)
    reach = moduli + band >= moduli.max()
    return float(np.max(band[reach]))


#: The numbers :func:`decide` takes (the certificate stores exactly these, with the equilibrium).
DECIDING_NUMBERS = ("residual", "jacobian_mismatch", "invariance", "manifold_dimension", "transverse_singular_value",
                    "manifold_order", "transverse_spectral_radius", "radius_tolerance")


def decide(*, residual: float, jacobian_mismatch: float, invariance: Optional[float], manifold_dimension: int,
           transverse_singular_value: float, manifold_order: Optional[float], transverse_spectral_radius: float,
           radius_tolerance: float) -> tuple:
    """The verdict of :func:`local_stability` from its numbers alone: ``(holds, problems)``.

    One function for the analysis and for ``verify``, which recomputes the numbers, accepts agreement within
    their tolerances and requires the stored verdict to be this function of the *stored* numbers (so a
    number that lands on the other side of a threshold on another machine cannot flip a verdict):

    1. the point and the matrix: ``residual`` = ‖Φ(S*) − S*‖∞/(1 + ‖S*‖∞) ≤ :data:`RESIDUAL_LIMIT`, the
       AD/expm ``jacobian_mismatch`` ≤ :data:`MISMATCH_LIMIT` and the tangent space fixed by M
       (``invariance`` ≤ :data:`INVARIANCE_LIMIT`: else CᵀMC is not the transverse map), else undecided;
    2. unstable when ρ_t > 1 + τ (``transverse_spectral_radius``, ``radius_tolerance``:
       :func:`~nmpnn_design.core.verdict.exceeds`);
    3. stable when ρ_t < 1 − τ and the manifold of equilibria is confirmed: its dimension separated from the
       transverse directions by ``transverse_singular_value`` ≥ :data:`SEPARATION` and the
       re-solve test's order ≥ :data:`ORDER_LIMIT`; else undecided.
    """
    point = []
    if not residual <= RESIDUAL_LIMIT:
        point.append(f"‖Φ(S*) − S*‖ = {residual:.2g}·(1 + ‖S*‖): not a fixed point of the map")
    if not jacobian_mismatch <= MISMATCH_LIMIT:
        point.append(f"the AD and expm transition matrices differ by {jacobian_mismatch:.2g}")
    if manifold_dimension and not invariance <= INVARIANCE_LIMIT:
        point.append(f"the one-period map moves the tangent space of the manifold by {invariance:.2g}")
    if point:
        return None, point
    side = exceeds(transverse_spectral_radius, 1.0, radius_tolerance)
    if side is True:
        return False, []
    problems = []
    if manifold_dimension and not transverse_singular_value >= SEPARATION:
        problems.append(f"the manifold's dimension {manifold_dimension} is not separated from the transverse "
                        f"directions (first non-null singular value {transverse_singular_value:.3g} of the largest "
                        f"< {SEPARATION:g})")
    if manifold_dimension and not (manifold_order is not None and manifold_order >= ORDER_LIMIT):
        problems.append("the re-solve test does not confirm a manifold of equilibria "
                        f"(distance order {manifold_order:.3g} in ε)")
    if side is None:
        problems.append(f"transverse spectral radius {transverse_spectral_radius:.10g} within {radius_tolerance:.2g} "
                        "of 1")
    return (None if problems else True), problems


def _downstream(A, rows) -> np.ndarray:
    """The states whose held-tap dynamics depend, directly or through other states, on one of
    ``rows`` (|A[i, j]| > 1e-12·max|A|: Ẋ_i depends on X_j; entries from rounding noise at
    ẽ ≈ 0 do not count); with ``rows`` themselves.  Over one interval their rows of M inherit
    the one-sided choice made at a kink."""
    depends = np.abs(A) > 1e-12 * np.max(np.abs(A), initial=0.0)
    affected = np.zeros(A.shape[0], dtype=bool)
    affected[rows[rows < A.shape[0]]] = True
    while True:
        grown = affected | np.any(depends[:, affected], axis=1)
        if np.array_equal(grown, affected):
            return np.flatnonzero(affected)
        affected = grown


def _manifold_check(equations, Z, basis, law, *, epsilon, directions, seed, bound, pinned, kinks,
                    names) -> dict:
    """Re-solve from S* + εv (v tangent): the distance to the equilibrium found is O(ε²).

    Tangent directions are drawn from the tangent space with no component on the coordinates where the
    equations have a kink at S* (there the set of equilibria is only a Lipschitz graph and the distance
    is O(ε))."""
    if kinks.size:
        basis = basis @ scipy.linalg.null_space(basis[kinks, :])
    if basis.shape[1] == 0:
        return {"epsilon": epsilon, "distances": [], "order": float("nan"), "passed": False,
                "kinks": [names[i] for i in kinks]}
    rng = np.random.default_rng(seed)
    vs = basis @ rng.standard_normal((basis.shape[1], directions))
    vs /= np.linalg.norm(vs, axis=0)
    distances, orders = [], []
    floor = 1e-10 * (1.0 + np.max(np.abs(Z)))     # the rootfinder's noise
    for v in vs.T:
        pair = []
        for eps in (epsilon, epsilon / 10):
            start = Z.copy()
            start[:-1] += eps * v
            start[-1] = equations.consistent_u(start, law)
            root = solve_equilibrium(equations, start, law, max_iter=30, bound=bound, pinned=pinned)
            pair.append(float(np.linalg.norm(root.Z[:-1] - start[:-1])) if root.converged else np.inf)
        distances.append(pair)
        # a distance within 100x of the noise is far below the O(ε) of a transverse direction (ε = 1e-3 ≫ 1e-8):
        # order 2, as a tangent direction's; above it the observed order, capped at 2 (a log of noise otherwise)
        if not all(np.isfinite(pair)):
            orders.append(0.0)                       # a re-solve failed: nothing confirmed
        else:
            orders.append(2.0 if pair[0] <= 100 * floor else
                          min(2.0, float(np.log10(pair[0] / max(pair[1], floor)))))
    order = float(min(orders))
    return {"epsilon": epsilon, "distances": distances, "order": order,
            "passed": bool(order >= ORDER_LIMIT), "kinks": [names[i] for i in kinks]}


def _witness(lam, v, names, Td) -> dict:
    v = v / v[np.argmax(np.abs(v))]
    mag = np.abs(v)
    top = [i for i in np.argsort(-mag, kind="stable")[:6] if mag[i] >= 1e-3]
    return {"eigenvalue": [float(lam.real), float(lam.imag)], "modulus": float(abs(lam)),
            "rate": float(np.log(abs(lam)) / Td), "frequency": float(np.angle(lam) / Td),
            "mode": {names[i]: float(mag[i]) for i in top}}


def _mode_text(mode: dict) -> str:
    return ", ".join(f"{n} {m:.2g}" for n, m in mode.items())


def local_stability_of_design(design: Any, law: Union[str, Sequence[float]] = "L+ad-R",
                              mode: Optional[str] = None, *, options: Optional[SimulationOptions] = None,
                              **kwargs) -> LocalStability:
    """:func:`local_stability` of a :class:`~nmpnn_design.design.Design`'s closed loop.

    Parameters
    ----------
    design : Design
    law : str or array_like
        ``"L"``, ``"L+ad"``, ``"L+ad-R"`` or [a_ad, a_R] (eq. 18).
    mode : {"delayed", "implicit"}, optional
        Feedthrough mode (default: the spec's).
    options : SimulationOptions, optional
        Default ``SimulationOptions(rtol=1e-10, atol=1e-12)``: sharper sensitivities than the
        simulation default.  The simulator is kept by the design per (mode, options).
    **kwargs
        Passed to :func:`local_stability`; ``state_layout`` is the controller's (it names the
        controller states of the unstable mode).

    >>> import nmpnn_design as nd
    >>> nd.local_stability_of_design(nd.Design("paper_repaired"), "L").holds   # doctest: +SKIP
    False
    """
    from .options import SimulationOptions

    options = SimulationOptions(rtol=1e-10, atol=1e-12) if options is None else options
    sim = design.simulator(mode, options)
    return local_stability(sim, law, state_layout=design.controller(mode).state_layout, **kwargs)
