"""The sampled-data closed loop as plain, picklable data (:class:`ClosedLoop`): the plant's and the controller's
CasADi Functions, the tapped delay line (eq. 35) and its bookkeeping (:mod:`nmpnn_design.closed_loop.simulate`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Optional, Sequence, Union

import casadi as ca
import numpy as np

from ..core.errors import InputError
from ..core.verdict import Brief
from ..model.spec import FEEDTHROUGH_MODES, LAWS

__all__ = ["ClosedLoop"]


# ---------------------------------------------------------------------------------------
# the closed loop as plain, picklable data
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True, repr=False)
class ClosedLoop(Brief):
    """Everything the simulator needs, as picklable data (CasADi Functions pickle).

    Build it with :meth:`from_parts` from a :class:`~nmpnn_design.model.plant.NormalFormPlant`
    and a controller following ``docs/controller-interface.md``.
    """

    plant_function: ca.Function
    state_names: tuple
    r: int
    n_eta: int
    controller_function: ca.Function
    xc0: np.ndarray
    mode: str
    Td: float
    n_y_taps: int
    n_u_taps: int
    signal_names: tuple
    laws: dict
    xc0_function: Optional[ca.Function] = None

    _key_numbers = ("n_x", "n_xc", "n_taps", "Td")

    def _headline(self) -> str:
        return f"plant ({', '.join(self.state_names)}) + controller, {self.mode} feedthrough"

    @classmethod
    def from_parts(cls, plant, controller) -> "ClosedLoop":
        """Check the controller against the interface contract and package it."""
        for attr in ("function", "xc0", "mode", "Td", "n_y_taps", "n_u_taps", "signal_names",
                     "law_vector"):
            if not hasattr(controller, attr):
                raise InputError(f"lacks the attribute {attr!r} of the controller interface "
                                 "(docs/controller-interface.md)", "controller")
        fn = controller.function
        if not isinstance(fn, ca.Function):
            raise InputError("controller.function must be a casadi.Function", "controller")
        expected_in = ["xc", "y", "eta", "taps", "u_now", "law"]
        expected_out = ["xc_dot", "u", "signals"]
        if fn.name_in() != expected_in or fn.name_out() != expected_out:
            raise InputError(f"controller.function must have inputs {expected_in} and outputs "
                             f"{expected_out}, got {fn.name_in()} -> {fn.name_out()}", "controller")
        mode = str(controller.mode)
        if mode not in FEEDTHROUGH_MODES:
            raise InputError(f"controller.mode must be one of {FEEDTHROUGH_MODES}, got {mode!r}", "controller")
        xc0 = np.asarray(controller.xc0, dtype=float).ravel()
        n_taps = int(controller.n_y_taps) + int(controller.n_u_taps)
        shapes = {"xc": xc0.size, "y": 1, "eta": plant.n_eta, "taps": n_taps, "u_now": 1, "law": 2}
        for name, size in shapes.items():
            got = fn.size_in(name)
            if got[0] * got[1] != size:
                raise InputError(f"controller.function input {name!r} has shape {got}, expected "
                                 f"{size} entries", "controller")
        signal_names = tuple(controller.signal_names)
        if fn.numel_out("signals") != len(signal_names):
            raise InputError(f"controller.function returns {fn.numel_out('signals')} signals but "
                             f"signal_names has {len(signal_names)}", "controller")
        if fn.numel_out("xc_dot") != xc0.size or fn.numel_out("u") != 1:
            raise InputError("controller.function outputs xc_dot / u have wrong sizes", "controller")
        if int(controller.n_u_taps) < 1:
            raise InputError("the delay line must hold at least one input tap (n_u_taps ≥ 1)",
                             "controller")
        Td = float(controller.Td)
        if not (math.isfinite(Td) and Td > 0):
            raise InputError(f"controller.Td must be positive, got {Td}", "controller")
        laws = {name: np.asarray(controller.law_vector(name), dtype=float).ravel() for name in LAWS}
        xc0.setflags(write=False)
        xc0_function = getattr(controller, "initial_state_function", None)
        if not isinstance(xc0_function, ca.Function):
            xc0_function = None
        return cls(plant_function=plant.dynamics_function, state_names=tuple(plant.state_names),
                   r=int(plant.r), n_eta=int(plant.n_eta), controller_function=fn, xc0=xc0, mode=mode,
                   Td=Td, n_y_taps=int(controller.n_y_taps), n_u_taps=int(controller.n_u_taps),
                   signal_names=signal_names, laws=laws, xc0_function=xc0_function)

    @property
    def n_x(self) -> int:
        return len(self.state_names)

    @property
    def n_xc(self) -> int:
        return int(self.xc0.size)

    @property
    def n_taps(self) -> int:
        return self.n_y_taps + self.n_u_taps

    def initial_controller_state(self, y0: float) -> np.ndarray:
        """xc(0) for the history y(t ≤ 0) = y0, u(t < 0) = 0.

        Uses the controller's optional ``initial_state_function(y0, taps0, u_hist)``
        (filter states at the steady state of that history, Lemma 2) when it has
        one, else the fixed ``xc0``.
        """
        if self.xc0_function is None:
            return np.array(self.xc0, dtype=float)
        return np.array(self.xc0_function(float(y0), self.initial_taps(y0), 0.0),
                        dtype=float).ravel()

    def plant_state(self, x0) -> np.ndarray:
        """The plant state vector of ``x0``: a dict by state name (missing names 0), a vector of
        :attr:`n_x` numbers, or None (the origin).

        Raises
        ------
        InputError
            (parameter ``x0``) unknown names, a wrong length or a non-finite entry.
        """
        if x0 is None:
            return np.zeros(self.n_x)
        if isinstance(x0, Mapping):
            unknown = set(x0) - set(self.state_names)
            if unknown:
                raise InputError(f"unknown state names {sorted(unknown)}; states are {self.state_names}", "x0")
            vec = np.array([float(x0.get(n, 0.0)) for n in self.state_names])
        else:
            vec = np.asarray(x0, dtype=float).ravel()
            if vec.size != self.n_x:
                raise InputError(f"must have {self.n_x} entries {self.state_names}, got {vec.size}", "x0")
        if not np.all(np.isfinite(vec)):
            raise InputError(f"must be finite, got {vec.tolist()}", "x0")
        return vec

    def initial_taps(self, y0: float) -> np.ndarray:
        """History before t = 0: y(0) in every y tap, u = 0 in every u tap."""
        return np.concatenate([np.full(self.n_y_taps, float(y0)), np.zeros(self.n_u_taps)])

    def shift_taps(self, taps, y_k, u_next):
        """Taps of [t_{k+1}, t_{k+2}) from those of [t_k, t_{k+1}) (works for numbers and MX)."""
        ny = self.n_y_taps
        y_part = ([y_k] + [taps[i] for i in range(ny - 1)]) if ny else []
        u_part = [u_next] + [taps[ny + i] for i in range(self.n_u_taps - 1)]
        parts = y_part + u_part
        if isinstance(taps, np.ndarray):
            return np.array([float(p) for p in parts])
        return ca.vertcat(*parts)

    def plant_states(self, values, name: str) -> np.ndarray:
        """``values`` as an (M, n_x) array of finite plant states, or InputError naming ``name``."""
        states = np.asarray(values, dtype=float)
        if states.ndim != 2 or states.shape[1] != self.n_x or states.shape[0] < 1:
            raise InputError(f"must be an (M, {self.n_x}) array of plant states {self.state_names}, got "
                             f"shape {states.shape}", name)
        if not np.all(np.isfinite(states)):
            raise InputError("must be finite", name)
        return states

    def law(self, law: Union[str, Sequence[float]]) -> tuple:
        """(name, vector) of a law given by name or as [a_ad, a_R]."""
        if isinstance(law, str):
            if law not in self.laws:
                raise InputError(f"unknown law {law!r}; choose one of {LAWS}", "law")
            return law, self.laws[law]
        vec = np.asarray(law, dtype=float).ravel()
        if vec.size != 2 or not np.all(np.isfinite(vec)):
            raise InputError(f"must be a law name {LAWS} or [a_ad, a_R], got {law!r}", "law")
        for name, v in self.laws.items():
            if np.array_equal(v, vec):
                return name, vec
        return f"[{vec[0]:g}, {vec[1]:g}]", vec
