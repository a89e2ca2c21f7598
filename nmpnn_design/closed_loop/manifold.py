"""The reachable part of the manifold of equilibria: the transverse spectrum along φ and where runs settle.

:func:`~nmpnn_design.closed_loop.local_stability.local_stability` decides the loop at one point of the
manifold of equilibria (docs/local-stability.md), S*(φ0), the point nearest the controller's initial weights.
No trajectory need go there: the weights and φ move along the manifold while a run settles, and the
transverse spectrum changes along it (paper_repaired: |λ| = 1.00123 at φ = 0⁺, 0.99983–0.99998 for
φ ∈ [0.1, 10]).  This module computes it where trajectories can be:

* :func:`along_phi`: at φ0 + each of :data:`PHI_OFFSETS` (φ only grows, φ̇ = γ_φ|ẽ|T⁻¹g ≥ 0 (47)), the root
  re-solved with φ held there, from the same nominal start;
* :func:`reached`: at the equilibrium each run that converged settles at — Newton
  (:func:`~nmpnn_design.closed_loop.equilibrium.solve_equilibrium`) from the run's final state S(t_final), φ
  held at its final value, so the weights the adaptation moved to are kept.

Each point's transverse spectrum is that of CᵀMC with M from the held-tap linearisation and the ZOH expm
(exact at an equilibrium; no integrator), and each verdict is :func:`point_verdict`: ρ_t against 1 with the
band :data:`POINT_BAND`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Optional, Sequence, Union

import numpy as np

from ..core.jsonable import to_jsonable
from ..core.progress import Progress, Reporter
from ..core.verdict import exceeds
from .equilibrium import PHI_REACHABLE_SIDE, equations_of, phi_is_free, solve_equilibrium, start_point, tangent_space
from .local_stability import state_labels, transverse_spectrum

if TYPE_CHECKING:
    from ..core.types import ArrayLike
    from .simulate import Simulator

__all__ = ["PHI_OFFSETS", "POINT_BAND", "ManifoldPoint", "along_phi", "point_verdict", "reached"]

#: Offsets above φ0 of the points of :func:`along_phi` (0 is φ0 itself, taken as 0⁺ when φ0 = 0).
PHI_OFFSETS = (0.0, 1e-3, 1e-2, 3e-2, 0.1, 1.0, 10.0)
#: Band of a point's verdict on |λ| = 1 (and the agreement verify allows on a reached point's ρ_t).  The point a run
#: settles at is known to the integrator's accuracy and the rootfinder's rounding, and its ρ_t moves with it:
#: measured between two processes (the compiled stepper and CVODES, other BLAS threads) up to 1.7e-8 on tuned
#: paper_repaired's points (ρ_t = 0.99989), 1e-13–1e-10 on the slow-mode points of boost_converter and
#: flexible_joint_inverted (ρ_t = 1 − 7e-8); three times the largest.
POINT_BAND = 5e-8


@dataclass(frozen=True)
class ManifoldPoint:
    """The transverse spectrum at one equilibrium of the manifold.

    Attributes
    ----------
    phi : float
        φ at the point (held by the rootfinder).
    found : bool
        The rootfinder's root was accepted (else the numbers below are None).
    transverse_spectral_radius : float or None
        ρ_t = max |λ(CᵀMC)| (expm route).
    holds : bool or None
        :func:`point_verdict` of ρ_t.
    eigenvalue : complex or None
        The transverse eigenvalue of largest modulus.
    rate : float or None
        log ρ_t / Td (1/s): the point's slowest transverse rate (negative when stable).
    manifold_dimension : int or None
    transverse_singular_value : float or None
    scaled_residual : float
    weight_shift : float or None
        max |W* − W0| over the NN weights (how far the adaptation has moved them from the initial ones).
    distance : float or None
        ‖S(t_final) − S*‖∞ / (1 + ‖S*‖∞) for a point reached from a run (None along φ).
    run : int or None
        The run's index (0-based) for a reached point.
    """

    phi: float
    found: bool
    transverse_spectral_radius: Optional[float]
    holds: Optional[bool]
    eigenvalue: Optional[complex]
    rate: Optional[float]
    manifold_dimension: Optional[int]
    transverse_singular_value: Optional[float]
    scaled_residual: float
    weight_shift: Optional[float]
    distance: Optional[float] = None
    run: Optional[int] = None

    def to_dict(self) -> dict:
        out = {name: to_jsonable(getattr(self, name)) for name in self.__dataclass_fields__ if name != "eigenvalue"}
        out["eigenvalue"] = None if self.eigenvalue is None else [float(self.eigenvalue.real),
                                                                  float(self.eigenvalue.imag)]
        return out


def point_verdict(radius: Optional[float], band: float = POINT_BAND) -> Optional[bool]:
    """True: ρ_t < 1 − band (transversally stable there); False: ρ_t > 1 + band; None: within the band, or no
    point (radius None or NaN)."""
    if radius is None or not np.isfinite(radius):
        return None
    side = exceeds(float(radius), 1.0, band)
    return None if side is None else not side


def along_phi(simulator: Simulator, law: Union[str, Sequence[float]] = "L+ad-R", *, state_layout: Optional[dict] = None,
              offsets: Sequence[float] = PHI_OFFSETS, max_iter: int = 60, progress: Progress = None) -> tuple:
    """The transverse spectrum at φ = φ0 + each of ``offsets`` (module docstring): a :class:`ManifoldPoint` per
    offset, in increasing order, along the curve of the manifold through S*(φ0) — each root re-solved with φ
    held there from the root at the previous φ (continuation; from the nominal start each would land anywhere
    on the 160-dimensional manifold).  Empty when the controller has no φ or φ is not a direction of the manifold
    (σ- or e-modification decide it: :func:`~nmpnn_design.closed_loop.equilibrium.phi_is_free`).

    Parameters
    ----------
    simulator : Simulator
        The closed loop (its equations; no integration is done).
    law : str or array_like
        ``"L"``, ``"L+ad"``, ``"L+ad-R"`` or [a_ad, a_R] (eq. 18).
    state_layout : dict, optional
        ``Controller.state_layout`` (names φ and the weights among the controller states).
    offsets : sequence of float
        φ − φ0 of the points (default :data:`PHI_OFFSETS`).
    max_iter : int
        Gauss–Newton iterations allowed per point.
    progress : None, bool or callable, optional
        Told ``progress("along φ: point i/n", i − 1, n)`` before each point (:mod:`nmpnn_design.core.progress`).
    """
    cl = simulator.closed_loop
    names = state_labels(cl, state_layout)
    _, law_vec = cl.law(law)
    equations = equations_of(simulator)
    if "phi" not in names:
        return ()
    start = start_point(equations, law_vec, names)
    if not phi_is_free(equations, start, law_vec, names):
        return ()                                        # a leakage decides φ: no curve of equilibria along it
    phi0 = float(start[names.index("phi")])
    phi0 = 0.0 if phi0 == PHI_REACHABLE_SIDE else phi0
    points, previous = [], start
    report, offsets = Reporter(progress, unit="point"), sorted(float(o) for o in offsets)
    for i, offset in enumerate(offsets):
        report(f"along φ: point {i + 1}/{len(offsets)}", i, len(offsets))
        Z0 = previous.copy()                            # continuation: from the root at the previous φ
        Z0[names.index("phi")] = phi0 + offset if phi0 + offset > 0 else PHI_REACHABLE_SIDE
        Z0[-1] = equations.consistent_u(Z0, law_vec)
        point, S_star = _point(simulator, equations, Z0, law_vec, names, start, max_iter=max_iter)
        points.append(point)
        if S_star is not None:
            previous = np.append(S_star, equations.consistent_u(np.append(S_star, Z0[-1]), law_vec))
    return tuple(points)


def reached(simulator: Simulator, law: Union[str, Sequence[float]], final_states: ArrayLike, *,
            state_layout: Optional[dict] = None, runs: Optional[Sequence] = None, max_iter: int = 60) -> tuple:
    """The equilibrium each run settles at and its transverse spectrum: Newton from each row of
    ``final_states`` (S(t_final) of a run, :attr:`SimulationResult.final_state
    <nmpnn_design.closed_loop.result.SimulationResult.final_state>`), φ held at its final value; ``runs`` the
    runs' indices (default 0, 1, …)."""
    cl = simulator.closed_loop
    names = state_labels(cl, state_layout)
    _, law_vec = cl.law(law)
    equations = equations_of(simulator)
    start = start_point(equations, law_vec, names)
    rows = np.atleast_2d(np.asarray(final_states, dtype=float))
    points = []
    for index, S in zip(range(len(rows)) if runs is None else runs, rows):
        Z0 = np.append(S, 0.0)
        Z0[-1] = equations.consistent_u(Z0, law_vec)
        point, S_star = _point(simulator, equations, Z0, law_vec, names, start, max_iter=max_iter, near=True)
        distance = None if S_star is None else \
            float(np.max(np.abs(S - S_star)) / (1.0 + np.max(np.abs(S_star))))
        points.append(replace(point, distance=distance, run=int(index)))
    return tuple(points)


def _point(simulator, equations, Z0, law_vec, names, start, *, max_iter, near: bool = False) -> tuple:
    """The root from Z0 with the law's frozen states and φ held, and its transverse spectrum (expm route):
    (:class:`ManifoldPoint`, S* or None); ``start`` the nominal start, whose weights are the initial ones."""
    frozen = equations.frozen(Z0, law_vec)
    pinned = frozen | np.isin(np.array(names), ["phi"] if phi_is_free(equations, Z0, law_vec, names) else [])
    root = solve_equilibrium(equations, Z0, law_vec, max_iter=max_iter, bound=simulator.options.bound,
                             pinned=pinned, near=near)
    phi = float(root.Z[names.index("phi")]) if "phi" in names else float("nan")
    if not root.converged:
        return ManifoldPoint(phi=phi, found=False, transverse_spectral_radius=None, holds=None, eigenvalue=None,
                             rate=None, manifold_dimension=None, transverse_singular_value=None,
                             scaled_residual=root.scaled_residual, weight_shift=None), None
    Td = simulator.closed_loop.Td
    S, u_star = root.Z[:-1], float(root.Z[-1])
    M, _ = equations.expm_transition(S, u_star, law_vec, Td)
    tangent = tangent_space(equations.evaluate(root.Z, law_vec)[1])
    eig, _ = transverse_spectrum(M, tangent)
    radius = float(np.abs(eig[0])) if eig.size else 0.0
    weights = np.array([n.startswith(("w[", "V[")) for n in names])
    return ManifoldPoint(phi=phi, found=True, transverse_spectral_radius=radius, holds=point_verdict(radius),
                         eigenvalue=complex(eig[0]) if eig.size else None,
                         rate=float(np.log(radius) / Td) if radius > 0 else float("-inf"),
                         manifold_dimension=tangent.dimension, transverse_singular_value=tangent.transverse_singular_value,
                         scaled_residual=root.scaled_residual,
                         weight_shift=float(np.max(np.abs(S[weights] - start[:-1][weights]), initial=0.0))), S
