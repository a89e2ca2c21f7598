"""The outcome of one closed-loop run (:class:`SimulationResult`): the trajectory at the samples, the signals, the
status and why it stopped; exports to CSV, NPZ and JSON."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from ..core.files import atomic_path
from ..core.jsonable import to_jsonable
from ..core.verdict import Brief

__all__ = ["SimulationResult"]


# ---------------------------------------------------------------------------------------
# result
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, kw_only=True, repr=False)
class SimulationResult(Brief):
    """One closed-loop run (a failing run is a result too).

    Not a verdict: ``status`` says how the run ended, which is not a claim about the
    closed loop (an ``"ok"`` run may still oscillate; see :func:`nmpnn_design.closed_loop.basins.classify`
    for converged / bounded / diverged).  The repr is one line.

    Attributes
    ----------
    t : ndarray (K,)
        Sample instants t_k = k·Td that were reached (t_0 = 0).
    x : ndarray (K, n)
        Plant state [z; η] at t_k (columns ``state_names``).
    u : ndarray (K,)
        Control u(t_k^+) applied from t_k on.
    signals : dict
        Controller signals at t_k by name (``signal_names`` of the controller:
        e, e_tilde, y_d, v, u_L, u_ad, u_R, norm_w, norm_V, phi, ...).
    status : str
        ``"ok"``, ``"diverged"``, ``"solver_error"`` or ``"timeout"``.
    reason : str
        What happened, with the time and the offending value.
    t_stop : float
        Time the run reached: t_final when ``ok``; otherwise the sample where the
        bound was exceeded, or the start of the interval whose integration failed.
    t_final : float
        Requested horizon (rounded to a multiple of Td).
    mode, law : str
        Feedthrough mode used and control law (``"L"``, ``"L+ad"``, ``"L+ad-R"``).
    law_vector : tuple
        [a_ad, a_R] passed to the controller.
    x0 : ndarray
        Initial plant state.
    contraction : ndarray (K,) or None
        |∂u/∂u_now| at t_k (``implicit`` mode only; Assumption 3 needs < 1).
    xc : ndarray (K, n_xc) or None
        Controller state (only with ``store_controller_state``).
    wall_time : float
        Seconds spent in the run (construction excluded).
    solver_messages : tuple
        SUNDIALS / CasADi diagnostics printed during the run (deduplicated),
        captured instead of flooding stderr.
    integrator : str
        What integrated the run: a compiled pair (``"rk43"``, ``"dopri5"``, ``"bs32"``),
        ``"cvodes"`` or ``"idas"``.
    integrator_stats : dict
        Compiled pairs: accepted / rejected steps, right-hand-side evaluations, and
        ``fallbacks``: ``[t_k, why]`` of every interval CVODES integrated instead.
    final_state : ndarray or None
        The loop's whole state S = [x; xc; taps] where the run ended (at t_stop, or the start of the
        interval that failed): where a run that converges sits on the manifold of equilibria
        (:mod:`nmpnn_design.closed_loop.manifold`).
    """

    t: np.ndarray
    x: np.ndarray
    state_names: tuple
    u: np.ndarray
    signals: dict
    status: str
    reason: str
    t_stop: float
    t_final: float
    mode: str
    law: str
    law_vector: tuple
    Td: float
    x0: np.ndarray
    contraction: Optional[np.ndarray] = None
    xc: Optional[np.ndarray] = None
    wall_time: float = 0.0
    options: dict = field(default_factory=dict)
    solver_messages: tuple = ()
    integrator: str = ""
    integrator_stats: dict = field(default_factory=dict)
    final_state: Optional[np.ndarray] = None

    _key_numbers = ("t_stop", "t_final", "wall_time")

    def _headline(self) -> str:
        head = f"{self.status}, law {self.law} ({self.mode})"
        if len(self.t):
            head += f", final y = {float(self.x[-1, 0]):.4g}"
        return head if self.status == "ok" else f"{head}: {self.reason}"

    @property
    def ok(self) -> bool:
        """True when the whole horizon was simulated within the bound."""
        return self.status == "ok"

    @property
    def y(self) -> np.ndarray:
        """Output y = z1."""
        return self.x[:, 0]

    @property
    def eta(self) -> np.ndarray:
        """Internal state η (K, n_eta)."""
        return self.x[:, [i for i, n in enumerate(self.state_names) if n.startswith("eta")]]

    def __getitem__(self, name: str) -> np.ndarray:
        """A column by name: ``"t"``, a state name, ``"u"``, ``"y"`` or a controller signal."""
        if name == "t":
            return self.t
        if name == "u":
            return self.u
        if name == "y":
            return self.y
        if name in self.state_names:
            return self.x[:, self.state_names.index(name)]
        if name in self.signals:
            return self.signals[name]
        raise KeyError(f"no column {name!r}; available: {', '.join(self.columns)}")

    @property
    def columns(self) -> tuple:
        return ("t",) + self.state_names + ("u",) + tuple(self.signals)

    def table(self) -> np.ndarray:
        """All columns as one (K, len(columns)) array."""
        return np.column_stack([self[c] for c in self.columns])

    def to_csv(self, path) -> Path:
        """Write every column (``columns``) with a header row; returns the path."""
        path = Path(path)
        with atomic_path(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(self.columns)
            for row in self.table():
                writer.writerow([repr(float(v)) for v in row])
        return path

    def to_npz(self, path) -> Path:
        """Write the arrays and the summary (as a JSON string under ``summary``)."""
        import json

        path = Path(path)
        arrays = {c: self[c] for c in self.columns}
        if self.contraction is not None:
            arrays["contraction"] = self.contraction
        if self.xc is not None:
            arrays["xc"] = self.xc
        with atomic_path(path if path.suffix == ".npz" else path.with_name(path.name + ".npz")) as tmp:
            np.savez(tmp, summary=json.dumps(self.to_dict()), **arrays)
        return path

    def final(self, name: str) -> float:
        """Last recorded value of a column."""
        return float(self[name][-1])

    def to_dict(self) -> dict:
        """Summary: status, reason, times, and for every column its final, max |.| and
        the max |.| over the last 10 % of the horizon reached."""
        n = len(self.t)
        tail = slice(max(0, n - max(1, n // 10)), n)
        stats = {}
        for c in self.columns[1:]:
            v = self[c]
            finite = v[np.isfinite(v)]
            stats[c] = {"final": float(v[-1]) if n else float("nan"),
                        "max_abs": float(np.max(np.abs(finite))) if finite.size else float("nan"),
                        "tail_max_abs": float(np.nanmax(np.abs(v[tail]))) if n and
                        np.isfinite(v[tail]).any() else float("nan")}
        out = {"status": self.status, "reason": self.reason, "t_stop": self.t_stop,
               "t_final": self.t_final, "mode": self.mode, "law": self.law,
               "law_vector": list(self.law_vector), "Td": self.Td, "n_samples": n,
               "x0": dict(zip(self.state_names, map(float, self.x0))),
               "wall_time": self.wall_time, "options": self.options, "columns": stats,
               "solver_messages": list(self.solver_messages), "integrator": self.integrator,
               "integrator_stats": self.integrator_stats}
        if self.contraction is not None and self.contraction.size:
            out["max_contraction"] = float(np.nanmax(self.contraction))
        return to_jsonable(out)
