"""Equilibria of the sampled-data closed loop: the held-tap equations, their root and its tangent space.

An equilibrium of the held-tap vector field with every y tap = y*, every u tap = u* and
u* = controller(..) is a fixed point of the one-period map Φ (docs/local-stability.md, "The
equilibrium").  This module holds the symbolic pieces of one loop (:class:`LoopEquations`), the
rootfinder (:func:`solve_equilibrium`: Gauss–Newton for the way there, Newton for the last digits,
acceptance by a *scaled* residual) and the manifold of equilibria through a root
(:func:`tangent_space`: the null space of the algebraic Jacobian, exact derivatives, no integrator).

Z = [X; taps; u] with X = [x; xc] (plant, controller): the unknown u closes the algebraic loop
u = controller(.., u) in ``implicit`` mode and is u(t_k^-) of the newest u tap in ``delayed`` mode.
"""

from __future__ import annotations

import itertools
import weakref
from typing import NamedTuple, Optional

import casadi as ca
import numpy as np
import scipy.linalg

from ..core.errors import InputError
from ..core.validate import nonnegative_number

__all__ = ["GAP_LIMIT", "NULL_RELATIVE", "SCALED_RESIDUAL_LIMIT", "LoopEquations", "Root", "Tangent", "equations_of",
           "landscape", "nominal_start", "phi_is_free", "scaled_residual", "solve_equilibrium", "start_point", "tangent_space"]

#: A root is accepted when every equation's residual is at most this fraction of the size of its terms
#: (:func:`scaled_residual`): rounding leaves about n·eps ≈ 1e-13 on the 200–600 equations of the library.
SCALED_RESIDUAL_LIMIT = 1e-11
#: Singular values of the algebraic Jacobian at most this fraction of the largest span its null space: rounding
#: puts the exact zeros at 2e-19–7e-18 of the largest on the plant library, the slowest transverse direction found
#: is 1.4e-11 of it (relative_degree_4: the slow adaptation mode), so the threshold sits three decades from each.
NULL_RELATIVE = 1e-14
#: The first non-null singular value must be at least this many times NULL_RELATIVE (relative to the largest) for the
#: manifold's dimension to be a fact of the equations, not of the threshold (relative_degree_4: 1360).
GAP_LIMIT = 100.0
#: The Newton polish starts only where the scaled Gauss–Newton left a scaled residual at most this: close enough for
#: Newton's local convergence.  From farther its minimal-norm steps along the slow transverse direction wander over
#: the manifold and land where rounding sends them (tuned paper: from 3.9e-5, on points whose ρ_t differed from 1.41
#: to 7.26 between two processes); there the root is not found, which is reproducible.
POLISH_FROM = 1e-8
#: φ is analysed at φ0 + this when φ0 = 0: Lemma 2's gain g contains |φ|, whose kink at 0 is reached from
#: above only (φ̇ = γ_φ|ẽ|T⁻¹g ≥ 0, (47)), so the right-sided derivative is the one a trajectory sees.
PHI_REACHABLE_SIDE = 1e-300


class LoopEquations:
    """Symbolic pieces of one closed loop: the equilibrium residual in Z = [X; taps; u], the held-tap
    linearisation and the one-period map, as CasADi Functions with their Jacobians."""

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

    def evaluate(self, Z, law) -> tuple:
        """(r, J) at Z as float arrays."""
        r, J = self.residual(Z, law)
        return dense(r).ravel(), dense(J)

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
            r, J = self.evaluate(Z, law)
            mask &= (r[:n] == 0) & np.all(J[:n] == 0, axis=1)
        return mask

    def kinks(self, Z, law) -> tuple:
        """Where the equilibrium equations are not differentiable at Z: the one-sided difference
        quotients differ (e.g. |φ| of Lemma 2's gain g at φ = 0, |ẽ| of (47) at ẽ = 0).
        Returns (coordinates, equations), index arrays."""
        n = Z.size - 1                     # the unknown u is not a state
        h = 1e-6 * (1.0 + np.abs(Z[:n]))
        steps = np.zeros((Z.size, 2 * n))
        steps[np.arange(n), np.arange(n)] = h
        steps[np.arange(n), n + np.arange(n)] = -h
        values = dense(self.residual_only.map(2 * n)(Z[:, None] + steps, law))
        r0 = dense(self.residual_only(Z, law))
        plus, minus = (values[:, :n] - r0) / h, (r0 - values[:, n:]) / h
        kink = np.abs(plus - minus) > 1e-3 * (1.0 + np.max(np.abs(plus), axis=0))
        return np.flatnonzero(kink.any(axis=0)), np.flatnonzero(kink.any(axis=1))

    def expm_transition(self, S, u, law, Td) -> tuple:
        """M from the held-tap linearisation and the ZOH expm (exact at an equilibrium), and the
        held-tap Jacobian A = ∂Ẋ/∂X."""
        cl, nX, nT = self.cl, self.nX, self.nT
        fX, fT, fu, uX, uT, uu = (dense(a) for a in self.linear(S[:nX], S[nX:], u, law))
        # implicit function u = h(X, taps, u): du = (1 - h_u)^-1 (h_X dX + h_T dT); delayed: h_u = 0
        scale = 1.0 / (1.0 - float(uu[0, 0])) if cl.mode == "implicit" else 1.0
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


def dense(value) -> np.ndarray:
    """A CasADi DM as a float ndarray (``full()``: much faster than ``np.array(DM)``)."""
    return value.full()


def equations_of(simulator) -> LoopEquations:
    """The :class:`LoopEquations` of a simulator, built once (the Jacobians take about a second)."""
    equations = _EQUATIONS.get(simulator)
    if equations is None:
        equations = _EQUATIONS[simulator] = LoopEquations(simulator)
    return equations


_EQUATIONS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def nominal_start(equations: LoopEquations, law_vec, x_start=None) -> np.ndarray:
    """Z0 = [S0; u0], the rootfinder's start: the plant at ``x_start`` (default 0), xc from
    ``ClosedLoop.initial_controller_state``, the taps at rest, u0 consistent with the controller."""
    cl = equations.cl
    x_start = np.zeros(cl.n_x) if x_start is None else np.asarray(x_start, dtype=float).ravel()
    if x_start.size != cl.n_x or not np.all(np.isfinite(x_start)):
        raise InputError(f"must be {cl.n_x} finite numbers {cl.state_names}", "x_start")
    S0 = np.concatenate([x_start, cl.initial_controller_state(x_start[0]), cl.initial_taps(x_start[0])])
    Z0 = np.concatenate([S0, [0.0]])
    Z0[-1] = equations.consistent_u(Z0, law_vec)
    return Z0


def start_point(equations: LoopEquations, law_vec, names, *, x_start=None, phi: Optional[float] = None) -> np.ndarray:
    """The rootfinder's start of the analysis: :func:`nominal_start` with φ (named ``"phi"`` in ``names``, the
    entries of S) at ``phi`` (default φ0), moved to :data:`PHI_REACHABLE_SIDE` when it is 0."""
    Z0 = nominal_start(equations, law_vec, x_start)
    if "phi" in names:
        i = names.index("phi")
        if phi is not None:
            Z0[i] = nonnegative_number(phi, "phi")
        if Z0[i] == 0.0:
            Z0[i] = PHI_REACHABLE_SIDE
        Z0[-1] = equations.consistent_u(Z0, law_vec)
    elif phi is not None:
        raise InputError("the controller has no φ state", "phi")
    return Z0


def phi_is_free(equations: LoopEquations, Z0, law_vec, names) -> bool:
    """Whether φ is a direction of the manifold of equilibria, to be held by the rootfinder: its equation does not
    depend on φ itself (∂φ̇/∂φ = 0 exactly at Z0, as in (47) and under projection inside its bound).  Under σ- or
    e-modification (away from ẽ = 0) φ is pulled back to φ0 and the equilibrium decides it; False when S has no φ."""
    if "phi" not in names:
        return False
    i = names.index("phi")
    return bool(equations.evaluate(Z0, law_vec)[1][i, i] == 0.0)


# ---------------------------------------------------------------------------------------
# the root
# ---------------------------------------------------------------------------------------
def scaled_residual(r, J, Z) -> float:
    """max_i |r_i| / s_i with s_i = Σ_j |J_ij|·max(|Z_j|, 1): each equation's residual relative to the
    size of its terms at the state's scale (a filter equation with coefficients 10³ and a weight
    equation with γ = 0.1 are judged alike).  An equation with no terms (s_i = 0) must vanish exactly."""
    scale = np.abs(J) @ np.maximum(np.abs(Z), 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(scale > 0, np.abs(r) / np.where(scale > 0, scale, 1.0), np.where(r == 0, 0.0, np.inf))
    return float(np.max(ratio, initial=0.0))


class Root(NamedTuple):
    """What :func:`solve_equilibrium` ended with."""

    Z: np.ndarray               # the last iterate [S; u]
    residual: float             # ‖r(Z)‖∞
    scaled_residual: float      # scaled_residual(r, J, Z)
    iterations: int             # Gauss–Newton + Newton iterations
    converged: bool             # scaled_residual ≤ SCALED_RESIDUAL_LIMIT
    stop: str                   # why the iteration ended


def solve_equilibrium(equations: LoopEquations, Z0, law, *, max_iter: int, bound: float,
                      pinned: Optional[np.ndarray] = None, near: bool = False) -> Root:
    """A root of the held-tap equations from Z0, the ``pinned`` states held.

    Gauss–Newton with minimal-norm steps in units of each unknown's own coupling |∂r_j/∂Z_j| and
    backtracking on ‖r‖₂ takes the iterate to the root (states with restoring dynamics move freely,
    weights and integrators only as far as the equations need: docs/local-stability.md); full Newton
    steps (minimal-norm, unscaled) then polish it.  ``near``: Z0 is close to the set of roots (the end of a run that
    converged) and the root wanted is the nearest: the Newton steps from Z0 alone are tried too and the accepted
    root closer to Z0 is returned (near a slow transverse direction either may travel far: tuned paper_repaired
    0.6 % with Gauss–Newton against 11 % with Newton alone, flexible_joint_inverted the other way round).
    Accepted when :func:`scaled_residual` ≤ :data:`SCALED_RESIDUAL_LIMIT`."""
    free = np.ones(np.asarray(Z0).size, dtype=bool)
    if pinned is not None:
        free[:pinned.size] = ~pinned
    Z0 = np.asarray(Z0, dtype=float).copy()
    Z, iterations, stop = _gauss_newton(equations, Z0, law, free, max_iter, bound)
    if scaled_residual(*equations.evaluate(Z, law), Z) <= POLISH_FROM:
        roots = [_root(equations, law, *_polish(equations, Z, law, free, bound), iterations, stop)]
    else:                                 # too far for Newton's local convergence: its steps would wander
        roots = [_root(equations, law, Z, 0, iterations, stop)]
    if near:
        roots.append(_root(equations, law, *_polish(equations, Z0, law, free, bound), 0, "Newton steps stalled"))
    accepted = [root for root in roots if root.converged]
    if not accepted:
        return roots[0]
    return min(accepted, key=lambda root: float(np.max(np.abs(root.Z - Z0))))


def _root(equations, law, Z, polished, iterations, stop) -> Root:
    """The :class:`Root` of an iterate Z reached after ``iterations`` + ``polished`` steps."""
    r, J = equations.evaluate(Z, law)
    scaled = scaled_residual(r, J, Z)
    converged = bool(np.all(np.isfinite(Z)) and scaled <= SCALED_RESIDUAL_LIMIT)
    return Root(Z=Z, residual=float(np.max(np.abs(r))), scaled_residual=scaled, iterations=iterations + polished,
                converged=converged, stop="converged" if converged else stop)


def _gauss_newton(equations, Z, law, free, max_iter, bound) -> tuple:
    """The scaled, backtracking Gauss–Newton of :func:`solve_equilibrium`: (Z, iterations, why it stopped)."""
    r, J = equations.evaluate(Z, law)
    for it in range(max_iter + 1):
        if scaled_residual(r, J, Z) <= SCALED_RESIDUAL_LIMIT:
            return Z, it, "converged"
        if it == max_iter:
            return Z, it, f"{max_iter} iterations"
        if np.max(np.abs(Z)) > bound:
            return Z, it, f"|S| left the bound {bound:g}"
        scale = np.abs(np.diag(J))[free] + 1e-3
        step = _step(J[:, free] * scale, r, 1e-12, Z.size, free, scale)
        if step is None:
            return Z, it, "the Jacobian is not finite or its SVD did not converge"
        t = _backtrack(equations, Z, step, law, float(np.linalg.norm(r)))
        if t is None:
            return Z, it, "the line search stalled"
        Z = Z + t * step
        r, J = equations.evaluate(Z, law)
    raise AssertionError("unreachable")                               # pragma: no cover


def _step(J_free, r, rcond, n, free, scale=1.0) -> Optional[np.ndarray]:
    """The minimal-norm solution of J_free·y = −r (``lstsq``, singular values below ``rcond`` of the largest cut),
    times ``scale``, in the free coordinates of a vector of size n; None when J or r is not finite or the SVD
    does not converge (the iteration then stops with what it has)."""
    if not (np.all(np.isfinite(J_free)) and np.all(np.isfinite(r))):
        return None
    try:
        y = np.linalg.lstsq(J_free, -r, rcond=rcond)[0]
    except np.linalg.LinAlgError:
        return None
    step = np.zeros(n)
    step[free] = scale * y
    return step


def _backtrack(equations, Z, step, law, merit) -> Optional[float]:
    """The largest t in 1, 1/2, … > 1e-6 with ‖r(Z + t·step)‖₂ < merit, or None."""
    t = 1.0
    while t > 1e-6:
        rt = dense(equations.residual_only(Z + t * step, law)).ravel()
        with np.errstate(over="ignore"):                # a trial far out: its norm may overflow (then refused)
            if np.all(np.isfinite(rt)) and np.linalg.norm(rt) < merit:
                return t
        t /= 2
    return None


def _polish(equations, Z, law, free, bound: float, iterations: int = 30) -> tuple:
    """Full minimal-norm Newton steps (``lstsq``, singular values below :data:`NULL_RELATIVE` of the largest
    cut: the manifold's directions), keeping the iterate of least :func:`scaled_residual`.  Not monotone on
    purpose: near a slow transverse direction the residual the scaled Gauss–Newton leaves (its line search
    stalls) needs a step 10⁵ times larger than itself, whose first iterate has a *larger* residual and whose
    second is at rounding level (relative_degree_4: 1.5e-10 → 1.7e-8 → 1.6e-17).  Returns (Z, steps taken)."""
    r, J = equations.evaluate(Z, law)
    best, best_scaled, current = Z, scaled_residual(r, J, Z), Z
    for taken in range(1, iterations + 1):
        step = _step(J[:, free], r, NULL_RELATIVE, Z.size, free)
        if step is None:
            return best, taken
        current = current + step
        if not np.all(np.isfinite(current)) or np.max(np.abs(current)) > bound:
            return best, taken
        r, J = equations.evaluate(current, law)
        scaled = scaled_residual(r, J, current)
        if not np.isfinite(scaled):
            return best, taken
        if scaled < best_scaled:
            best, best_scaled = current, scaled
        if best_scaled <= _ROUNDING or np.linalg.norm(step) <= 1e-15 * (1.0 + np.max(np.abs(current))):
            return best, taken
    return best, iterations


#: A scaled residual at rounding level: the polish stops there.
_ROUNDING = 1e-15


def landscape(equations: LoopEquations, law, box, *, pinned, bound: float, max_iter: int) -> list:
    """The rootfinder from the centre and the corners of the plant box ``box`` ((n_x, 2) bounds): one entry
    per start with the plant start, where it ended and its scaled residual, best first.  What "no root of
    the equations in the box" rests on when none converges."""
    box = np.asarray(box, dtype=float)
    starts = [box.mean(axis=1)] + [np.array(c) for c in itertools.product(*box)]
    out = []
    for x in starts:
        root = solve_equilibrium(equations, nominal_start(equations, law, x), law, max_iter=max_iter,
                                 bound=bound, pinned=pinned)
        out.append({"start": x.tolist(), "end": root.Z[:equations.cl.n_x].tolist(),
                    "scaled_residual": root.scaled_residual, "converged": root.converged, "stop": root.stop})
    return sorted(out, key=lambda entry: entry["scaled_residual"])


# ---------------------------------------------------------------------------------------
# the manifold of equilibria through the root
# ---------------------------------------------------------------------------------------
class Tangent(NamedTuple):
    """The tangent space of the set of equilibria at a root, from the algebraic Jacobian."""

    basis: np.ndarray                    # orthonormal (n_S, k): the S part of the null space of ∂r/∂Z
    complement: np.ndarray               # orthonormal (n_S, n_S − k), orthogonal to ``basis``
    dimension: int                       # k
    transverse_singular_value: float     # the first non-null singular value over the largest (1 when none)
    null_singular_value: float           # the largest null singular value over the largest (0 when k = 0)


def tangent_space(J: np.ndarray) -> Tangent:
    """Null space of the algebraic Jacobian J = ∂r/∂Z at a root, projected on S (the unknown u is the last
    coordinate of Z and follows S).  Its dimension is the number of singular values below
    :data:`NULL_RELATIVE` of the largest; ``transverse_singular_value``, the first one above, says how clearly
    (decide requires :data:`GAP_LIMIT` × NULL_RELATIVE).  It is known to about eps of the largest whatever the
    machine (a singular value's absolute error), so a certificate can store it.

    Each null vector is tangent to the set of roots (implicit function theorem on the non-null part), so
    this is the manifold of equilibria (NN weights with u_ad(W) = v*, φ, frozen states, any integrator
    state), exactly as the equations give it: no eigenvalue of the one-period map is compared with 1."""
    _, sv, vt = np.linalg.svd(J)
    top = sv[0] if sv.size and sv[0] > 0 else 1.0
    null = sv <= NULL_RELATIVE * top
    k = int(np.sum(null))
    basis = scipy.linalg.orth(vt[null].T[:-1]) if k else np.zeros((J.shape[1] - 1, 0))
    complement = scipy.linalg.null_space(basis.T) if k else np.eye(J.shape[1] - 1)
    return Tangent(basis=basis, complement=complement, dimension=int(basis.shape[1]),
                   transverse_singular_value=float(sv[~null][-1] / top) if np.any(~null) else 1.0,
                   null_singular_value=float(sv[null][0] / top) if k else 0.0)
