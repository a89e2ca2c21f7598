"""Basins of attraction: closed-loop runs over many initial conditions, for each law.

Every initial plant state [z; η] of a grid (:func:`grid_initial_conditions`) or of a
random sample (:func:`random_initial_conditions`) is simulated with each control law
(``"L"``, ``"L+ad"``, ``"L+ad-R"``, Fig. 2) by :class:`~nmpnn_design.closed_loop.simulate.Simulator`
and classified by :func:`classify`.

Outcome of one run (:class:`BasinCriteria`)
-------------------------------------------
``converged``
    The run completed (status ``"ok"``) and max_i |x_i(t) − x*_i| ≤ ``converged_tol`` over
    the last ``tail_fraction`` of the horizon (plant state x = [z; η]; the target x* is the
    origin unless given, e.g. the closed loop's equilibrium, which is not 0 when D_L has a leak).
``bounded``
    Completed, not converged, and max |x_i| ≤ ``escape_tol`` over that tail
    (oscillating, or settled away from the origin).
``diverged``
    The plant state left the simulator's divergence bound or became non-finite (status ``"diverged"`` on the
    plant), or the run completed with a tail beyond ``escape_tol``.
``failed``
    The integration failed (``"solver_error"``: too much work, non-finite RHS, loss
    of contraction), ran out of wall-clock budget (``"timeout"``), or stopped at the simulator's bound on |u|, the
    controller state or the delay line with the plant inside it (an input spike is not a plant divergence, issue 29).
    Kept apart: a failure is not evidence of divergence.

With ``sweep(..., rates=True)`` every run is also classified by rate with the classes of the long runs
(:mod:`~nmpnn_design.closed_loop.long_run`), "diverged" then meaning that the plant left ``region`` (the operating box)
scaled :data:`~nmpnn_design.closed_loop.long_run.DIVERGENCE_FACTOR` times.

Parallelism
-----------
With the compiled stepper (the default in ``delayed`` mode, :mod:`nmpnn_design.closed_loop.stepper`) a
batch of initial conditions is one call per chunk of sample intervals of the chunk Function
mapped over the batch in threads (:meth:`~nmpnn_design.closed_loop.simulate.Simulator.run_many`).
Without an executor the whole sweep of a law is one batch in this process, on all CPUs.
With a :class:`concurrent.futures.Executor` (any object with ``submit``: a process pool, a
Dask ``distributed`` client's ``get_executor()``) the initial conditions are split into
batches, one task each; the payload is the picklable
:class:`~nmpnn_design.closed_loop.loop.ClosedLoop`, the options and the compiled library's bytes, so a
worker — on this machine or another — loads the library instead of compiling, builds its
Simulator once and caches it.  With CVODES / IDAS (``integrator="cvodes"``, the implicit
mode, no C compiler) each task runs its batch one run after another, in a process pool on
all cores by default.  The results do not depend on the executor or the batching (the
same compiled code and the same arithmetic for every run).

Progress
--------
``sweep(..., progress=True)`` shows a :mod:`tqdm` bar (``tqdm.auto``: a widget in a notebook
with ipywidgets, text on stderr otherwise) counted in runs.  In this process it advances after
every chunk of sample intervals of the compiled stepper by the work done (a run still going
counts k/n of its n intervals), so its rate and ETA come from completed work, not from a first
batch or the compilation; with an executor it advances as batches complete.  Each batch is a
stride of the initial conditions and the laws are interleaved, so that every stretch of the sweep
mixes cheap and costly runs alike and the rate so far predicts the rest.
``progress=False`` is silent; a callable is told ``progress("basins", runs done, total runs)`` instead (the
toolbox's one protocol, :mod:`nmpnn_design.core.progress`).
"""

from __future__ import annotations

import multiprocessing.util
import threading
import time
import uuid
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Mapping, Optional, Sequence

import numpy as np

from ..core.errors import InputError
from ..core.jsonable import dataclass_to_dict, to_jsonable
from ..core.progress import Progress, Reporter
from ..core.sets import Box
from ..core.validate import positive_integer
from ..core.verdict import Brief
from ..model.spec import LAWS
from .loop import ClosedLoop
from .options import SimulationOptions
from .result import SimulationResult
from .simulate import Simulator, _cpus

if TYPE_CHECKING:
    from ..core.types import ArrayLike

__all__ = ["OUTCOMES", "BasinCriteria", "tail_max", "classify", "grid_initial_conditions", "operating_ranges",
           "random_initial_conditions", "BasinResult", "sweep"]

OUTCOMES = ("converged", "bounded", "diverged", "failed")


@dataclass(frozen=True)
class BasinCriteria:
    """Thresholds of :func:`classify` (module docstring)."""

    converged_tol: float = 0.05
    escape_tol: float = 100.0
    tail_fraction: float = 0.1

    def __post_init__(self):
        if not (0 < self.converged_tol < self.escape_tol):
            raise InputError("need 0 < converged_tol < escape_tol", "criteria")
        if not (0 < self.tail_fraction <= 1):
            raise InputError("must be in (0, 1]", "tail_fraction")

    def to_dict(self) -> dict:
        return dataclass_to_dict(self)


def tail_max(result: SimulationResult, tail_fraction: float, target=None) -> float:
    """max_i |x_i − target_i| over the last ``tail_fraction`` of the requested horizon (NaN if the
    run stopped before that window); ``target`` defaults to the origin."""
    start = (1.0 - tail_fraction) * result.t_final
    window = result.t >= start - 1e-12
    if not window.any() or result.t_stop < result.t_final:
        return float("nan")
    offset = 0.0 if target is None else np.asarray(target, float)
    return float(np.max(np.abs(result.x[window] - offset)))


def classify(result: SimulationResult, criteria: BasinCriteria = BasinCriteria(), target=None) -> str:
    """``"converged"``, ``"bounded"``, ``"diverged"`` or ``"failed"`` (module docstring); converged
    means to ``target`` (a plant state, e.g. the closed loop's equilibrium; default the origin)."""
    from .long_run import plant_diverged

    if result.status == "diverged":
        return "diverged" if plant_diverged(result) else "failed"
    if result.status != "ok":
        return "failed"
    tail = tail_max(result, criteria.tail_fraction, target)
    if tail <= criteria.converged_tol:
        return "converged"
    if tail <= criteria.escape_tol:
        return "bounded"
    return "diverged"


# ---------------------------------------------------------------------------------------
# initial conditions
# ---------------------------------------------------------------------------------------
def operating_ranges(spec) -> dict:
    """``{"z1": (lo, hi), η1: (lo, hi)}``: the axes of a basin sweep, z1 and the first internal state over the spec's
    operating box (:meth:`Design.basins <nmpnn_design.design.Design.basins>`, and ``tune``'s original box)."""
    eta1 = spec.sets.eta.names[0]
    return {"z1": tuple(spec.sets.z.range_of("z1")), eta1: tuple(spec.sets.eta.range_of(eta1))}


def grid_initial_conditions(state_names: Sequence[str], ranges: Mapping, points: int = 20,
                            base: Optional[Mapping] = None) -> np.ndarray:
    """Tensor grid over the named ranges, the other states at ``base``; rows are full plant states.  The first axis
    varies slowest.

    Parameters
    ----------
    state_names : sequence of str
        The plant's states, in the order of the rows' columns.
    ranges : mapping
        ``{"z1": (-1, 1), "eta": (-0.5, 0.5)}``: the states swept and their ranges.
    points : int
        Points per swept axis (``points**len(ranges)`` rows).
    base : mapping, optional
        Values of the states not swept (default 0).
    """
    box = _ranges_box(state_names, ranges)
    points = positive_integer(points, "points")
    axes = [np.linspace(lo, hi, points) for lo, hi in zip(box.lower, box.upper)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return _fill(state_names, box.names, np.column_stack([m.ravel() for m in mesh]), base)


def random_initial_conditions(state_names: Sequence[str], ranges: Mapping, n: int, *, seed: int = 0,
                              base: Optional[Mapping] = None) -> np.ndarray:
    """``n`` uniform random points in the named ``ranges`` (seeded); rows are full states."""
    box = _ranges_box(state_names, ranges)
    n = positive_integer(n, "n")
    return _fill(state_names, box.names, box.sample(n, seed), base)


def _ranges_box(state_names, ranges) -> Box:
    if isinstance(ranges, Box):
        box = ranges
    elif isinstance(ranges, Mapping) and ranges:
        box = Box.from_ranges(ranges)
    else:
        raise InputError("must be a non-empty {state: (lower, upper)} mapping or a Box", "ranges")
    unknown = [n for n in box.names if n not in state_names]
    if unknown:
        raise InputError(f"unknown states {unknown}; states are {tuple(state_names)}", "ranges")
    return box


def _fill(state_names, axis_names, values, base) -> np.ndarray:
    base = dict(base or {})
    unknown = set(base) - set(state_names)
    if unknown:
        raise InputError(f"unknown states {sorted(unknown)}", "base")
    out = np.tile([float(base.get(n, 0.0)) for n in state_names], (values.shape[0], 1))
    for j, name in enumerate(axis_names):
        out[:, list(state_names).index(name)] = values[:, j]
    return out


# ---------------------------------------------------------------------------------------
# result
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, kw_only=True, repr=False)
class BasinResult(Brief):
    """Outcome of every (initial condition, law) pair.

    Attributes
    ----------
    initial_conditions : ndarray (M, n)
        Plant states [z; η] at t = 0 (columns ``state_names``).
    axes : tuple
        Names of the states that vary across the sweep.
    outcome : dict
        law -> ndarray (M,) of outcome strings (:data:`OUTCOMES`).
    t_stop : dict
        law -> ndarray (M,): time reached by each run.
    tail_max : dict
        law -> ndarray (M,): max |x_i| over the tail window (NaN if not reached).
    reasons : dict
        law -> tuple of the runs' ``reason`` strings.
    integrator : str
        What integrated the runs (:attr:`nmpnn_design.closed_loop.result.SimulationResult.integrator`;
        a compiled pair falls back to CVODES on single intervals, see each run's stats).
    behaviour : dict
        With ``sweep(..., rates=True)``: law -> ndarray (M,) of the long-run classes
        (:data:`~nmpnn_design.closed_loop.long_run.LONG_RUN_CLASSES`: diverged, failed, drifting, converged,
        slowly converging, bounded) of :func:`~nmpnn_design.closed_loop.long_run.long_run_behaviour`, the classes
        of the long runs and the evidence (issue 23 item 4); empty otherwise.
    rate, exponent : dict
        With ``rates=True``: law -> ndarray (M,) of each run's decay rate of |e|'s envelope (1/s) and its
        algebraic exponent (NaN for a run that stopped).
    """

    initial_conditions: np.ndarray
    state_names: tuple
    axes: tuple
    laws: tuple
    outcome: dict
    t_stop: dict
    tail_max: dict
    reasons: dict
    t_final: float
    mode: str
    criteria: BasinCriteria
    wall_time: float
    n_workers: int
    options: dict = field(default_factory=dict)
    integrator: str = ""
    behaviour: dict = field(default_factory=dict)
    rate: dict = field(default_factory=dict)
    exponent: dict = field(default_factory=dict)

    _key_numbers = ("t_final", "wall_time", "n_workers")

    def _headline(self) -> str:
        per_law = "; ".join(f"{law} " + " ".join(f"{n} {o}" for o, n in self.counts(law).items() if n)
                            for law in self.laws)
        return f"{self.initial_conditions.shape[0]} initial conditions — {per_law}"

    def counts(self, law: str) -> dict:
        """``{outcome: number of initial conditions}`` for one law."""
        values = self.outcome[law]
        return {o: int(np.sum(values == o)) for o in OUTCOMES}

    def fraction(self, law: str, outcome: str = "converged") -> float:
        return float(np.mean(self.outcome[law] == outcome))

    def behaviour_counts(self, law: str) -> dict:
        """``{long-run class: number of initial conditions}`` for one law (a sweep with ``rates=True``; InputError
        otherwise)."""
        from .long_run import LONG_RUN_CLASSES

        if law not in self.behaviour:
            raise InputError("the sweep did not classify by rate: sweep(..., rates=True)", "rates")
        return {c: int(np.sum(self.behaviour[law] == c)) for c in LONG_RUN_CLASSES}

    def to_dict(self) -> dict:
        """Summary: counts per law plus every initial condition with its outcomes."""
        return to_jsonable({
            "state_names": self.state_names, "axes": self.axes, "laws": self.laws,
            "t_final": self.t_final, "mode": self.mode, "criteria": self.criteria.to_dict(),
            "wall_time": self.wall_time, "n_workers": self.n_workers, "options": self.options,
            "integrator": self.integrator,
            "n_initial_conditions": int(self.initial_conditions.shape[0]),
            "counts": {law: self.counts(law) for law in self.laws},
            **({"behaviour_counts": {law: self.behaviour_counts(law) for law in self.laws}} if self.behaviour else {}),
            "runs": [{"x0": dict(zip(self.state_names, map(float, x0))),
                      **{law: {"outcome": str(self.outcome[law][i]), "t_stop": float(self.t_stop[law][i]),
                               **({"behaviour": str(self.behaviour[law][i]), "rate": float(self.rate[law][i]),
                                   "exponent": float(self.exponent[law][i])} if self.behaviour else {})}
                         for law in self.laws}}
                     for i, x0 in enumerate(self.initial_conditions)]})


# ---------------------------------------------------------------------------------------
# the sweep
# ---------------------------------------------------------------------------------------
def sweep(simulator: Simulator, initial_conditions: ArrayLike, *, laws: Sequence[str] = LAWS,
          t_final: float = 20.0, criteria: BasinCriteria = BasinCriteria(),
          executor: Optional[Executor] = None, max_workers: Optional[int] = None,
          batch_size: Optional[int] = None,
          progress: Progress = True, rates: bool = False, region: Optional[Box] = None) -> BasinResult:
    """Simulate every initial condition with every law and classify the runs.

    Parameters
    ----------
    simulator : Simulator
        Its :class:`~nmpnn_design.closed_loop.loop.ClosedLoop` and options are shipped to the
        workers (which rebuild and cache the integrators once each).
    initial_conditions : array_like (M, n)
        Full plant states (e.g. from :func:`grid_initial_conditions`).
    laws : sequence of str
    t_final : float
    criteria : BasinCriteria
    executor : concurrent.futures.Executor, optional
        Used as given (not shut down), e.g. ``distributed.Client(address).get_executor()``
        for a Dask cluster.  Default: with the compiled stepper, this process (threads);
        with CVODES / IDAS, a ProcessPoolExecutor with ``max_workers`` (default: the CPUs)
        processes.
    max_workers : int, optional
        The size of that pool (also the batch count's basis with a given executor).
    batch_size : int, optional
        Runs per task (default: about 4 tasks per worker and law; a quarter of a law's runs
        when the compiled stepper runs in this process).
    progress : None, bool or callable
        True: a tqdm bar (module docstring, "Progress"); None / False: none; a callable: told
        ``progress("basins", runs done, total runs)`` as the work advances (runs done is a float, partial runs
        counted by their share of sample intervals; :mod:`nmpnn_design.core.progress`).
    rates : bool
        Also classify every run by rate with the long runs' classes
        (:func:`~nmpnn_design.closed_loop.long_run.long_run_behaviour`: ``BasinResult.behaviour``, ``rate``,
        ``exponent``); the runs then record their signals (the error and the adaptive parameters), which a worker
        reads and drops.  Give a horizon long enough for rates (:func:`~nmpnn_design.closed_loop.long_run.long_horizon`;
        :meth:`Design.basins <nmpnn_design.design.Design.basins>` uses the design's long-run horizon).
    region : Box, optional
        With ``rates``: the operating box over the plant's states whose multiple is "diverged"
        (:func:`~nmpnn_design.closed_loop.long_run.long_run_behaviour`); default none (the simulator's bound).
    """
    if not isinstance(simulator, Simulator):
        raise InputError("must be a nmpnn_design.closed_loop.simulate.Simulator", "simulator")
    cl = simulator.closed_loop
    ics = cl.plant_states(initial_conditions, "initial_conditions")
    laws = tuple(laws)
    for law in laws:
        cl.law(law)  # validates
    if not isinstance(criteria, BasinCriteria):
        raise InputError("must be a BasinCriteria", "criteria")
    n_workers = int(max_workers or _cpus())
    M = ics.shape[0]
    stepper = simulator.stepper
    inline = executor is None and stepper is not None
    if batch_size is None:  # inline: a few batches per law (fewer threads' worth of runs are slower)
        batch_size = max(1, int(np.ceil(M / (4 if inline else 4 * n_workers))))
    # every batch a stride of the initial conditions, the laws interleaved: runs cost differently
    # across a grid and across laws (up to 10x), so each stretch of the sweep mixes them alike and
    # the rate so far predicts the rest (the ETA)
    n_batches = int(np.ceil(M / positive_integer(batch_size, "batch_size")))
    batches = [(law, np.arange(k, M, n_batches)) for k in range(n_batches) for law in laws]
    token = uuid.uuid4().hex
    own = executor is None and not inline
    if own:
        executor = ProcessPoolExecutor(max_workers=n_workers)
    start = time.perf_counter()
    outcome = {law: np.empty(M, dtype=object) for law in laws}
    t_stop = {law: np.full(M, np.nan) for law in laws}
    tails = {law: np.full(M, np.nan) for law in laws}
    reasons = {law: [""] * M for law in laws}
    behaviour = {law: np.empty(M, dtype=object) for law in laws}
    rate, exponent = ({law: np.full(M, np.nan) for law in laws} for _ in range(2))
    bar = Reporter(progress, unit="run")
    total = M * len(laws)
    finished = [0]  # runs of completed batches

    def store(law, rows, results):
        for i, (out, ts, tm, why, by_rate) in zip(rows, results):
            outcome[law][i], t_stop[law][i], tails[law][i], reasons[law][i] = out, ts, tm, why
            if by_rate is not None:
                behaviour[law][i], rate[law][i], exponent[law][i] = by_rate
        finished[0] += len(rows)
        bar("basins", finished[0], total)

    payload = (token, cl, simulator.options, stepper)
    try:
        if inline:  # the compiled stepper's threads do the parallel work in this process
            for law, rows in batches:
                store(law, rows, _run_batch(*payload, law, ics[rows], float(t_final), criteria, rates, region,
                                            simulator=simulator,
                                            progress=lambda _, done, __: bar("basins", finished[0] + done, total)))
        else:
            futures = {executor.submit(_run_batch, *payload, law, ics[rows], float(t_final), criteria, rates, region):
                       (law, rows) for law, rows in batches}
            for fut in as_completed(futures):
                store(*futures[fut], fut.result())
    finally:
        bar.close()
        if own:
            executor.shutdown(wait=True, cancel_futures=True)
    varying = tuple(n for j, n in enumerate(cl.state_names) if np.ptp(ics[:, j]) > 0)
    return BasinResult(initial_conditions=ics, state_names=cl.state_names, axes=varying, laws=laws,
                       outcome={law: outcome[law].astype(str) for law in laws}, t_stop=t_stop,
                       tail_max=tails, reasons={law: tuple(r) for law, r in reasons.items()},
                       t_final=float(t_final), mode=cl.mode, criteria=criteria,
                       wall_time=time.perf_counter() - start,
                       n_workers=n_workers, options=simulator.options.to_dict(),
                       integrator=simulator.integrator,
                       **({"behaviour": {law: behaviour[law].astype(str) for law in laws}, "rate": rate,
                           "exponent": exponent} if rates else {}))


_CACHE = threading.local()
_BUILD_LOCK = threading.Lock()


def _worker_simulator(token: str, closed_loop: ClosedLoop, options: SimulationOptions,
                      stepper=None) -> Simulator:
    """The Simulator of this sweep in this worker (process or thread), built once (with the
    compiled stepper it was sent, if any: no compilation in a worker)."""
    cache = getattr(_CACHE, "sims", None)
    if cache is None or cache[0] != token:
        if cache is None and multiprocessing.parent_process() is not None:
            multiprocessing.util.Finalize(None, _release_worker_cache, exitpriority=0)
        with _BUILD_LOCK:  # CasADi symbolic construction is not thread safe
            sim = Simulator(closed_loop=closed_loop, options=options, stepper=stepper)
        _CACHE.sims = cache = (token, sim)
    return cache[1]


def _release_worker_cache():
    """Free a pool worker's Simulator at its exit, so that CasADi unloads the JIT-compiled
    libraries and deletes their files (workers end with ``os._exit``, skipping destructors)."""
    _CACHE.__dict__.pop("sims", None)


def _run_batch(token, closed_loop, options, stepper, law, ics, t_final, criteria, rates=False, region=None,
               simulator=None, progress=None) -> list:
    """``(outcome, t_stop, tail max, reason, by rate)`` of each run; by rate: ``(long-run class, rate, exponent)``
    with ``rates``, else None."""
    from .long_run import long_run_behaviour

    sim = simulator or _worker_simulator(token, closed_loop, options, stepper)
    out = []
    for res in sim.run_many(ics, law, t_final, signals=rates, progress=progress):
        by_rate = None
        if rates:
            b = long_run_behaviour(res, region=region)
            by_rate = (b.label, np.nan if b.rate is None else b.rate, np.nan if b.exponent is None else b.exponent)
        out.append((classify(res, criteria), res.t_stop, tail_max(res, criteria.tail_fraction), res.reason, by_rate))
    return out
