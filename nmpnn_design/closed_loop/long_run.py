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

Classes (:data:`LONG_RUN_CLASSES`), the first that applies: ``diverged`` (the **plant** state left the operating box
scaled :data:`DIVERGENCE_FACTOR` times about its centre, or became non-finite, or — without a box — reached the
simulator's bound; issue 29 item 2); ``failed`` (the integration stopped otherwise: a solver error, a timeout, or the
simulator's numeric guard on |u|, the controller state or the delay line with the plant still inside that multiple);
``drifting`` (a
parameter does not settle over the horizon — "not settled within the horizon" also covers a settling slower than
the run; a parameter moving less than :data:`DRIFT_FLOOR` of its size has settled); ``converged`` (the envelope
ends below :data:`CONVERGED_FRACTION` of the run's largest |e| or the numerical floor, or decays exponentially: R² ≥ :data:`FIT_R2`
with a negative rate, unless the algebraic fit is better with a decay slower than t^−:data:`SLOW_EXPONENT`);
``slowly converging`` (the algebraic fit is better, a < 0); ``bounded`` (the envelope neither decays nor grows: an
oscillation or an offset).  :func:`long_run_fates` moves every threshold within its band and keeps every class
that results: one class, the run is decided; several, it sits on a threshold.

Large inputs and controller states are **events**, not classes (:data:`EVENTS`): ``input spike`` (|u| beyond
:data:`INPUT_SPIKE` at some sample) and ``controller bound`` (the run stopped at the numeric guard on |u|, the
controller state or the delay line, the plant inside the multiple of its box); each is reported with its peak
(``LongRunBehaviour.peak_u``, ``excursion``: the plant's largest distance from the box's centre in half-widths) and
never counts as a plant divergence.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import NamedTuple, Optional, Sequence

import numpy as np

from ..core import format as _format
from ..core.errors import InputError
from ..core.jsonable import dataclass_to_dict
from ..core.sets import Box
from ..core.verdict import Brief
from .result import SimulationResult

__all__ = ["DIVERGENCE_FACTOR", "EVENTS", "EVIDENCE_GUARD", "EVIDENCE_INTERIOR", "FIT_R2", "INPUT_SPIKE",
           "LONG_RUN_CLASSES", "R2_BAND", "SENSITIVE", "SETTLING_BAND", "SETTLING_RATIO", "SLOPE_BAND",
           "LongRunBehaviour", "events_mask", "evidence_points", "excursion", "long_run_behaviour", "long_run_fates",
           "mask_classes", "mask_events", "plant_diverged"]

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
#: "Diverged": the plant state left the operating box scaled this many times about its centre (issue 29 item 2).  An
#: excursion to 9–14 times a box is common in runs that converge (tuned two_internal_states' η box is ±0.066: its
#: runs swing to ±0.9); 100 times the box is beyond any model's validity and beyond every recovering excursion of
#: the plant library (cart_pendulum_linear's z2 at 72 times its box while its input spikes).  Undecided within a
#: factor :data:`FACTOR_BAND` of it (:func:`long_run_fates`).
DIVERGENCE_FACTOR = 100.0
#: The simulator's numeric guard for the runs of the claims (``SimulationOptions.bound``, on the plant state, the
#: controller state, the delay line and u): two orders above the former 1e4, so that input spikes of 1e4–1e6 are
#: integrated through; beyond it the loop is stiff beyond what any integrator resolves in its step budget (|u|
#: 1e6–1e8 in 0.1 s on two_internal_states' corners: CVODES "too much work").  At least 10 × the divergence
#: multiple of the box (:func:`evidence_guard`).
EVIDENCE_GUARD = 1e6
#: |u| beyond this at a sample is an ``input spike`` event (the simulator's default bound, where such runs stopped
#: "diverged" before issue 29).
INPUT_SPIKE = 1e4
#: The events of a run, reported apart from its class (module docstring).
EVENTS = ("input spike", "controller bound")
#: Seeded uniform points of the operating box among the evidence points (:func:`evidence_points`).
EVIDENCE_INTERIOR = 4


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
    excursion : float or None
        The plant's largest distance from the operating box's centre over the run, in half-widths
        (:func:`excursion`; None without a box); ``diverged`` above :data:`DIVERGENCE_FACTOR`.
    peak_u : float
        max |u| over the samples of the run.
    events : tuple of str
        Of :data:`EVENTS`: ``input spike``, ``controller bound`` (module docstring).
    t_diverged : float or None
        When the plant left the box's multiple (the first such sample), or reached the simulator's bound; None when
        it did not.
    """

    label: str
    reason: str
    rate: Optional[float]
    exponent: Optional[float]
    fit_r2: dict = field(default_factory=dict)
    drift: dict = field(default_factory=dict)
    envelope: tuple = ((), ())
    t_final: float = 0.0
    excursion: Optional[float] = None
    peak_u: float = 0.0
    events: tuple = ()
    t_diverged: Optional[float] = None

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


def excursion(result: SimulationResult, region: Box) -> float:
    """The plant's largest distance from the centre of ``region`` (a :class:`~nmpnn_design.core.sets.Box` over the
    plant's states, e.g. the certified region) over the samples of ``result``, in half-widths of the box: max over
    t_k and i of |x_i(t_k) − c_i| / h_i (inf when a state is non-finite; an axis of zero width is measured in the
    largest half-width, or 1)."""
    return float(np.max(_excursions(result, region), initial=0.0))


def _excursions(result: SimulationResult, region: Box) -> np.ndarray:
    """Per sample of ``result``, the plant's distance from the centre of ``region`` in half-widths (:func:`excursion`)."""
    x = np.asarray(result.x, float)
    if x.size == 0:
        return np.zeros(0)
    box = region.select(result.state_names)
    half = 0.5 * (box.upper - box.lower)
    widest = float(np.max(half, initial=0.0))
    half = np.where(half > 0, half, widest if widest > 0 else 1.0)
    return np.max(np.where(np.isfinite(x), np.abs(x - 0.5 * (box.lower + box.upper)) / half, np.inf), axis=1)


class _Stop(NamedTuple):
    """How a run ended as to the plant (module docstring): whether the simulator stopped on the plant state, the
    excursion, the peak |u|, the events and the first time beyond the box's multiple."""

    plant_stop: bool
    stopped: bool
    excursion: Optional[float]
    peak_u: float
    events: tuple
    t_diverged: Optional[float]

    def diverged(self, factor: float) -> bool:
        """Whether the plant diverged with the box's multiple ``factor``."""
        return self.plant_stop or (self.excursion is not None and self.excursion > factor)

    def fields(self) -> dict:
        return dict(excursion=self.excursion, peak_u=self.peak_u, events=self.events, t_diverged=self.t_diverged)

    def text(self) -> str:
        parts = []
        if self.excursion is not None:
            parts.append(f"the plant reached {_format.value(self.excursion, 3)} half-widths of its box")
        if "input spike" in self.events:
            parts.append(f"input spike: |u| up to {_format.value(self.peak_u, 3)}")
        if "controller bound" in self.events:
            parts.append("controller bound: the run stopped at the numeric guard on u, the controller state or the "
                         "delay line")
        return "; ".join(parts)


def _plant_end(result, region) -> _Stop:
    """The :class:`_Stop` of a run (``region`` None: no box, only the simulator's bound on the plant)."""
    x = np.asarray(result.x, float)
    last = x[-1] if x.size else np.zeros(0)
    bound = float(result.options.get("bound", np.inf)) if result.options else np.inf
    plant_stop = result.status == "diverged" and bool(last.size) and not (np.all(np.isfinite(last))
                                                                           and np.max(np.abs(last)) <= bound)
    u = np.abs(np.asarray(result.u, float))
    peak_u = float(np.max(u[np.isfinite(u)], initial=0.0)) if u.size else 0.0
    if u.size and not np.all(np.isfinite(u)):
        peak_u = float("inf")
    stopped = result.status != "ok" or result.t_stop < result.t_final
    events = tuple(e for e, on in (("input spike", peak_u > INPUT_SPIKE),
                                   ("controller bound", result.status == "diverged" and not plant_stop)) if on)
    size, t_diverged = None, None
    if region is not None and x.size:
        ratio = _excursions(result, region)
        size = float(np.max(ratio))
        beyond = np.flatnonzero(ratio > DIVERGENCE_FACTOR)
        if beyond.size:
            t_diverged = float(result.t[beyond[0]])
    if plant_stop and t_diverged is None:
        t_diverged = float(result.t_stop)
    return _Stop(plant_stop, stopped, size, peak_u, events, t_diverged)


def plant_diverged(result: SimulationResult, region: Optional[Box] = None) -> bool:
    """Whether the plant of ``result`` diverged: it left ``region`` scaled :data:`DIVERGENCE_FACTOR` times, became
    non-finite, or the simulator stopped it on the plant state (module docstring); not when the run stopped on |u|,
    the controller state or the delay line."""
    return _plant_end(result, region).diverged(DIVERGENCE_FACTOR)


def long_run_behaviour(result: SimulationResult, *, region: Optional[Box] = None, tail_fraction: float = 0.5, windows: int = 16,
                       parameters: Sequence[str] = PARAMETERS, floor: float = 1e-12) -> LongRunBehaviour:
    """Classify the tail of a run by rate (module docstring).

    Parameters
    ----------
    result : SimulationResult
        A run long enough for its tail to show the rate (its ``e`` signal is the tracking error; without one the
        output y is used).
    region : Box, optional
        The operating box over the plant's states: ``diverged`` when the plant leaves it scaled
        :data:`DIVERGENCE_FACTOR` times about its centre.  Without it, only a run the simulator stopped on the plant
        state (its bound, or non-finite) diverged.
    tail_fraction : float
        The part of the run read (default the last half).
    windows : int
        Windows of the envelope (≥ 4).
    parameters : sequence of str
        Signals of the adaptive parameters tested for drift (those the run has).
    floor : float
        An envelope below it is numerically zero (converged, whatever the fit).
    """
    _check(result, tail_fraction, windows)
    end = _plant_end(result, region)
    if end.diverged(DIVERGENCE_FACTOR) or end.stopped:
        return _stopped(result, end, "diverged" if end.diverged(DIVERGENCE_FACTOR) else "failed")
    return _classify(_statistics(result, tail_fraction, windows, parameters, floor, end), _Thresholds())


def long_run_fates(result: SimulationResult, *, region: Optional[Box] = None, band_factor: float = 1.0, **options) -> int:
    """The classes a run may have when every threshold is moved within its band (× ``band_factor``):
    :data:`SETTLING_BAND` around :data:`SETTLING_RATIO`, :data:`R2_BAND` around :data:`FIT_R2` and around the
    comparison of the two fits, :data:`SLOPE_BAND` around a zero slope, a factor :data:`FACTOR_BAND` around
    :data:`DIVERGENCE_FACTOR` (with a ``region``).  A bit mask over :data:`LONG_RUN_CLASSES` (bit i for class i): one
    bit, the run is decided; several, its class sits on a threshold and another machine's integrator may give any of
    them (:data:`SENSITIVE`).  ``region`` and ``options`` as in :func:`long_run_behaviour`."""
    _check(result, options.get("tail_fraction", 0.5), options.get("windows", 16))
    factor = FACTOR_BAND ** band_factor
    end = _plant_end(result, region)
    mask = 1 << LONG_RUN_CLASSES.index("diverged") if end.diverged(DIVERGENCE_FACTOR / factor) else 0
    if end.diverged(DIVERGENCE_FACTOR * factor):
        return mask
    if end.stopped:
        return mask | 1 << LONG_RUN_CLASSES.index("failed")
    stats = _statistics(result, options.get("tail_fraction", 0.5), options.get("windows", 16),
                        options.get("parameters", PARAMETERS), options.get("floor", 1e-12), end)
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


def events_mask(events: Sequence[str]) -> int:
    """The bit mask of a run's :data:`EVENTS` (bit i for event i), as a certificate stores it."""
    return sum(1 << EVENTS.index(e) for e in events)


def mask_events(mask: int) -> tuple:
    """The events of an :func:`events_mask`, in :data:`EVENTS` order."""
    return tuple(e for i, e in enumerate(EVENTS) if int(mask) >> i & 1)


def _check(result, tail_fraction, windows) -> None:
    """The inputs of a classification checked (a run that stopped may be short)."""
    if not isinstance(result, SimulationResult):
        raise InputError(f"must be a SimulationResult, got {type(result).__name__}", "result")
    if not 0 < tail_fraction <= 1:
        raise InputError(f"must be in (0, 1], got {tail_fraction!r}", "tail_fraction")
    if windows < 4:
        raise InputError(f"must be at least 4, got {windows!r}", "windows")
    if result.status == "ok" and result.t_stop >= result.t_final and np.asarray(result.t).size < 2 * windows:
        raise InputError(f"has {np.asarray(result.t).size} samples; the envelope needs at least {2 * windows}", "result")


def _stopped(result, end: _Stop, label: str) -> LongRunBehaviour:
    """The behaviour of a run whose plant diverged or whose integration stopped."""
    if label == "diverged":
        why = (f"the plant diverged at t = {end.t_diverged:.4g} s (" + (
            f"beyond {DIVERGENCE_FACTOR:g} times its box" if not end.plant_stop else f"{result.reason}") + ")")
    else:
        why = f"the run stopped at t = {result.t_stop:.4g} s ({result.status}): {result.reason}"
    extra = end.text()
    return LongRunBehaviour(label=label, rate=None, exponent=None, t_final=result.t_final,
                            reason=why + (f"; {extra}" if extra else ""), **end.fields())


def _statistics(result, tail_fraction, windows, parameters, floor, end: _Stop) -> dict:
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
                r2_alg=r2_alg, floor=floor, largest=float(np.max(np.abs(error), initial=0.0)), t_final=result.t_final,
                end=end)


def _classify(s: dict, th: _Thresholds) -> LongRunBehaviour:
    """The class of the statistics ``s`` under the thresholds ``th`` (module docstring)."""
    env, slope_exp, r2_exp, slope_alg, r2_alg = s["env"], s["slope_exp"], s["r2_exp"], s["slope_alg"], s["r2_alg"]
    common = dict(rate=-slope_exp, exponent=slope_alg, fit_r2={"exponential": r2_exp, "algebraic": r2_alg},
                  drift=s["drift"], envelope=(s["mids"], env), t_final=s["t_final"], **s["end"].fields())
    drifting = {name: d for name, d in s["drift"].items()
                if not (d["last"] <= th.drift_floor * d["size"] or d["ratio"] < th.settling)}
    decay = (f"|e| ≤ {env[-1]:.3g} at the end, decay rate {-slope_exp:.3g}/s (R² {r2_exp:.3f}), "
             f"algebraic exponent {slope_alg:.3g} (R² {r2_alg:.3f})")
    if s["end"].text():
        decay += f"; {s['end'].text()}"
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


#: The kinds of evidence points, in the order :func:`evidence_points` lists them.
POINT_KINDS = ("origin", "x0", "corner", "face centre", "interior")


def evidence_points(box, *, x0=None, interior: int = EVIDENCE_INTERIOR, seed: int = 0) -> tuple:
    """``(points, kinds)``: the initial states of the evidence runs in the certified region ``box`` (axes = the plant's
    states, in order; issue 29 item 1): the origin, ``x0`` when it lies in the box and is not the origin, every one of
    the 2ⁿ corners, the 2n face centres (each axis at its bound, the others at the box's centre), and ``interior``
    seeded uniform points — 1 + [1] + 2ⁿ + 2n + interior runs for n plant states; ``kinds`` names each
    (:data:`POINT_KINDS`).  The corners come in binary order (the first axis slowest, lower bound first)."""
    lower, upper = np.asarray(box.lower, float), np.asarray(box.upper, float)
    n = lower.size
    rows, kinds = [np.zeros(n)], ["origin"]
    if x0 is not None:
        x0 = np.asarray(x0, float)
        if bool(box.contains(x0[None, :])[0]) and np.any(x0 != 0):
            rows.append(x0)
            kinds.append("x0")
    rows.extend(np.array(corner, float) for corner in itertools.product(*zip(lower, upper)))
    kinds.extend(["corner"] * 2 ** n)
    centre = 0.5 * (lower + upper)
    for i in range(n):
        for bound in (lower[i], upper[i]):
            face = centre.copy()
            face[i] = bound
            rows.append(face)
            kinds.append("face centre")
    if interior:
        rows.extend(box.sample(interior, seed))
        kinds.extend(["interior"] * interior)
    return np.array(rows, dtype=float), tuple(kinds)


def evidence_guard(box) -> float:
    """The simulator's bound for the evidence runs over ``box``: :data:`EVIDENCE_GUARD`, or 10 × the divergence
    multiple of the box when that is larger (the plant must be able to leave the multiple before the guard)."""
    reach = float(np.max(np.abs(np.concatenate([np.asarray(box.lower, float), np.asarray(box.upper, float)]))))
    return float(max(EVIDENCE_GUARD, 10.0 * DIVERGENCE_FACTOR * reach))


def points_text(kinds: Sequence[str]) -> str:
    """``"the origin, x0, 16 corners, 8 face centres, 4 interior points"``: the evidence points by kind."""
    words = {"origin": ("the origin", "origins"), "x0": ("x0", "x0"), "corner": ("corner", "corners"),
             "face centre": ("face centre", "face centres"), "interior": ("interior point", "interior points")}
    parts = []
    for kind in POINT_KINDS:
        count = list(kinds).count(kind)
        if count:
            one, many = words[kind]
            parts.append(one if kind in ("origin", "x0") else f"{count} {one if count == 1 else many}")
    return ", ".join(parts)


@dataclass(frozen=True, kw_only=True, repr=False)
class LongRunEvidence(Brief):
    """Runs of the closed loop classified by rate, and where those analysed that converge settle.

    Attributes
    ----------
    law : str
    t_final : float
        The horizon (:func:`long_horizon`).
    initial_conditions : ndarray (n, n_x)
    kinds : tuple of str
        Per run, the kind of its initial state (:data:`POINT_KINDS`; empty when the points were given).
    fates : tuple of int
        Per run, the :func:`long_run_fates` mask.
    clear_fates : tuple of int
        The same with the bands widened :data:`CLEAR_BAND_FACTOR` times.
    behaviours : tuple of LongRunBehaviour
        Per run, the class at the nominal thresholds with its rate, exponent, drift numbers and events.
    reached : tuple
        Per run, the :class:`~nmpnn_design.closed_loop.manifold.ManifoldPoint` where a run analysed and decided
        ``converged`` settles (Newton from its final state), else None.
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
    kinds: tuple = ()
    Td: float = 0.0

    _key_numbers = ("holds", "t_final")

    def to_dict(self) -> dict:
        return {"law": self.law, "t_final": self.t_final, "initial_conditions": self.initial_conditions.tolist(),
                "state_names": list(self.state_names), "kinds": list(self.kinds), "fates": list(self.fates),
                "clear_fates": list(self.clear_fates),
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
    every run decided converged settles at a stable point (or was not analysed); else None (a run may drift, failed,
    or sits on a threshold with a class outside :data:`SETTLING`).  The first diverged run is the witness before any
    unstable settling point."""
    from .manifold import point_verdict

    classes = [mask_classes(m) for m in fates]
    verdicts = [point_verdict(r) if c == ("converged",) and r is not None else True
                for c, r in zip(classes, reached_radii)]
    if ("diverged",) in classes:
        return False, classes.index(("diverged",))
    if False in verdicts:
        return False, verdicts.index(False)
    return (True if all(set(c) <= set(SETTLING) for c in classes) and all(verdicts) else None), None


def long_run_evidence(simulator, stability_simulator, initial_conditions, *, law: str = "L+ad-R", t_final: float,
                      kinds: Sequence[str] = (), region: Optional[Box] = None, analysed: Optional[Sequence[int]] = None,
                      state_layout: Optional[dict] = None, progress=None) -> LongRunEvidence:
    """Run ``law`` from each of ``initial_conditions`` over ``t_final`` (one batch of ``simulator``), classify each
    run (:func:`long_run_fates`, :func:`long_run_behaviour`, ``region``: the box whose multiple is "diverged") and
    find where each run of ``analysed`` (indices; default all) decided ``converged`` settles
    (:func:`~nmpnn_design.closed_loop.manifold.reached`, with ``stability_simulator``'s equations)."""
    from ..core.progress import Reporter
    from .manifold import reached

    report = Reporter(progress, unit="run")
    ics = np.atleast_2d(np.asarray(initial_conditions, dtype=float))
    stage = f"runs: {len(ics)} × {t_final:g} s ({law})"
    report(stage, 0, len(ics))
    results = simulator.run_many(ics, law, t_final, progress=lambda _, done, total: report(stage, done, total))
    fates = tuple(long_run_fates(r, region=region) for r in results)
    clear_fates = tuple(long_run_fates(r, region=region, band_factor=CLEAR_BAND_FACTOR) for r in results)
    behaviours = tuple(long_run_behaviour(r, region=region) for r in results)
    chosen = set(range(len(ics)) if analysed is None else analysed)
    points = []
    for i, (mask, run) in enumerate(zip(fates, results)):
        converged = i in chosen and _label(mask) == "converged" and run.final_state is not None
        points.append(reached(stability_simulator, law, run.final_state[None, :], state_layout=state_layout,
                              runs=[i])[0] if converged else None)
    report(f"runs: {len(ics)} done ({law})", len(ics), len(ics))
    radii = [None if p is None else p.transverse_spectral_radius for p in points]
    holds, first = long_run_verdict(fates, radii)
    names = simulator.closed_loop.state_names
    return LongRunEvidence(law=law, t_final=float(t_final), initial_conditions=ics, state_names=tuple(names),
                           kinds=tuple(kinds), fates=fates, clear_fates=clear_fates, behaviours=behaviours,
                           reached=tuple(points), holds=holds, Td=float(simulator.closed_loop.Td),
                           reason=long_run_reason(fates, radii, t_final, first, kinds=kinds,
                                                  peak_u=[b.peak_u for b in behaviours],
                                                  events=[b.events for b in behaviours],
                                                  t_diverged=None if first is None else behaviours[first].t_diverged))


def long_run_reason(fates, reached_radii, t_final: float, witness: Optional[int], *, kinds: Sequence[str] = (),
                    peak_u: Sequence[float] = (), events: Sequence[Sequence[str]] = (),
                    t_diverged: Optional[float] = None) -> str:
    """The reason of runs with these fates, reached radii, points and events (one text for the design and for
    ``verify``, which rebuilds it from the stored numbers)."""
    labels = [_label(m) for m in fates]
    tally = ", ".join(f"{labels.count(c)} {c}" for c in LONG_RUN_CLASSES + (SENSITIVE,) if labels.count(c))
    where = f" from {points_text(kinds)}" if kinds else ""
    text = f"{len(labels)} runs{where} over {t_final:g} s: {tally}"
    for event in EVENTS:
        runs = [i for i, e in enumerate(events) if event in e]
        if runs:
            text += f"; {event}s in {len(runs)} run{'s' if len(runs) > 1 else ''}"
            if event == "input spike" and peak_u:
                text += f" (|u| up to {_format.value(max(peak_u[i] for i in runs), 3)})"
            text += " — events, not divergence"
    settled = [r for label, r in zip(labels, reached_radii) if label == "converged" and r is not None]
    if settled:
        text += (f"; the converged runs analysed settle where ρ_t = {_format.value(min(settled), 6)}–"
                 f"{_format.value(max(settled), 6)} (transverse spectral radius of the point reached)")
    if witness is not None:
        kind = f" ({kinds[witness]})" if kinds else ""
        text += f"; run {witness + 1}{kind} " + (
            f"diverged (the plant left {DIVERGENCE_FACTOR:g} times its box"
            + ("" if t_diverged is None else f" at t = {t_diverged:.4g} s") + ")"
            if labels[witness] == "diverged" else "settles at a transversally unstable point")
    return text
