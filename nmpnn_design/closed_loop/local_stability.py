"""Local stability of the sampled-data closed loop, decided from its one-period map.

The toolbox's own claim about the closed loop (``docs/local-stability.md`` has the reasoning):
plant (1) + the controller Function with the delay line at Td, in the simulator's feedthrough
mode, for one law [a_ad, a_R] of eq. (18).  The state of the loop at the sample instants is
S = [x; xc; taps] and one sample interval is the map S_{k+1} = Φ(S_k)
(:attr:`Simulator.interval_function <nmpnn_design.closed_loop.simulate.Simulator.interval_function>`).

1. **Equilibrium**, found, not assumed: an equilibrium of the held-tap vector field with
   every y tap = y*, every u tap = u* and u* = controller(..) is a fixed point of Φ.  It is
   solved from these algebraic equations by Gauss–Newton with minimal-norm steps
   (``numpy.linalg.lstsq``, each unknown measured in units of its own coupling |∂r_j/∂Z_j|,
   backtracking on ‖r‖₂), started at the spec's nominal start (plant at 0, xc from
   ``ClosedLoop.initial_controller_state``), with the states the law keeps constant (the
   weights when adaptation is off) and φ pinned.  On a manifold of equilibria the step lands
   near the point closest to the start in that metric (the weights move as little as the
   equations need).  Φ(S*) − S* is then evaluated with the simulator's own map and
   reported.
2. **M = ∂Φ/∂S at S\\***, by CasADi AD through the integrator (forward sensitivities), and
   independently from the held-tap linearisation: ẋ = A δX + B δtaps over [0, Td] is exact at
   an equilibrium, so [[E, Γ], [0, I]] = expm([[A, B], [0, 0]]·Td) (``scipy.linalg.expm``)
   plus the tap shift gives M again.  The two must agree.
3. **Manifold of fixed points.**  With adaptation (47) on, every weight vector with ẽ = 0 and
   u_ad(W) = v* is a fixed point; with a law that freezes the weights (a_ad = 0, a_R = 0) they
   are constants.  Its dimension k is the nullity of M − I; it is confirmed a manifold of
   fixed points by re-solving from S* + εv for tangent v (the distance to the new fixed point
   must be O(ε²)) and the eigenvalue 1 must be semisimple (as many eigenvalues within ``tol``
   of 1 as the nullity).  Then, by the implicit function theorem, the fixed points of Φ near
   S* are exactly that manifold (no Td-periodic orbits hide among them).
4. **Verdict** on the transverse spectrum (the other eigenvalues), each with a band of width
   tol plus its AD/expm uncertainty; ρ_t, the largest transverse |λ|, carries the error estimate
   τ (the largest band of the eigenvalues that may be the largest).  :func:`decide` takes the
   verdict from these numbers alone: ρ_t < 1 − τ: locally stable (every nearby trajectory
   converges to some fixed point of the manifold); ρ_t > 1 + τ: unstable, with the eigenvalue,
   log(λ)/Td and its mode; otherwise undecided.  ``verify`` recomputes the numbers and requires
   the stored verdict to be :func:`decide` of the stored ones (docs/certificate.md, "Portable
   verdicts"), so a machine whose ρ_t lands a hair away cannot flip a certificate.
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple, Optional, Sequence, Union

import casadi as ca
import numpy as np
import scipy.linalg

from ..core import format as _format
from ..core.errors import InputError
from ..core.jsonable import to_jsonable
from ..core.progress import Progress, Reporter
from ..core.validate import positive_number
from ..core.verdict import Verdict, exceeds

if TYPE_CHECKING:
    from .options import SimulationOptions

__all__ = ["MISMATCH_LIMIT", "ORDER_LIMIT", "RADIUS_TOLERANCE_FLOOR", "RESIDUAL_LIMIT", "LocalStability", "decide",
           "local_stability", "local_stability_of_design", "state_labels"]

#: Largest relative ‖Φ(S*) − S*‖∞/(1 + ‖S*‖∞) of a fixed point.
RESIDUAL_LIMIT = 1e-8
#: Largest relative difference of the AD and expm transition matrices that confirms M.
MISMATCH_LIMIT = 1e-5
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
        True: every eigenvalue of M transverse to the manifold of fixed points has
        |λ| < 1 − tol; False: one has |λ| > 1 + tol (``witness``); None: no equilibrium
        found, the manifold test failed, the two Jacobians disagree, or |λ| within tol of 1.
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
        ‖·‖_∞ of the equilibrium equations at the last Gauss–Newton iterate.
    iterations : int
        Gauss–Newton iterations.
    spectral_radius, transverse_spectral_radius : float or None
        max |λ| of M, and over the eigenvalues left after removing the k nearest to 1.
    radius_tolerance : float or None
        τ, the error estimate of the transverse spectral radius ρ_t: the largest band (below) of the
        transverse eigenvalues that may be the largest.  The verdict is :func:`decide` of the numbers:
        ρ_t > 1 + τ unstable, ρ_t < 1 − τ stable (with the manifold confirmed), else undecided.
    manifold_dimension : int or None
        k = nullity of M − I.
    eigenvalues_near_one : int or None
        Eigenvalues within their band of 1 (must be k: eigenvalue 1 semisimple).
    frozen_states : int
        States the law keeps constant (their equation vanishes identically: the weights and φ
        when adaptation is off); they are pinned in the rootfinder and are part of the k
        manifold directions.
    manifold_check : dict or None
        The re-solve test: ``epsilon``, ``distances`` (one per tangent direction, at ε and
        ε/10), ``order`` (observed order of the distance in ε), ``passed``.
    eigenvalues : ndarray (complex)
        Eigenvalues of M sorted by decreasing modulus.
    jacobian_mismatch : float or None
        max |M_AD − M_expm| / max(1, max |M|) over the plant and controller rows whose
        equations are differentiable at S* (at a kink the two pick different one-sided
        derivatives).
    spectrum_mismatch : float or None
        max over the eigenvalues of M_AD of the distance to the nearest eigenvalue of M_expm.
        Each eigenvalue's own distance widens its undecided band (10×): a Jordan block of a
        repeated root of T(s) scatters like √eps, far from the unit circle, without widening
        the band of the others.
    fixed_point : ndarray or None
        S* = [x*; xc*; taps*] (not in ``to_dict``).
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
    iterations: int
    spectral_radius: Optional[float]
    transverse_spectral_radius: Optional[float]
    radius_tolerance: Optional[float]
    manifold_dimension: Optional[int]
    eigenvalues_near_one: Optional[int]
    frozen_states: int
    manifold_check: Optional[dict]
    eigenvalues: np.ndarray
    jacobian_mismatch: Optional[float]
    spectrum_mismatch: Optional[float]
    fixed_point: Optional[np.ndarray]
    state_names: tuple
    wall_time: float

    _key_numbers = ("transverse_spectral_radius", "radius_tolerance", "manifold_dimension", "residual")

    def to_dict(self) -> dict:
        """JSON types; eigenvalues as [re, im] pairs; ``fixed_point`` and ``state_names`` left
        out (S has hundreds of entries)."""
        out = {"holds": self.holds, "method": self.method, "reason": self.reason,
               "witness": to_jsonable(self.witness), "law": self.law,
               "law_vector": list(self.law_vector), "mode": self.mode, "Td": self.Td}
        for name in ("equilibrium", "residual", "equation_residual", "iterations",
                     "spectral_radius", "transverse_spectral_radius", "radius_tolerance", "manifold_dimension",
                     "eigenvalues_near_one", "frozen_states", "manifold_check", "jacobian_mismatch",
                     "spectrum_mismatch", "wall_time"):
            out[name] = to_jsonable(getattr(self, name))
        out["eigenvalues"] = [[float(z.real), float(z.imag)] for z in self.eigenvalues]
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
# the held-tap vector field and its equilibrium equations
# ---------------------------------------------------------------------------------------
class _Loop:
    """Symbolic pieces of one closed loop: the equilibrium residual in Z = [X; taps; u] and
    the held-tap linearisation, as CasADi Functions with their Jacobians."""

    def __init__(self, simulator):
        cl = simulator.closed_loop
        self.cl = cl
        self.nX, self.nT = cl.n_x + cl.n_xc, cl.n_taps
        n = self.nX + self.nT
        X, taps, u, law = ca.MX.sym("X", self.nX), ca.MX.sym("taps", self.nT), ca.MX.sym("u"), \
            ca.MX.sym("law", 2)
        x, xc = X[:cl.n_x], X[cl.n_x:]
        y = x[0]
        u_now = u if cl.mode == "implicit" else taps[cl.n_y_taps]
        xc_dot, u_ctrl, _ = cl.controller_function(xc, y, x[cl.r:], taps, u_now, law)
        f = ca.vertcat(cl.plant_function(x, u)[0], xc_dot)        # u held as an unknown
        tap_eq = taps - ca.vertcat(ca.repmat(y, cl.n_y_taps, 1), ca.repmat(u, cl.n_u_taps, 1))
        Z = ca.vertcat(X, taps, u)
        residual = ca.vertcat(f, tap_eq, u - u_ctrl)
        self.residual = ca.Function("equilibrium_residual", [Z, law],
                                    [residual, ca.jacobian(residual, Z)])
        self.residual_only = ca.Function("residual", [Z, law], [residual])
        # held-tap linearisation: f_X, f_T, f_u and the controller's u_X, u_T, u_u
        self.linear = ca.Function("held_tap_linearisation", [X, taps, u, law],
                                  [ca.jacobian(f, X), ca.jacobian(f, taps), ca.jacobian(f, u),
                                   ca.jacobian(u_ctrl, X), ca.jacobian(u_ctrl, taps),
                                   ca.jacobian(u_ctrl, u)])
        S, L = ca.MX.sym("S", n), ca.MX.sym("law", 2)
        S_next = simulator.interval_function(S, L)[0]
        self.phi = ca.Function("one_period_map", [S, L], [S_next])
        self.jacobian = ca.Function("one_period_jacobian", [S, L], [ca.jacobian(S_next, S)])

    def consistent_u(self, Z, law) -> float:
        """u solving u = controller(.., u) at the state of Z (Newton on the last equation)."""
        Z = np.array(Z, dtype=float)
        for _ in range(50):
            r, J = self.residual(Z, law)
            r_u, d_u = float(r[-1]), float(J[-1, -1])
            if abs(r_u) <= 1e-14 * (1 + abs(Z[-1])) or d_u == 0:
                break
            Z[-1] -= r_u / d_u
        return float(Z[-1])

    def frozen(self, Z0, law, seed: int = 0) -> np.ndarray:
        """Mask of the states the law keeps constant: their equation and its gradient vanish at
        Z0 and at a random point near it (the weights and φ when a_ad = a_R = 0)."""
        n = Z0.size - 1
        mask = np.ones(n, dtype=bool)
        for Z in (Z0, Z0 + 1e-2 * np.random.default_rng(seed).standard_normal(Z0.size)):
            r, J = self._eval(Z, law)
            mask &= (r[:n] == 0) & np.all(J[:n] == 0, axis=1)
        return mask

    def solve(self, Z0, law, *, max_iter: int, bound: float, tol: float,
              pinned: Optional[np.ndarray] = None) -> tuple:
        """Gauss–Newton with minimal-norm steps in the unpinned coordinates, backtracking on
        ‖r‖₂ (the merit GN descends); returns (Z, ‖r‖_∞, iterations, converged)."""
        Z = np.asarray(Z0, dtype=float).copy()
        free = np.ones(Z.size, dtype=bool)
        if pinned is not None:
            free[:pinned.size] = ~pinned
        r, J = self._eval(Z, law)
        for it in range(max_iter + 1):
            norm = float(np.max(np.abs(r)))
            if norm <= tol * (1.0 + np.max(np.abs(Z))):
                return Z, norm, it, True
            if it == max_iter or np.max(np.abs(Z)) > bound:
                break
            # minimal-norm step in units of each unknown's own coupling |∂r_j/∂Z_j|: states with
            # restoring dynamics (plant, filters, taps) move freely, those without (weights,
            # an integrator) only as far as the equations need
            scale = np.abs(np.diag(J))[free] + 1e-3
            step = np.zeros(Z.size)
            step[free] = scale * np.linalg.lstsq(J[:, free] * scale, -r, rcond=1e-12)[0]
            merit, t = float(np.linalg.norm(r)), 1.0
            while t > 1e-6:
                rt = _dense(self.residual_only(Z + t * step, law)).ravel()
                if np.all(np.isfinite(rt)) and np.linalg.norm(rt) < merit:
                    break
                t /= 2
            else:
                break
            Z = Z + t * step
            r, J = self._eval(Z, law)
        return Z, float(np.max(np.abs(r))), it, False

    def _eval(self, Z, law) -> tuple:
        r, J = self.residual(Z, law)
        return _dense(r).ravel(), _dense(J)

    def kinks(self, Z, law) -> tuple:
        """Where the equilibrium equations are not differentiable at Z: the one-sided difference
        quotients differ (e.g. |φ| of Lemma 2's gain g at φ = 0, |ẽ| of (47) at ẽ = 0).
        Returns (coordinates, equations), index arrays."""
        n = Z.size - 1                     # the unknown u is not a state
        h = 1e-6 * (1.0 + np.abs(Z[:n]))
        steps = np.zeros((Z.size, 2 * n))
        steps[np.arange(n), np.arange(n)] = h
        steps[np.arange(n), n + np.arange(n)] = -h
        values = _dense(self.residual_only.map(2 * n)(Z[:, None] + steps, law))
        r0 = _dense(self.residual_only(Z, law))
        plus, minus = (values[:, :n] - r0) / h, (r0 - values[:, n:]) / h
        kink = np.abs(plus - minus) > 1e-3 * (1.0 + np.max(np.abs(plus), axis=0))
        return np.flatnonzero(kink.any(axis=0)), np.flatnonzero(kink.any(axis=1))

    def expm_transition(self, S, u, law, Td) -> tuple:
        """M from the held-tap linearisation and the ZOH expm (exact at an equilibrium), and the
        held-tap Jacobian A = ∂Ẋ/∂X."""
        cl, nX, nT = self.cl, self.nX, self.nT
        fX, fT, fu, uX, uT, uu = (_dense(a) for a in
                                  self.linear(S[:nX], S[nX:], u, law))
        # implicit function u = h(X, taps, u): du = (1 - h_u)^-1 (h_X dX + h_T dT); delayed: h_u = 0
        if cl.mode == "implicit":
            scale = 1.0 / (1.0 - float(uu[0, 0]))
        else:
            scale = 1.0
        uX, uT = scale * uX, scale * uT
        A = fX + fu @ uX
        B = fT + fu @ uT
        aug = np.zeros((nX + nT, nX + nT))
        aug[:nX, :nX], aug[:nX, nX:] = A * Td, B * Td
        E = scipy.linalg.expm(aug)
        M = np.zeros((nX + nT, nX + nT))
        M[:nX, :] = E[:nX, :]
        ny = cl.n_y_taps
        rows = nX + np.arange(nT)
        if ny:
            M[nX, 0] = 1.0                                       # y_tap_1 <- y(t_k)
            M[rows[1:ny], rows[:ny - 1]] = 1.0
        M[nX + ny, :] = uX @ M[:nX, :] + np.concatenate([np.zeros(nX), uT.ravel()])  # u(t_{k+1}^-)
        M[rows[ny + 1:], rows[ny:nT - 1]] = 1.0
        return M, A


# ---------------------------------------------------------------------------------------
# the analysis
# ---------------------------------------------------------------------------------------
def local_stability(simulator, law="L+ad-R", *, state_layout: Optional[dict] = None,
                    tol: float = RADIUS_TOLERANCE_FLOOR, null_tol: Optional[float] = None, epsilon: float = 1e-3,
                    directions: int = 3, max_iter: int = 60, x_start=None,
                    pin: Optional[tuple] = None, seed: int = 0,
                    progress: Progress = None) -> LocalStability:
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
        Band around |λ| = 1 (and around λ = 1 for the multiplicity count) where the verdict is
        undecided, widened to 10× the AD/expm mismatch of M when that is larger, plus 10× the
        eigenvalue's distance to the expm spectrum; with Td = 0.01 the default is a
        continuous rate of 1e-6 /s.
    null_tol : float, optional
        Singular values of M − I below it span the manifold directions (default ``tol / 10``).
    epsilon : float
        Size of the tangent perturbations of the re-solve test.
    directions : int
        Tangent directions tested (random combinations of the null space, ``seed``).
    max_iter : int
        Gauss–Newton iterations allowed.
    x_start : array_like, optional
        Plant state to start the rootfinder from (default 0; xc from
        ``ClosedLoop.initial_controller_state``).
    pin : tuple of str, optional
        Entries of S (by :func:`state_labels` name) held at their start value by the
        rootfinder.  Default ``("phi",)`` when S has a φ: φ̇ = γ_φ|ẽ|T⁻¹g ≥ 0 (47), so only
        φ ≥ φ0 is reachable, and a free φ lets the minimal-norm step meet u = v* with φ < 0
        (an anti-robust term).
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
    null_tol = tol / 10 if null_tol is None else positive_number(null_tol, "null_tol")
    epsilon = positive_number(epsilon, "epsilon")
    if not hasattr(simulator, "interval_function") or not hasattr(simulator, "closed_loop"):
        raise InputError(f"must be a Simulator, got {type(simulator).__name__}", "simulator")
    cl = simulator.closed_loop
    law_name, law_vec = cl.law(law)
    loop = _loop(simulator)
    names = state_labels(cl, state_layout)
    Z0 = _nominal_start(cl, loop, law_vec, x_start)
    bound = simulator.options.bound
    pin = _pin_names(pin, names)
    report("equilibrium (Gauss–Newton)", 0.0, 1.0)
    frozen = loop.frozen(Z0, law_vec, seed)
    pinned = frozen | np.isin(np.array(names), list(pin))
    Z, eq_res, iters, ok = loop.solve(Z0, law_vec, max_iter=max_iter, bound=bound, tol=1e-12,
                                      pinned=pinned)
    common = dict(method="numeric", law=law_name, law_vector=tuple(map(float, law_vec)),
                  mode=cl.mode, Td=cl.Td, equation_residual=eq_res, iterations=iters,
                  frozen_states=int(frozen.sum()), state_names=names)
    if not ok:
        return _no_equilibrium(Z, eq_res, iters, common, t0)
    S, u_star = Z[:-1], float(Z[-1])
    equilibrium = {n: float(v) for n, v in zip(cl.state_names, S[:cl.n_x])} | \
        {"u": u_star, "y": float(S[0])}
    residual = float(np.max(np.abs(_dense(loop.phi(S, law_vec)).ravel() - S)) / (1.0 + np.max(np.abs(S))))
    report("one-period Jacobian (sensitivities, expm cross-check)", 0.4, 1.0)
    M, M_ref, mismatch, kink_columns = _one_period_jacobian(loop, Z, law_vec, cl.Td)
    spectrum = _spectrum(M, M_ref, mismatch, tol=tol, null_tol=null_tol)
    k = spectrum.basis.shape[1]
    report(f"spectrum and manifold of equilibria (dimension {k})", 0.7, 1.0)
    check = _manifold_check(loop, Z, spectrum.basis, law_vec, epsilon=epsilon, directions=directions,
                            seed=seed, bound=bound, pinned=pinned, kinks=kink_columns,
                            names=names) if k else None
    result = dict(equilibrium=equilibrium, residual=residual, spectral_radius=spectrum.radius,
                  transverse_spectral_radius=spectrum.transverse_radius,
                  radius_tolerance=spectrum.radius_tolerance, manifold_dimension=k,
                  eigenvalues_near_one=spectrum.near_one, manifold_check=check,
                  eigenvalues=spectrum.eigenvalues, jacobian_mismatch=mismatch,
                  spectrum_mismatch=spectrum.mismatch, fixed_point=S)
    at = _equilibrium_text(S, u_star, residual, k, pinned_phi="phi" in pin and law_vec[1] != 0)
    return _verdict(result, spectrum, at, names, cl.Td, common, t0)


def _nominal_start(cl, loop, law_vec, x_start) -> np.ndarray:
    """Z0 = [S0; u0], the rootfinder's start: the plant at ``x_start`` (default 0), xc from
    ``ClosedLoop.initial_controller_state``, the taps at rest, u0 consistent with the controller."""
    x_start = np.zeros(cl.n_x) if x_start is None else np.asarray(x_start, dtype=float).ravel()
    if x_start.size != cl.n_x or not np.all(np.isfinite(x_start)):
        raise InputError(f"must be {cl.n_x} finite numbers {cl.state_names}", "x_start")
    S0 = np.concatenate([x_start, cl.initial_controller_state(x_start[0]),
                         cl.initial_taps(x_start[0])])
    Z0 = np.concatenate([S0, [0.0]])
    Z0[-1] = loop.consistent_u(Z0, law_vec)
    return Z0


def _pin_names(pin, names) -> tuple:
    """The entries of S held at their start value: ``pin``, checked against ``names``; default φ
    when S has one."""
    pin = tuple(n for n in ("phi",) if n in names) if pin is None else tuple(pin)
    unknown = sorted(set(pin) - set(names))
    if unknown:
        raise InputError(f"unknown state names {unknown}", "pin")
    return pin


def _no_equilibrium(Z, eq_res, iters, common, t0) -> LocalStability:
    """The undecided result when Gauss–Newton found no equilibrium (ended at Z)."""
    return LocalStability(
        holds=None, witness=None, equilibrium=None, residual=None, fixed_point=None,
        spectral_radius=None, transverse_spectral_radius=None, radius_tolerance=None,
        manifold_dimension=None, eigenvalues_near_one=None,
        manifold_check=None, eigenvalues=np.zeros(0, complex), jacobian_mismatch=None,
        spectrum_mismatch=None, wall_time=time.perf_counter() - t0, **common,
        reason=(f"no equilibrium found: Gauss–Newton from the nominal start ended after "
                f"{iters} iterations with equation residual {eq_res:.3g} (|S| up to "
                f"{np.max(np.abs(Z)):.3g})"))


def _one_period_jacobian(loop, Z, law_vec, Td) -> tuple:
    """M = ∂Φ/∂S at the equilibrium Z = [S*; u*] by AD through the integrator, its expm
    cross-check M_ref (module docstring, step 2) and their relative mismatch over the rows that
    are differentiable at S*; returns (M, M_ref, mismatch, kink coordinates)."""
    S, u_star = Z[:-1], float(Z[-1])
    M = _dense(loop.jacobian(S, law_vec))
    M_ref, A = loop.expm_transition(S, u_star, law_vec, Td)
    kink_columns, kink_rows = loop.kinks(Z, law_vec)
    smooth = np.setdiff1d(np.arange(loop.nX), _downstream(A, kink_rows))
    mismatch = float(np.max(np.abs(M[smooth] - M_ref[smooth]), initial=0.0)
                     / max(1.0, np.max(np.abs(M))))
    return M, M_ref, mismatch, kink_columns


class _Spectrum(NamedTuple):
    """The spectrum of M split into the manifold directions and the transverse part."""

    eigenvalues: np.ndarray       # of M, by decreasing modulus
    vectors: np.ndarray           # their eigenvectors (columns)
    basis: np.ndarray             # orthonormal basis of the null space of M − I
    transverse: np.ndarray        # indices of the eigenvalues left after the k nearest to 1
    near_one: int                 # eigenvalues within their band of 1
    radius: float                 # ρ = max |λ|
    transverse_radius: float      # ρ_t
    radius_tolerance: float       # τ
    mismatch: float               # largest distance to the expm spectrum


def _spectrum(M, M_ref, mismatch, *, tol, null_tol) -> _Spectrum:
    """Eigenvalues of M, the nullity k of M − I, the multiplicity of λ = 1, the transverse spectral
    radius ρ_t and its error estimate τ; each eigenvalue's band is max(tol, 10·mismatch) plus
    10× its distance to the nearest eigenvalue of M_ref."""
    eig, vec = np.linalg.eig(M)
    order = np.argsort(-np.abs(eig), kind="stable")
    eig, vec = eig[order], vec[:, order]
    # per eigenvalue: distance to the nearest eigenvalue of the expm matrix (its uncertainty)
    delta = np.min(np.abs(eig[:, None] - np.linalg.eigvals(M_ref)[None, :]), axis=1)
    basis = _null_space(M, null_tol)
    band = max(tol, 10 * mismatch) + 10 * delta
    near_one = np.argsort(np.abs(eig - 1.0), kind="stable")[:basis.shape[1]]
    transverse = np.delete(np.arange(eig.size), near_one)
    return _Spectrum(
        eigenvalues=eig, vectors=vec, basis=basis, transverse=transverse,
        near_one=int(np.sum(np.abs(eig - 1.0) <= band)), radius=float(np.max(np.abs(eig))),
        transverse_radius=float(np.max(np.abs(eig[transverse]))) if transverse.size else 0.0,
        radius_tolerance=_radius_tolerance(eig, band, transverse, tol),
        mismatch=float(np.max(delta, initial=0.0)))


def _equilibrium_text(S, u_star, residual, k, *, pinned_phi: bool) -> str:
    """The part of the reason that says where the loop was analysed (and, with φ pinned under
    adaptation, what the linearisation does not see)."""
    at = (f"equilibrium y* = {S[0]:.4g}, u* = {u_star:.4g} (‖Φ(S*) − S*‖ = {residual:.2g}·(1 + ‖S*‖)); "
          f"manifold of fixed points of dimension {k}")
    if pinned_phi:
        at += ("; φ held at φ0: φ̇ = γ_φ|ẽ|T⁻¹g ≥ 0 (47) moves nearby trajectories to larger φ, "
               "which the linearisation does not see")
    return at


def _verdict(result, spectrum, at, names, Td, common, t0) -> LocalStability:
    """The result: :func:`decide` of the numbers in ``result``, with the unstable eigenvalue's
    witness or the problems in the reason."""
    check = result["manifold_check"]
    holds, problems = decide(
        manifold_order=None if check is None else check["order"],
        **{name: result[name] for name in ("residual", "jacobian_mismatch", "manifold_dimension",
                                           "eigenvalues_near_one", "transverse_spectral_radius",
                                           "radius_tolerance")})
    witness, tau = None, result["radius_tolerance"]
    if holds is False:
        eig, transverse = spectrum.eigenvalues, spectrum.transverse
        top = int(transverse[np.argmax(np.abs(eig[transverse]))])
        witness = _witness(eig[top], spectrum.vectors[:, top], names, Td)
        reason = (f"unstable: transverse eigenvalue λ = {_format.complex_number(eig[top], 6)} of "
                  f"the one-period map, |λ| = {abs(eig[top]):.8g} > 1 + {tau:.2g} (rate "
                  f"{witness['rate']:.4g} /s), mode {_mode_text(witness['mode'])}; {at}")
    elif problems:
        reason = "undecided: " + "; ".join(problems) + f"; {at}"
    else:
        reason = (f"locally stable: transverse spectral radius {spectrum.transverse_radius:.8g} < 1 − {tau:.2g} "
                  f"(every trajectory near S* converges to a fixed point of the manifold); {at}")
    return LocalStability(holds=holds, witness=witness, reason=reason,
                          wall_time=time.perf_counter() - t0, **common, **result)

def _radius_tolerance(eig, band, transverse, tol: float) -> float:
    """τ of the transverse spectral radius ρ_t: the largest band of the transverse eigenvalues whose band
    reaches ρ_t (any of them may be the largest one); ``tol`` when there is none."""
    if not transverse.size:
        return float(tol)
    moduli = np.abs(eig[transverse])
    reach = moduli + band[transverse] >= moduli.max()
    return float(np.max(band[transverse][reach]))


def decide(*, residual: float, jacobian_mismatch: float, manifold_dimension: int, eigenvalues_near_one: int,
           manifold_order: Optional[float], transverse_spectral_radius: float,
           radius_tolerance: float) -> tuple:
    """The verdict of :func:`local_stability` from its numbers alone: ``(holds, problems)``.

    One function for the analysis and for ``verify``, which recomputes the numbers, accepts agreement within
    their tolerances and requires the stored verdict to be this function of the *stored* numbers (so a
    number that lands on the other side of a threshold on another machine cannot flip a verdict):

    1. the point and the matrix: ``residual`` = ‖Φ(S*) − S*‖∞/(1 + ‖S*‖∞) ≤ :data:`RESIDUAL_LIMIT` and the
       AD/expm ``jacobian_mismatch`` ≤ :data:`MISMATCH_LIMIT`, else undecided;
    2. unstable when ρ_t > 1 + τ (``transverse_spectral_radius``, ``radius_tolerance``:
       :func:`~nmpnn_design.core.verdict.exceeds`);
    3. stable when ρ_t < 1 − τ, the manifold of fixed points is confirmed (the re-solve test's order ≥
       :data:`ORDER_LIMIT`, as many eigenvalues within their band of 1 as its dimension); else undecided.
    """
    point = []
    if not residual <= RESIDUAL_LIMIT:
        point.append(f"‖Φ(S*) − S*‖ = {residual:.2g}·(1 + ‖S*‖): not a fixed point of the map")
    if not jacobian_mismatch <= MISMATCH_LIMIT:
        point.append(f"the AD and expm transition matrices differ by {jacobian_mismatch:.2g}")
    if point:
        return None, point
    side = exceeds(transverse_spectral_radius, 1.0, radius_tolerance)
    if side is True:
        return False, []
    problems = []
    if manifold_dimension and not (manifold_order is not None and manifold_order >= ORDER_LIMIT):
        problems.append("the re-solve test does not confirm a manifold of fixed points "
                        f"(distance order {manifold_order:.3g} in ε)")
    if eigenvalues_near_one != manifold_dimension:
        problems.append(f"{eigenvalues_near_one} eigenvalues within their band of 1 but nullity {manifold_dimension}: "
                        "eigenvalue 1 not semisimple, or a transverse eigenvalue near 1")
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


def _dense(value) -> np.ndarray:
    """A CasADi DM as a float ndarray (``full()``: much faster than ``np.array(DM)``)."""
    return value.full()


def _loop(simulator) -> _Loop:
    """The :class:`_Loop` of a simulator, built once (the Jacobians take about a second)."""
    loop = _LOOPS.get(simulator)
    if loop is None:
        loop = _LOOPS[simulator] = _Loop(simulator)
    return loop


_LOOPS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _null_space(M, null_tol) -> np.ndarray:
    """Orthonormal basis of the right singular vectors of M − I below ``null_tol``."""
    _, sv, vt = np.linalg.svd(M - np.eye(M.shape[0]))
    return vt[sv <= null_tol].T


def _manifold_check(loop, Z, basis, law, *, epsilon, directions, seed, bound, pinned, kinks,
                    names) -> dict:
    """Re-solve from S* + εv (v tangent): the distance to the fixed point found is O(ε²).

    Tangent directions are drawn from the null space of M − I with no component on the
    coordinates where the equations have a kink at S* (there the fixed-point set is only a
    Lipschitz graph and the distance is O(ε))."""
    if kinks.size:
        basis = basis @ scipy.linalg.null_space(basis[kinks, :])
    if basis.shape[1] == 0:
        return {"epsilon": epsilon, "distances": [], "order": float("nan"), "passed": False,
                "kinks": [names[i] for i in kinks]}
    rng = np.random.default_rng(seed)
    coeffs = rng.standard_normal((basis.shape[1], directions))
    vs = basis @ coeffs
    vs /= np.linalg.norm(vs, axis=0)
    distances, orders = [], []
    scale = 1.0 + np.max(np.abs(Z))
    floor = 1e-10 * scale            # the rootfinder's noise (it stops at a residual of 1e-12·scale)
    for v in vs.T:
        pair = []
        for eps in (epsilon, epsilon / 10):
            start = Z.copy()
            start[:-1] += eps * v
            start[-1] = loop.consistent_u(start, law)
            found, _, _, ok = loop.solve(start, law, max_iter=30, bound=bound, tol=1e-12,
                                         pinned=pinned)
            pair.append(float(np.linalg.norm(found[:-1] - start[:-1])) if ok else np.inf)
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
