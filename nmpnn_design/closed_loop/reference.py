"""An independent reference for the simulator (:func:`simulate_reference`): scipy's ``solve_ivp`` with its own tap
bookkeeping, sharing only the plant and controller Functions with :class:`~nmpnn_design.closed_loop.simulate.Simulator`."""

from __future__ import annotations

import numpy as np

from ..core.errors import InputError, SimulationError
from .loop import ClosedLoop

__all__ = ["simulate_reference"]


# ---------------------------------------------------------------------------------------
# independent reference: scipy solve_ivp with its own tap bookkeeping
# ---------------------------------------------------------------------------------------
def simulate_reference(closed_loop: ClosedLoop, x0, law, t_final: float, *, rtol: float = 1e-8,
                       atol: float = 1e-10, method: str = "LSODA") -> dict:
    """Reference solution with :func:`scipy.integrate.solve_ivp`, sharing only the
    plant and controller Functions with :class:`Simulator` (numeric calls, no
    CasADi integrator, own delay-line bookkeeping).  ``delayed`` mode only.

    Returns ``{"t": (K,), "x": (K, n), "u": (K,), "xc_final": ndarray}`` at the
    samples t_k; raises :class:`SimulationError` if solve_ivp fails.
    """
    from scipy.integrate import solve_ivp

    cl = closed_loop
    if cl.mode != "delayed":
        raise InputError("the scipy reference covers the delayed mode only", "closed_loop")
    law_vec = cl.law(law)[1]
    x0 = np.asarray(x0, dtype=float).ravel()
    nx = cl.n_x
    ctrl = cl.controller_function
    plant = cl.plant_function
    n = int(round(t_final / cl.Td))
    ny = cl.n_y_taps
    y_hist = [x0[0]] * ny           # y(t_{k-1}), ..., newest first
    u_hist = [0.0] * cl.n_u_taps    # u(t_k^-), ..., newest first
    X = np.concatenate([x0, cl.initial_controller_state(x0[0])])

    def controller_at(Xv, taps):
        xc_dot, u, _ = ctrl(Xv[nx:], Xv[0], Xv[cl.r:nx], taps, taps[ny], law_vec)
        return np.asarray(xc_dot, dtype=float).ravel(), float(u)

    ts, xs, us = [], [], []
    for k in range(n):
        taps = np.array(y_hist + u_hist, dtype=float)
        ts.append(k * cl.Td)
        xs.append(X[:nx].copy())
        us.append(controller_at(X, taps)[1])

        def rhs(_t, Xv, taps=taps):
            xc_dot, u = controller_at(Xv, taps)
            xdot = np.asarray(plant(Xv[:nx], u)[0], dtype=float).ravel()
            return np.concatenate([xdot, xc_dot])

        sol = solve_ivp(rhs, (0.0, cl.Td), X, method=method, rtol=rtol, atol=atol)
        if not sol.success:
            raise SimulationError(f"solve_ivp failed on [{k * cl.Td}, {(k + 1) * cl.Td}]: "
                                  f"{sol.message}", "reference")
        y_k = X[0]
        X = sol.y[:, -1]
        u_next = controller_at(X, taps)[1]
        y_hist = ([y_k] + y_hist[:-1]) if ny else []
        u_hist = [u_next] + u_hist[:-1]
    taps = np.array(y_hist + u_hist, dtype=float)
    ts.append(n * cl.Td)
    xs.append(X[:nx].copy())
    us.append(controller_at(X, taps)[1])
    return {"t": np.array(ts), "x": np.array(xs), "u": np.array(us), "xc_final": X[nx:].copy()}
