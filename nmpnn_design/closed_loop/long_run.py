"""Long-horizon behaviour of closed-loop runs, classified by rate (issue 23 item 4), and the long-run evidence of
the claims (:class:`~nmpnn_design.claims.theorem3.LongRuns`).

A fixed window ("|x| below 0.05 over the last tenth") calls a run converged that converges like t^−0.7 while an
adaptive parameter grows without bound — parameter drift, the classic failure of adaptive laws without leakage or
projection.  :func:`long_run_behaviour` reads the tail of a run instead:

* the **envelope** of the tracking error (the largest |e| over each of ``windows`` consecutive windows of the
  tail), fitted in two ways: log E against t (exponential decay, rate r in 1/s) and log E against log t (algebraic
  decay, exponent a);
* each **adaptive parameter** (φ, ‖w‖, ‖V‖ when the controller records them) against its own tail: its change over
  the last quarter of the run against the quarter before; a geometric settling shrinks it (ratio below
  :data:`SETTLING_RATIO`), a power law t^b keeps it near 1 (b = 0.64: 0.88), so the parameter *drifts*, with the
  exponent b of log |p(t) − p(0)| against log t reported.

Classes (:data:`LONG_RUN_CLASSES`), the first that applies: ``diverged`` (the run stopped: state beyond the bound
or non-finite); ``failed`` (the integration stopped otherwise: a solver error, a timeout); ``drifting`` (a
parameter does not settle over the horizon — "not settled within the horizon" also covers a settling slower than
the run; a parameter moving less than :data:`DRIFT_FLOOR` of its size has settled); ``converged`` (the envelope
ends below :data:`CONVERGED_FRACTION` of the run's largest |e| or the numerical floor, or decays exponentially: R² ≥ :data:`FIT_R2`
with a negative rate, unless the algebraic fit is better with a decay slower than t^−:data:`SLOW_EXPONENT`);
``slowly converging`` (the algebraic fit is better, a < 0); ``bounded`` (the envelope neither decays nor grows: an
oscillation or an offset).  :func:`long_run_fates` moves every threshold within its band and keeps every class
that results: one class, the run is decided; several, it sits on a threshold.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import NamedTuple, Optional, Sequence

import numpy as np

from ..core import format as _format
from ..core.errors import InputError
from ..core.jsonable import dataclass_to_dict
from ..core.verdict import Brief
from .result import SimulationResult

__all__ = ["FIT_R2", "LONG_RUN_CLASSES", "R2_BAND", "SENSITIVE", "SETTLING_BAND", "SETTLING_RATIO", "SLOPE_BAND",
           "LongRunBehaviour", "long_run_behaviour", "long_run_fates", "mask_classes"]

#: The classes of :func:`long_run_behaviour`, in the order they are tested.
LONG_RUN_CLASSES = ("diverged", "failed", "drifting", "converged", "slowly converging", "bounded")
#: A parameter settles when its change over the last quarter of the run is below this fraction of its change over the
#: quarter before (a power law t^b with 0 < b ≤ 1 gives 0.84–0.9; an exponential with a time constant of a tenth of
#: the run gives 0.08).
SETTLING_RATIO = 0.5
#: Least R² of the envelope's exponential fit for "converged" by rate.
FIT_R2 = 0.9
#: Half-width of the undecided band around :data:`SETTLING_RATIO` (:func:`long_run_fates`).
SETTLING_BAND = 0.1
#: Half-width of the undecided band around :data:`FIT_R2` and around "the exponential fit is the better one".
R2_BAND = 0.02
#: An algebraic decay slower than t^−SLOW_EXPONENT that fits better than an exponential is "slowly converging"; a
#: faster one is "converged" at its exponential rate (over a tail [T/2, T] the two forms differ too little to tell
#: t^−4 from e^{−4t/T}; t^−0.7, the drift-coupled decay of paper_repaired, is what the class is for).
SLOW_EXPONENT = 2.0
#: Half-width of the undecided band around SLOW_EXPONENT.
EXPONENT_BAND = 0.2
#: A parameter whose change over the last quarter of the run is below this fraction of 1 + its largest |value| has
#: settled, whatever its trend (the boost converter's φ creeps by 1e-7 while ẽ decays like the slow adaptation mode,
#: 7e-6 /s: not a drift that matters over the horizon).
DRIFT_FLOOR = 1e-3
#: A run whose envelope ends below this fraction of its largest |e| has converged, whatever the fits (|e| reduced
#: 100 dB; the boost converter ends at |e| ≤ 5e-7, 5e-6 of its start, decaying at the slow mode's 7e-6 /s).
CONVERGED_FRACTION = 1e-5
#: Factor of the undecided bands of DRIFT_FLOOR and CONVERGED_FRACTION (each may be this much smaller or larger).
FACTOR_BAND = 2.0
#: Half-width of the undecided band around a zero slope of the envelope's fits (1/s, and per unit of log t).
SLOPE_BAND = 1e-4
#: Label of a run whose class sits on a threshold (:func:`long_run_fates` gives it several).
SENSITIVE = "sensitive"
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
    size = 1.0 + float(np.max(np.abs(p)))
    scale = 1e-9 * size
    ratio = last / previous if previous > scale else (0.0 if last <= scale else float("inf"))
    tail = t >= start
    moved = np.abs(p[tail] - p[0]) + scale           # the way travelled since the start of the run
    exponent = _fit(np.log(t[tail][1:]), np.log(moved[1:]))[0] if tail.sum() > 2 else None
    return {"ratio": float(ratio), "exponent": exponent,
            "settled": bool(last <= DRIFT_FLOOR * size or ratio < SETTLING_RATIO), "last": float(last),
            "size": size}


class _Thresholds(NamedTuple):
    """The thresholds of the classes (module docstring), each moved within its band by :func:`long_run_fates`."""

    settling: float = SETTLING_RATIO
    fit_r2: float = FIT_R2
    prefer: float = 0.0          # the algebraic fit is the better one when R²_alg > R²_exp + prefer
    slope: float = 0.0           # decay when the slope is below −slope
    exponent: float = SLOW_EXPONENT   # an algebraic decay slower than t^−exponent is slow
    drift_floor: float = DRIFT_FLOOR  # a parameter moving less than this·(1 + max|p|) over the last quarter settled
    fraction: float = CONVERGED_FRACTION  # converged when the envelope ends below this·max|e|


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
    stopped = _stopped(result, tail_fraction, windows)
    if stopped is not None:
        return stopped
    return _classify(_statistics(result, tail_fraction, windows, parameters, floor), _Thresholds())


def long_run_fates(result: SimulationResult, *, band_factor: float = 1.0, **options) -> int:
    """The classes a run may have when every threshold is moved within its band (× ``band_factor``):
    :data:`SETTLING_BAND` around :data:`SETTLING_RATIO`, :data:`R2_BAND` around :data:`FIT_R2` and around the
    comparison of the two fits, :data:`SLOPE_BAND` around a zero slope.  A bit mask over
    :data:`LONG_RUN_CLASSES` (bit i for class i): one bit, the run is decided; several, its class sits on a
    threshold and another machine's integrator may give any of them (:data:`SENSITIVE`).  ``options`` as in
    :func:`long_run_behaviour`."""
    stopped = _stopped(result, options.get("tail_fraction", 0.5), options.get("windows", 16))
    if stopped is not None:
        return 1 << LONG_RUN_CLASSES.index(stopped.label)
    stats = _statistics(result, options.get("tail_fraction", 0.5), options.get("windows", 16),
                        options.get("parameters", PARAMETERS), options.get("floor", 1e-12))
    mask = 0
    factor = FACTOR_BAND ** band_factor
    for signs in itertools.product((-1.0, 0.0, 1.0), repeat=7):
        moved = _Thresholds(SETTLING_RATIO + signs[0] * band_factor * SETTLING_BAND,
                            FIT_R2 + signs[1] * band_factor * R2_BAND, signs[2] * band_factor * R2_BAND,
                            signs[3] * band_factor * SLOPE_BAND, SLOW_EXPONENT + signs[4] * band_factor * EXPONENT_BAND,
                            DRIFT_FLOOR * factor ** signs[5], CONVERGED_FRACTION * factor ** signs[6])
        mask |= 1 << LONG_RUN_CLASSES.index(_classify(stats, moved).label)
    return mask


def mask_classes(mask: int) -> tuple:
    """The classes of a :func:`long_run_fates` mask, in :data:`LONG_RUN_CLASSES` order."""
    return tuple(c for i, c in enumerate(LONG_RUN_CLASSES) if mask >> i & 1)


def _stopped(result, tail_fraction, windows) -> Optional[LongRunBehaviour]:
    """The class of a run that stopped (diverged, failed), or None; the inputs checked."""
    if not isinstance(result, SimulationResult):
        raise InputError(f"must be a SimulationResult, got {type(result).__name__}", "result")
    if not 0 < tail_fraction <= 1:
        raise InputError(f"must be in (0, 1], got {tail_fraction!r}", "tail_fraction")
    if windows < 4:
        raise InputError(f"must be at least 4, got {windows!r}", "windows")
    if result.status != "ok" or result.t_stop < result.t_final:
        return LongRunBehaviour(label="diverged" if result.status == "diverged" else "failed", rate=None,
                                exponent=None, t_final=result.t_final,
                                reason=f"the run stopped at t = {result.t_stop:.4g} s ({result.status}): {result.reason}")
    if np.asarray(result.t).size < 2 * windows:
        raise InputError(f"has {np.asarray(result.t).size} samples; the envelope needs at least {2 * windows}", "result")
    return None


def _statistics(result, tail_fraction, windows, parameters, floor) -> dict:
    """The envelope of the tail, its two fits and the parameters' drift tests (module docstring)."""
    t = np.asarray(result.t, float)
    start = t[-1] - tail_fraction * (t[-1] - t[0])
    error = np.asarray(result["e"] if "e" in result.signals else result.y, float)
    mids, env = _envelope(t, error, start, windows)
    drift = {name: _parameter_drift(t, np.asarray(result[name], float), start)
             for name in parameters if name in result.signals}
    positive = mids > 0
    log_env = np.log(np.maximum(env, floor))
    slope_exp, r2_exp = _fit(mids, log_env)
    slope_alg, r2_alg = _fit(np.log(mids[positive]), log_env[positive]) if positive.sum() > 2 else (None, -np.inf)
    return dict(mids=mids, env=env, drift=drift, slope_exp=slope_exp, r2_exp=r2_exp, slope_alg=slope_alg,
                r2_alg=r2_alg, floor=floor, largest=float(np.max(np.abs(error), initial=0.0)), t_final=result.t_final)


def _classify(s: dict, th: _Thresholds) -> LongRunBehaviour:
    """The class of the statistics ``s`` under the thresholds ``th`` (module docstring)."""
    env, slope_exp, r2_exp, slope_alg, r2_alg = s["env"], s["slope_exp"], s["r2_exp"], s["slope_alg"], s["r2_alg"]
    common = dict(rate=-slope_exp, exponent=slope_alg, fit_r2={"exponential": r2_exp, "algebraic": r2_alg},
                  drift=s["drift"], envelope=(s["mids"], env), t_final=s["t_final"])
    drifting = {name: d for name, d in s["drift"].items()
                if not (d["last"] <= th.drift_floor * d["size"] or d["ratio"] < th.settling)}
    decay = (f"|e| ≤ {env[-1]:.3g} at the end, decay rate {-slope_exp:.3g}/s (R² {r2_exp:.3f}), "
             f"algebraic exponent {slope_alg:.3g} (R² {r2_alg:.3f})")
    if drifting:
        grows = "; ".join(f"{name} keeps moving (last/previous quarter {d['ratio']:.2f}, |Δ| ~ t^{d['exponent']:.2f})"
                          for name, d in drifting.items())
        return LongRunBehaviour(label="drifting", reason=f"drifting: {grows}; {decay}", **common)
    algebraic = slope_alg is not None and r2_alg > r2_exp + th.prefer
    slow = algebraic and slope_alg > -th.exponent
    if env[-1] <= max(s["floor"], th.fraction * s["largest"]) or (slope_exp < -th.slope and r2_exp >= th.fit_r2
                                                                   and not slow):
        return LongRunBehaviour(label="converged", reason=f"converged: {decay}", **common)
    if algebraic and slope_alg < -th.slope:
        return LongRunBehaviour(label="slowly converging", reason=f"slowly converging like t^{slope_alg:.2f}: {decay}",
                                **common)
    return LongRunBehaviour(label="bounded", reason=f"bounded, not decaying: {decay} "
                                                    f"(over {_format.value(s['t_final'])} s)", **common)


# ---------------------------------------------------------------------------------------
# the long-horizon evidence
# ---------------------------------------------------------------------------------------
#: Factor on the classes' bands under which a long run is clearly decided: a certificate must store it with that
#: class (``verify`` refuses it stored as on a threshold).
CLEAR_BAND_FACTOR = 3.0
#: Least and largest horizon of the long runs (s).
LONG_HORIZON_MIN, LONG_HORIZON_MAX = 100.0, 400.0
#: Time constants of the slowest stable transverse mode along the manifold that the horizon spans.
HORIZON_TIME_CONSTANTS = 5.0


def long_horizon(radii: Sequence[float], Td: float) -> float:
    """The horizon of the long runs: :data:`HORIZON_TIME_CONSTANTS` time constants −Td/log ρ_t of the slowest
    point of the manifold that is transversally stable (``radii``: ρ_t along φ,
    :func:`~nmpnn_design.closed_loop.manifold.along_phi`; NaN where no root), within
    [:data:`LONG_HORIZON_MIN`, :data:`LONG_HORIZON_MAX`], a whole number of seconds; the largest when no point is
    stable (the runs have no rate to wait for)."""
    from .manifold import point_verdict

    stable = [float(r) for r in radii if point_verdict(r) is True and r > 0]
    if not stable:
        return LONG_HORIZON_MAX
    slowest = max(-Td / np.log(r) for r in stable)
    return float(np.ceil(min(LONG_HORIZON_MAX, max(LONG_HORIZON_MIN, HORIZON_TIME_CONSTANTS * slowest)) - 1e-6))


@dataclass(frozen=True, kw_only=True, repr=False)
class LongRunEvidence(Brief):
    """Long runs of the closed loop classified by rate, and where those that converge settle.

    Attributes
    ----------
    law : str
    t_final : float
        The horizon (:func:`long_horizon`).
    initial_conditions : ndarray (n, n_x)
    fates : tuple of int
        Per run, the :func:`long_run_fates` mask.
    clear_fates : tuple of int
        The same with the bands widened :data:`CLEAR_BAND_FACTOR` times.
    behaviours : tuple of LongRunBehaviour
        Per run, the class at the nominal thresholds with its rate, exponent and drift numbers.
    reached : tuple
        Per run, the :class:`~nmpnn_design.closed_loop.manifold.ManifoldPoint` where a run decided ``converged``
        settles (Newton from its final state), else None.
    holds : bool or None
        :func:`long_run_verdict` of the fates and the reached points.
    reason : str
    """

    law: str
    t_final: float
    initial_conditions: np.ndarray
    state_names: tuple
    fates: tuple
    clear_fates: tuple
    behaviours: tuple
    reached: tuple
    holds: Optional[bool]
    reason: str

    _key_numbers = ("holds", "t_final")

    def to_dict(self) -> dict:
        return {"law": self.law, "t_final": self.t_final, "initial_conditions": self.initial_conditions.tolist(),
                "state_names": list(self.state_names), "fates": list(self.fates), "clear_fates": list(self.clear_fates),
                "labels": [_label(m) for m in self.fates], "behaviours": [b.to_dict() for b in self.behaviours],
                "reached": [None if p is None else p.to_dict() for p in self.reached], "holds": self.holds,
                "reason": self.reason}


def _label(mask: int) -> str:
    classes = mask_classes(mask)
    return classes[0] if len(classes) == 1 else SENSITIVE


#: The classes under which a run settles (Theorem 3's boundedness is not refuted by it).
SETTLING = ("converged", "slowly converging", "bounded")


def long_run_verdict(fates: Sequence[int], reached_radii: Sequence[Optional[float]]) -> tuple:
    """(holds, index of the witness run or None): False when a run is decided diverged or a run decided converged
    settles at a point that is transversally unstable (:func:`~nmpnn_design.closed_loop.manifold.point_verdict`);
    True when every run's classes are among :data:`SETTLING` (decided, or on a threshold between two of them) and
    every run decided converged settles at a stable point; else None (a run may drift, failed, or sits on a
    threshold with a class outside :data:`SETTLING`)."""
    from .manifold import point_verdict

    classes = [mask_classes(m) for m in fates]
    verdicts = [point_verdict(r) if c == ("converged",) else True for c, r in zip(classes, reached_radii)]
    for i, (c, verdict) in enumerate(zip(classes, verdicts)):
        if c == ("diverged",) or verdict is False:
            return False, i
    return (True if all(set(c) <= set(SETTLING) for c in classes) and all(verdicts) else None), None


def long_run_evidence(simulator, stability_simulator, initial_conditions, *, law: str = "L+ad-R", t_final: float,
                      state_layout: Optional[dict] = None, progress=None) -> LongRunEvidence:
    """Run ``law`` from each of ``initial_conditions`` over ``t_final`` (one batch of ``simulator``), classify each
    run (:func:`long_run_fates`, :func:`long_run_behaviour`) and find where each run decided ``converged`` settles
    (:func:`~nmpnn_design.closed_loop.manifold.reached`, with ``stability_simulator``'s equations)."""
    from ..core.progress import Reporter
    from .manifold import reached

    report = Reporter(progress, unit="run")
    ics = np.atleast_2d(np.asarray(initial_conditions, dtype=float))
    report(f"long runs: {len(ics)} × {t_final:g} s ({law})", 0, len(ics))
    results = simulator.run_many(ics, law, t_final)
    fates = tuple(long_run_fates(r) for r in results)
    clear_fates = tuple(long_run_fates(r, band_factor=CLEAR_BAND_FACTOR) for r in results)
    behaviours = tuple(long_run_behaviour(r) for r in results)
    points = []
    for i, (mask, run) in enumerate(zip(fates, results)):
        converged = _label(mask) == "converged" and run.final_state is not None
        points.append(reached(stability_simulator, law, run.final_state[None, :], state_layout=state_layout,
                              runs=[i])[0] if converged else None)
    report(f"long runs: {len(ics)} done ({law})", len(ics), len(ics))
    holds, first = long_run_verdict(fates, [None if p is None else p.transverse_spectral_radius for p in points])
    names = simulator.closed_loop.state_names
    return LongRunEvidence(law=law, t_final=float(t_final), initial_conditions=ics, state_names=tuple(names),
                           fates=fates, clear_fates=clear_fates, behaviours=behaviours, reached=tuple(points), holds=holds,
                           reason=long_run_reason(fates, [None if p is None else p.transverse_spectral_radius
                                                          for p in points], t_final, first))


def long_run_reason(fates, reached_radii, t_final: float, witness: Optional[int]) -> str:
    """The reason of long runs with these fates and reached radii (one text for the design and for ``verify``)."""
    labels = [_label(m) for m in fates]
    tally = ", ".join(f"{labels.count(c)} {c}" for c in LONG_RUN_CLASSES + (SENSITIVE,) if labels.count(c))
    text = f"long runs: {tally} of {len(labels)} over {t_final:g} s"
    settled = [r for label, r in zip(labels, reached_radii) if label == "converged" and r is not None]
    if settled:
        text += (f"; the converged runs settle where ρ_t = {_format.value(min(settled), 6)}–"
                 f"{_format.value(max(settled), 6)} (transverse spectral radius of the point reached)")
    if witness is not None:
        text += f"; run {witness + 1} " + ("diverged" if labels[witness] == "diverged" else
                                           "settles at a transversally unstable point")
    return text
