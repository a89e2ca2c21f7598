"""The closed loop as a python-control ``nlsys`` (python-control interop, issue 15 item 4).

The loop of :mod:`nmpnn_design.closed_loop.simulate` is hybrid: plant (1) and controller states
evolve continuously while the tapped delay line (eq. 35) is sampled at t_k = k Td and
held in between.  It is represented faithfully as

* :func:`closed_loop_nlsys`: a continuous ``control.nlsys`` with state X = [x; xc]
  (plant state [z; eta], controller state), *input* the held taps and outputs (y, u),
  whose right-hand side is the plant's ``dynamics_function`` in feedback with the
  controller Function of ``docs/controller-interface.md`` (``delayed`` mode: u(t)
  inside zeta is the newest u tap); the law [a_ad, a_R] is the parameter ``law``;
* :func:`nlsys_response`: the zero-order hold of the taps, one
  ``control.input_output_response`` per interval [t_k, t_{k+1}) with the taps
  constant, the line shifted between calls by :meth:`ClosedLoop.shift_taps`
  (y taps <- y(t_k), u taps <- u(t_{k+1}^-)).

The other direction (python-control objects into the toolbox) is
:func:`nmpnn_design.error_dynamics.transfer.as_rational` / :func:`~nmpnn_design.error_dynamics.transfer.statespace_tf`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Optional, Sequence, Union

import numpy as np

from ..core.errors import InputError, SimulationError
from .loop import ClosedLoop

if TYPE_CHECKING:
    from control import NonlinearIOSystem

    from ..core.types import StateValues
    from .simulate import Simulator

__all__ = ["closed_loop_nlsys", "nlsys_response"]


def _closed_loop(system) -> ClosedLoop:
    cl = getattr(system, "closed_loop", system)
    if not isinstance(cl, ClosedLoop):
        raise InputError("give a ClosedLoop or a Simulator", "system")
    if cl.mode != "delayed":
        raise InputError("the nlsys covers the delayed feedthrough mode (the implicit mode "
                         "is a DAE)", "system")
    return cl


def closed_loop_nlsys(system: Union[ClosedLoop, Simulator], law: Union[str, Sequence[float]] = "L") -> NonlinearIOSystem:
    """The closed loop of plant (1) and controller as a ``control.nlsys`` (module docstring).

    Parameters
    ----------
    system : ClosedLoop or Simulator
        ``delayed`` feedthrough mode.
    law : str or [a_ad, a_R]
        Default value of the parameter ``law`` (``"L"``: u_L only, eq. (18) with
        a_ad = a_R = 0).

    Returns
    -------
    control.NonlinearIOSystem
        States ``state_names + xc[i]``, inputs ``tap[j]`` (the held delay line), outputs
        ``y``, ``u``; parameter ``law`` (a length-2 vector).
    """
    import control

    cl = _closed_loop(system)
    nx, r, ny = cl.n_x, cl.r, cl.n_y_taps
    ctrl, plant = cl.controller_function, cl.plant_function

    def control_of(X, taps, params):
        xc_dot, u, _ = ctrl(X[nx:], X[0], X[r:nx], taps, taps[ny], params["law"])
        return xc_dot, float(u)

    def updfcn(_t, X, taps, params):
        xc_dot, u = control_of(X, taps, params)
        return np.concatenate([np.asarray(plant(X[:nx], u)[0], dtype=float).ravel(),
                               np.asarray(xc_dot, dtype=float).ravel()])

    def outfcn(_t, X, taps, params):
        return np.array([X[0], control_of(X, taps, params)[1]])

    return control.nlsys(updfcn, outfcn, inputs=[f"tap[{j}]" for j in range(cl.n_taps)],
                         outputs=["y", "u"],
                         states=list(cl.state_names) + [f"xc[{i}]" for i in range(cl.n_xc)],
                         params={"law": np.array(cl.law(law)[1])}, name="nmpnn_closed_loop")


def nlsys_response(system: Union[ClosedLoop, Simulator], x0: StateValues, law: Union[str, Sequence[float]] = "L",
                   t_final: float = 1.0, *, rtol: float = 1e-10,
                   atol: float = 1e-12, method: str = "DOP853", xc0: Optional[np.ndarray] = None,
                   model: Optional[NonlinearIOSystem] = None) -> dict:
    """Run :func:`closed_loop_nlsys` under the zero-order hold of the delay line from the plant state ``x0`` (a dict
    by state name or a vector, as :meth:`Simulator.run`: :meth:`ClosedLoop.plant_state`).

    Each interval [t_k, t_{k+1}) is one ``control.input_output_response`` (solve_ivp
    ``method`` at ``rtol`` / ``atol``) with the taps held; the line starts from the history
    y(t <= 0) = y(0), u = 0 (:meth:`ClosedLoop.initial_taps`) and xc(0) from
    :meth:`ClosedLoop.initial_controller_state`, as :meth:`Simulator.run`.

    Parameters
    ----------
    system : Simulator or ClosedLoop
        The closed loop.
    x0 : mapping or array_like
        The initial plant state.
    law : {"L", "L+ad", "L+ad-R"}
        The control law.
    t_final : float
        The horizon (s), a whole number of sample periods.
    rtol, atol : float
        Tolerances of ``solve_ivp``.
    method : str
        The ``solve_ivp`` method.
    xc0 : array_like, optional
        The controller's initial state (default: :meth:`ClosedLoop.initial_controller_state`).
    model : control.NonlinearIOSystem, optional
        A :func:`closed_loop_nlsys` of this loop and law from an earlier call (built when omitted).

    Returns
    -------
    dict
        ``"t"`` (K,), ``"x"`` (K, n_x) plant states and ``"u"`` (K,) at the samples t_k
        (u(t_k) from the taps of [t_k, t_{k+1}), the last from those of the final
        interval), ``"xc_final"``; ``"model"`` the nlsys used (pass it back as ``model``
        to reuse it).
    """
    import control

    cl = _closed_loop(system)
    law_vec = np.array(cl.law(law)[1])
    model = closed_loop_nlsys(cl, law) if model is None else model
    x0 = cl.plant_state(x0)
    X = np.concatenate([x0, cl.initial_controller_state(x0[0]) if xc0 is None
                        else np.asarray(xc0, dtype=float).ravel()])
    taps = cl.initial_taps(x0[0])
    n = int(round(t_final / cl.Td))
    params = {"law": law_vec}
    ts, xs, us = [], [], []
    for k in range(n + 1):
        ts.append(k * cl.Td)
        xs.append(X[:cl.n_x].copy())
        us.append(float(model.output(0.0, X, taps, params=params)[1]))
        if k == n:
            break
        resp = control.input_output_response(
            model, timepts=[0.0, cl.Td], inputs=np.tile(taps[:, None], (1, 2)), initial_state=X,
            params=params, solve_ivp_method=method,
            solve_ivp_kwargs={"rtol": rtol, "atol": atol})
        if not resp.success:
            raise SimulationError(f"input_output_response failed on interval {k}: "
                                  f"{resp.message}", "system")
        y_k, X = X[0], np.asarray(resp.states, dtype=float)[:, -1]
        taps = cl.shift_taps(taps, y_k, float(model.output(0.0, X, taps, params=params)[1]))
    return {"t": np.array(ts), "x": np.array(xs), "u": np.array(us),
            "xc_final": X[cl.n_x:].copy(), "model": model}
