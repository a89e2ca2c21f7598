"""Long-horizon behaviour of one closed-loop run, classified by rate (issue 23 item 4: the classes; the evidence
and basin claims do not use them yet).

A fixed window ("|x| below 0.05 over the last tenth") calls a run converged that converges like t^−0.7 while an
adaptive parameter grows without bound — parameter drift, the classic failure of adaptive laws without leakage or
projection.  :func:`long_run_behaviour` reads the tail of a run instead:

* the **envelope** of the tracking error (the largest |e| over each of ``windows`` consecutive windows of the
  tail), fitted in two ways: log E against t (exponential decay, rate r in 1/s) and log E against log t (algebraic
  decay, exponent a); the better fit (larger R²) names the decay;
* each **adaptive parameter** (φ, ‖w‖, ‖V‖ when the controller records them) against its own tail: its change over
  the last quarter of the run against the quarter before; a geometric settling shrinks it (ratio below
  :data:`SETTLING_RATIO`), a power law t^b keeps it near 1 (b = 0.64: 0.88), so the parameter *drifts*, with the
  exponent b of log |p(t) − p(0)| against log t reported.

Classes (:data:`LONG_RUN_CLASSES`), the first that applies: ``diverged`` (the run stopped: state beyond the bound
or non-finite); ``failed`` (the integration stopped otherwise: a solver error, a timeout); ``drifting`` (a
parameter does not settle over the horizon — "not settled within the horizon" also covers a settling slower than
the run); ``converged`` (the envelope reaches the numerical floor, or decays
exponentially: R² ≥ :data:`FIT_R2` with a negative rate); ``slowly converging`` (algebraic decay fits better, a < 0);
``bounded`` (the envelope neither decays nor grows: an oscillation or an offset).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from ..core import format as _format
from ..core.errors import InputError
from ..core.jsonable import dataclass_to_dict
from ..core.verdict import Brief
from .result import SimulationResult

__all__ = ["LONG_RUN_CLASSES", "SETTLING_RATIO", "FIT_R2", "LongRunBehaviour", "long_run_behaviour"]

#: The classes of :func:`long_run_behaviour`, in the order they are tested.
LONG_RUN_CLASSES = ("diverged", "failed", "drifting", "converged", "slowly converging", "bounded")
#: A parameter settles when its change over the last quarter of the run is below this fraction of its change over the
#: quarter before (a power law t^b with 0 < b ≤ 1 gives 0.84–0.9; an exponential with a time constant of a tenth of
#: the run gives 0.08).
SETTLING_RATIO = 0.5
#: Least R² of the envelope's exponential fit for "converged" by rate.
FIT_R2 = 0.9
#: The adaptive parameters read from a run's signals when present (Lemma 2's φ, the weight norms).
PARAMETERS = ("phi", "norm_w", "norm_V")


@dataclass(frozen=True, kw_only=True, repr=False)
class LongRunBehaviour(Brief):
    """The class of a run's tail and the numbers it follows from.

    Attributes
    ----------
    label : str
        One of :data:`LONG_RUN_CLASSES`.
    reason : str
        The class with its numbers, in words.
    rate : float or None
        −slope of log E against t over the tail (1/s; > 0: exponential decay), None without an envelope.
    exponent : float or None
        Slope of log E against log t (|e| ~ t^exponent).
    fit_r2 : dict
        R² of the two fits, ``{"exponential": …, "algebraic": …}``.
    drift : dict
        Parameter name -> ``{"ratio": last-quarter change / previous-quarter change, "exponent": b of
        |p(t) − p(0)| ~ t^b over the tail, "settled": bool}``.
    envelope : tuple
        ``(t, E)``: the window midpoints and the envelope of |e| (not in ``to_dict``).
    t_final : float
    """

    label: str
    reason: str
    rate: Optional[float]
    exponent: Optional[float]
    fit_r2: dict = field(default_factory=dict)
    drift: dict = field(default_factory=dict)
    envelope: tuple = ((), ())
    t_final: float = 0.0

    _key_numbers = ("label", "rate", "exponent")

    def to_dict(self) -> dict:
        return dataclass_to_dict(self, exclude=("envelope",))


def _fit(x: np.ndarray, y: np.ndarray) -> tuple:
    """(slope, R²) of the least-squares line through (x, y)."""
    slope, intercept = np.polyfit(x, y, 1)
    residual = y - (slope * x + intercept)
    total = float(np.sum((y - y.mean()) ** 2))
    return float(slope), (1.0 - float(np.sum(residual ** 2)) / total) if total > 0 else 1.0


def _envelope(t: np.ndarray, x: np.ndarray, start: float, windows: int) -> tuple:
    """Window midpoints and max |x| over ``windows`` equal windows of [start, t_end]."""
    edges = np.linspace(start, t[-1], windows + 1)
    mids, values = [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        inside = (t >= lo) & (t <= hi)
        if inside.any():
            mids.append(0.5 * (lo + hi))
            values.append(float(np.max(np.abs(x[inside]))))
    return np.array(mids), np.array(values)


def _parameter_drift(t: np.ndarray, p: np.ndarray, start: float) -> dict:
    """The settling test of one parameter over the tail (module docstring)."""
    quarter = 0.5 * (t[-1] - start)                 # the tail is the last half: two quarters of the run
    at = lambda time: float(np.interp(time, t, p))
    previous = abs(at(start + quarter) - at(start))
    last = abs(at(t[-1]) - at(start + quarter))
    scale = 1e-9 * (1.0 + float(np.max(np.abs(p))))
    ratio = last / previous if previous > scale else (0.0 if last <= scale else float("inf"))
    tail = t >= start
    moved = np.abs(p[tail] - p[0]) + scale           # the way travelled since the start of the run
    exponent = _fit(np.log(t[tail][1:]), np.log(moved[1:]))[0] if tail.sum() > 2 else None
    return {"ratio": float(ratio), "exponent": exponent, "settled": bool(last <= scale or ratio < SETTLING_RATIO)}


def long_run_behaviour(result: SimulationResult, *, tail_fraction: float = 0.5, windows: int = 16,
                       parameters: Sequence[str] = PARAMETERS, floor: float = 1e-12) -> LongRunBehaviour:
    """Classify the tail of a run by rate (module docstring).

    Parameters
    ----------
    result : SimulationResult
        A run long enough for its tail to show the rate (its ``e`` signal is the tracking error; without one the
        output y is used).
    tail_fraction : float
        The part of the run read (default the last half).
    windows : int
        Windows of the envelope (≥ 4).
    parameters : sequence of str
        Signals of the adaptive parameters tested for drift (those the run has).
    floor : float
        An envelope below it is numerically zero (converged, whatever the fit).
    """
    if not isinstance(result, SimulationResult):
        raise InputError(f"must be a SimulationResult, got {type(result).__name__}", "result")
    if not 0 < tail_fraction <= 1:
        raise InputError(f"must be in (0, 1], got {tail_fraction!r}", "tail_fraction")
    if windows < 4:
        raise InputError(f"must be at least 4, got {windows!r}", "windows")
    t = np.asarray(result.t, float)
    if result.status != "ok" or result.t_stop < result.t_final:
        return LongRunBehaviour(label="diverged" if result.status == "diverged" else "failed", rate=None,
                                exponent=None, t_final=result.t_final,
                                reason=f"the run stopped at t = {result.t_stop:.4g} s ({result.status}): {result.reason}")
    if t.size < 2 * windows:
        raise InputError(f"has {t.size} samples; the envelope needs at least {2 * windows}", "result")
    start = t[-1] - tail_fraction * (t[-1] - t[0])
    error = np.asarray(result["e"] if "e" in result.signals else result.y, float)
    mids, env = _envelope(t, error, start, windows)
    drift = {name: _parameter_drift(t, np.asarray(result[name], float), start)
             for name in parameters if name in result.signals}
    positive = mids > 0
    log_env = np.log(np.maximum(env, floor))
    slope_exp, r2_exp = _fit(mids, log_env)
    slope_alg, r2_alg = _fit(np.log(mids[positive]), log_env[positive]) if positive.sum() > 2 else (None, -np.inf)
    common = dict(rate=-slope_exp, exponent=slope_alg, fit_r2={"exponential": r2_exp, "algebraic": r2_alg},
                  drift=drift, envelope=(mids, env), t_final=result.t_final)
    drifting = {name: d for name, d in drift.items() if not d["settled"]}
    decay = (f"|e| ≤ {env[-1]:.3g} at the end, decay rate {-slope_exp:.3g}/s (R² {r2_exp:.3f}), "
             f"algebraic exponent {slope_alg:.3g} (R² {r2_alg:.3f})")
    if drifting:
        grows = "; ".join(f"{name} keeps moving (last/previous quarter {d['ratio']:.2f}, |Δ| ~ t^{d['exponent']:.2f})"
                          for name, d in drifting.items())
        return LongRunBehaviour(label="drifting", reason=f"drifting: {grows}; {decay}", **common)
    if env[-1] <= floor or (slope_exp < 0 and r2_exp >= FIT_R2 and r2_exp >= r2_alg):
        return LongRunBehaviour(label="converged", reason=f"converged: {decay}", **common)
    if slope_alg is not None and slope_alg < 0 and r2_alg > r2_exp:
        return LongRunBehaviour(label="slowly converging", reason=f"slowly converging like t^{slope_alg:.2f}: {decay}",
                                **common)
    return LongRunBehaviour(label="bounded", reason=f"bounded, not decaying: {decay} "
                                                    f"(over {_format.value(result.t_final)} s)", **common)
