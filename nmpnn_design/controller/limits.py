"""Size limits: memory and time of a job estimated from the spec before anything is built.

The controller of Sections 4–5 has n_xc = n_L + n_ad + m + n_ζ·m + 1 + n_T·m +
n_T·n_ζ·m + n_T states (m hidden neurons of the MLP (37), n_ζ = 1 + n1 + (n1 − r)
entries of the delay line (35), n_T = deg T of eq. (29); layout in
:mod:`nmpnn_design.controller.build`).  Every stage grows with n_xc, and the simulations
with the samples t_final / Td per run and the runs (3 laws of Fig. 2, points² × 3
for the basins).  :func:`estimate` computes n_xc exactly (the controller's own
layout) and prices each stage with the coefficients below; :func:`check_size`
raises :class:`~nmpnn_design.core.errors.SpecError` with the estimate when it is above
:data:`MEMORY_LIMIT` or :data:`TIME_LIMIT`, unless ``override`` (the command line's
:data:`OVERRIDE_FLAG`).

Coefficients, measured on the development machine (CasADi 3.8.2, gcc 12, one core,
the ``paper`` example with ``nn.hidden`` = 20, 100, 400, 800, i.e. n_xc = 326 …
12806; peak resident memory of the Python process):

============================  ==============================  ==================
stage                         memory                          time
============================  ==============================  ==================
build the controller          6.5 kB per state                70 µs per state
export (all targets)          6.5 kB per state                0.6 ms per state
compile the simulator         110 kB per state                9 µs per state²
one closed-loop run           8 B per sample per recorded     75 ns per sample
                              value (plant, xc, signals)      per state
test vectors of the export    650 B per vector per state      9 µs per vector per state
============================  ==============================  ==================

(Test vectors: ``paper_repaired``, 326 states, 2000 vectors: 5.8 s, 406 MB, a 73 MB JSON file.)
Growth was linear in n_xc over that range except the simulator's C compilation
(gcc, 1.1 s at 326 states, 23 s at 1606: quadratic fit).  Times are CPU seconds
on one core (the basins sweep spreads its runs over the cores; the estimate does
not divide by them).  The figures are order-of-magnitude guards against specs
that cannot run (``hidden = 100000000`` asks for ~10 TB), not predictions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

from ..core.errors import InputError, SpecError
from ..core.jsonable import dataclass_to_dict
from ..core.validate import OVERRIDE_FLAG, positive_integer, positive_number
from ..core.verdict import Verdict
from ..model.spec import DesignSpec
from .build import SIGNAL_NAMES, _layout, realize
from .nn import DelayLine

__all__ = ["MEMORY_LIMIT", "TIME_LIMIT", "SizeEstimate", "estimate", "check_size", "check_vectors"]

#: Estimated peak memory above which :func:`check_size` refuses (bytes).
MEMORY_LIMIT = 4e9
#: Estimated CPU time above which :func:`check_size` refuses (seconds).
TIME_LIMIT = 3600.0

BYTES_PER_STATE_BUILD = 6.5e3
SECONDS_PER_STATE_BUILD = 7e-5
BYTES_PER_STATE_EXPORT = 6.5e3
SECONDS_PER_STATE_EXPORT = 6e-4
BYTES_PER_STATE_SIMULATOR = 1.1e5
SECONDS_PER_STATE2_SIMULATOR = 9e-6
BYTES_PER_RECORDED_VALUE = 8.0
SECONDS_PER_SAMPLE_STATE = 7.5e-8
BYTES_PER_VECTOR_STATE = 650.0
SECONDS_PER_VECTOR_STATE = 9e-6
#: Samples of a run beyond which its horizon (or Td), not the number of runs, is what to reduce (10 000 s at Td = 0.01).
LONG_RUN_SAMPLES = 10**6
#: Laws of Fig. 2 simulated per basin grid point.
BASIN_LAWS = 3


@dataclass(frozen=True, kw_only=True, repr=False)
class SizeEstimate(Verdict):
    """Estimated memory and time of a job (:func:`estimate`).

    ``holds`` is True when both are within the limits; ``method`` is ``"numeric"``
    (a model of measured coefficients, module docstring).

    Attributes
    ----------
    n_xc, n_zeta, hidden : int
        Controller states, delay-line length n_ζ, hidden neurons m.
    samples : int
        Samples t_final / Td of one closed-loop run.
    runs : int
        Closed-loop runs (simulations plus basin_points² × 3).
    memory_bytes : float
        Peak: the controller plus the largest later stage.
    seconds : float
        Sum over the stages (CPU seconds).
    stages : dict
        Stage -> ``{"memory_bytes", "seconds"}``.
    memory_limit, time_limit : float
    parameter : str
        The spec entry (or argument) that drives the largest share: what to reduce.
    """

    holds: bool
    method: str
    reason: str
    witness: Optional[dict]
    n_xc: int
    n_zeta: int
    hidden: int
    samples: int
    runs: int
    memory_bytes: float
    seconds: float
    stages: dict
    memory_limit: float
    time_limit: float
    parameter: str

    _key_numbers = ("n_xc", "memory_bytes", "seconds")

    def to_dict(self) -> dict:
        return dataclass_to_dict(self)


def _states(spec: DesignSpec) -> tuple:
    """(n_xc, n_ζ, m) of the controller :func:`~nmpnn_design.controller.build.build_controller` would build."""
    nn, lin = spec.nn, spec.linear
    m = positive_integer(nn.hidden, "nn.hidden")
    line = DelayLine(nn.n1, spec.plant.r, nn.Td)
    orders = [realize(num, den, name).order
              for num, den, name in ((lin.N_L, lin.D_L, "N_L/D_L"), (lin.N_ad, lin.D_ad, "N_ad/D_ad"),
                                     ([1], lin.T, "T^-1"))]
    layout = _layout(orders[0], orders[1], m, line.n_zeta, orders[2])
    return max(s.stop for s in layout.values()), line.n_zeta, m


def check_vectors(states: int, vectors: int, *, override: bool = False) -> None:
    """Price the test vectors of an export before any is computed (:func:`nmpnn_design.controller.export.export_controller`).

    Raises
    ------
    SpecError
        (parameter ``vectors``) above :data:`MEMORY_LIMIT` or :data:`TIME_LIMIT` unless ``override``.
    """
    memory, seconds = BYTES_PER_VECTOR_STATE * states * vectors, SECONDS_PER_VECTOR_STATE * states * vectors
    if (memory > MEMORY_LIMIT or seconds > TIME_LIMIT) and not override:
        raise SpecError(f"{vectors} test vectors of {states} controller states need an estimated {_size(memory)} and "
                        f"{_duration(seconds)} (limits {_size(MEMORY_LIMIT)} and {_duration(TIME_LIMIT)}); pass "
                        f"{OVERRIDE_FLAG} (allow_large=True) to write them anyway", "vectors")


def _count(value, parameter: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise InputError(f"must be a non-negative integer, got {value!r}", parameter)
    return value


def _size(x: float) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if x >= scale:
            return f"{x / scale:.3g} {unit}"
    return f"{x / 1e3:.3g} kB"


def _duration(s: float) -> str:
    for unit, scale in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if s >= scale:
            return f"{s / scale:.3g} {unit}"
    return f"{s:.3g} s"


def estimate(spec: DesignSpec, *, export: bool = False, simulations: int = 0, basin_points: int = 0,
             t_final: Optional[float] = None, memory_limit: float = MEMORY_LIMIT,
             time_limit: float = TIME_LIMIT) -> SizeEstimate:
    """Memory and time of building the controller of ``spec`` and of the requested stages.

    Parameters
    ----------
    spec : DesignSpec
    export : bool
        The export (:func:`nmpnn_design.controller.export.export_controller`) will be written.
    simulations : int
        Closed-loop runs over ``spec.simulation.t_final`` (Fig. 2: 3).
    basin_points : int
        Points per axis of the basins grid (``basin_points``² × 3 runs); 0 = no basins.
    t_final : float, optional
        Horizon of the runs when it is not the spec's (``--tf``); the samples are t_final / Td (nn.Td).
    memory_limit, time_limit : float
        Bytes and CPU seconds for the verdict.
    """
    if not isinstance(spec, DesignSpec):
        raise InputError(f"must be a DesignSpec (nmpnn_design.model.spec.load_spec), got {type(spec).__name__}",
                         "spec")
    if not isinstance(export, bool):
        raise InputError(f"must be True or False, got {export!r}", "export")
    simulations = _count(simulations, "simulations")
    basin_points = _count(basin_points, "basin_points")
    horizon_name = "simulation.t_final" if t_final is None else "t_final"
    t_final = spec.simulation.t_final if t_final is None else positive_number(t_final, "t_final")
    n_xc, n_zeta, m = _states(spec)
    states = float(min(n_xc, 10**300))
    samples = math.ceil(t_final / spec.nn.Td)
    by_samples = "nn.Td" if spec.nn.Td < 1e-4 else horizon_name
    runs = simulations + BASIN_LAWS * basin_points**2
    by_states = "nn.hidden" if m >= n_zeta else "nn.n1"
    stages = {"controller": (BYTES_PER_STATE_BUILD * states, SECONDS_PER_STATE_BUILD * states, by_states)}
    if export:
        stages["export"] = (BYTES_PER_STATE_EXPORT * states, SECONDS_PER_STATE_EXPORT * states, by_states)
    if runs:
        stages["simulator"] = (BYTES_PER_STATE_SIMULATOR * states, SECONDS_PER_STATE2_SIMULATOR * states * states,
                               by_states)
        recorded = spec.plant.r + spec.plant.n_eta + states + len(SIGNAL_NAMES)
        per_run = (BYTES_PER_RECORDED_VALUE * samples * recorded, SECONDS_PER_SAMPLE_STATE * samples * states)
        if simulations:
            stages["simulations"] = (per_run[0], per_run[1] * simulations, by_samples)
        if basin_points:
            stages["basins"] = (per_run[0], per_run[1] * BASIN_LAWS * basin_points**2,
                                by_samples if samples > LONG_RUN_SAMPLES else "basin_points")
    base = stages["controller"][0]
    memory = base + max((v[0] for k, v in stages.items() if k != "controller"), default=0.0)
    seconds = sum(v[1] for v in stages.values())
    over_memory, over_time = memory > memory_limit, seconds > time_limit
    key = 0 if over_memory or not over_time else 1
    worst = max(stages, key=lambda k: stages[k][key])
    parameter = stages[worst][2]
    text = (f"estimated peak memory {_size(memory)} and {_duration(seconds)} of CPU "
            f"(n_xc = {n_xc} controller states from nn.hidden = {m}, n_ζ = {n_zeta}"
            + (f"; {runs} run(s) of {samples} samples)" if runs else ")"))
    if over_memory or over_time:
        limits = f"limits {_size(memory_limit)} and {_duration(time_limit)}"
        reason = f"{text} exceeds the {limits}; the largest share is {worst} (reduce {parameter})"
        witness = {"stage": worst, "memory_bytes": stages[worst][0], "seconds": stages[worst][1]}
    else:
        reason, witness = f"{text} is within the limits", None
    return SizeEstimate(holds=not (over_memory or over_time), method="numeric", reason=reason,
                        witness=witness, n_xc=n_xc, n_zeta=n_zeta, hidden=m, samples=samples, runs=runs,
                        memory_bytes=memory, seconds=seconds,
                        stages={k: {"memory_bytes": v[0], "seconds": v[1]} for k, v in stages.items()},
                        memory_limit=float(memory_limit), time_limit=float(time_limit), parameter=parameter)


def check_size(spec: DesignSpec, *, override: bool = False, **stages) -> SizeEstimate:
    """:func:`estimate`, raising when it is above the limits (call before building anything).

    Parameters
    ----------
    spec : DesignSpec
    override : bool
        Return the estimate even above the limits (:data:`OVERRIDE_FLAG`).
    **stages
        ``export``, ``simulations``, ``basin_points``, ``t_final``, ``memory_limit``,
        ``time_limit`` of :func:`estimate`.

    Raises
    ------
    SpecError
        Above the limits without ``override``; ``parameter`` is the spec entry to
        reduce, the message carries the estimate and the flag.
    """
    if not isinstance(override, bool):
        raise InputError(f"must be True or False, got {override!r}", "override")
    result = estimate(spec, **stages)
    if not result.holds and not override:
        raise SpecError(f"{result.reason}; pass {OVERRIDE_FLAG} (override=True) to run anyway",
                        result.parameter)
    return result
